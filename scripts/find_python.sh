#!/usr/bin/env bash
# Sourced: find_python prints a CPython 3.10 built with a shared libpython (Py_ENABLE_SHARED), as
# Launchpad's Courier needs, looked for in order: $BBA_PYTHON, `python3.10` on PATH, pyenv's 3.10
# versions; it returns 1 when there is none. Used by setup_env.sh and docker/make_local_base.sh.

# Prints the interpreter path if $1 is a runnable CPython 3.10 with Py_ENABLE_SHARED.
check_python() {
  "$1" - <<'PY' 2>/dev/null
import sys, sysconfig
ok = sys.version_info[:2] == (3, 10) and sysconfig.get_config_var("Py_ENABLE_SHARED") == 1
print(sys.executable if ok else "")
PY
}

find_python() {
  local candidates=()
  [ -n "${BBA_PYTHON:-}" ] && candidates+=("$BBA_PYTHON")
  command -v python3.10 >/dev/null 2>&1 && candidates+=("$(command -v python3.10)")
  if command -v pyenv >/dev/null 2>&1; then
    local root; root=$(pyenv root)
    for p in "$root"/versions/3.10*/bin/python3.10; do [ -x "$p" ] && candidates+=("$p"); done
  fi
  for c in "${candidates[@]}"; do
    local found; found=$(check_python "$c" || true)
    if [ -n "$found" ]; then echo "$found"; return 0; fi
  done
  return 1
}

