#!/usr/bin/env bash
# `pip install .[studies]` in a fresh venv runs a study smoke. The venv gets the DeepMind stack
# from the lock first (--no-deps: pip cannot resolve dm-acme 0.4.0's pins, see
# requirements/accepted-conflicts.txt); then pip installs this project with its core and
# `studies` requirements resolved as declared in setup.py, and `bangbang-study heads --smoke`
# must run from that install (not this checkout).
#   scripts/check_install.sh [DIR]    (default: a temporary folder, removed afterwards)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
ROOT=$PWD
DIR=${1:-$(mktemp -d)}
[ -n "${1:-}" ] || trap 'rm -rf "$DIR"' EXIT
. scripts/find_python.sh
PY=$(find_python) || { echo "check_install: no CPython 3.10 with a shared libpython found" \
  "(set BBA_PYTHON, or see scripts/setup_env.sh)" >&2; exit 1; }
"$PY" -m venv "$DIR/venv"
pip() { "$DIR/venv/bin/python" -m pip --disable-pip-version-check -q "$@" 2>&1 \
          | { grep -v -e "is ignored: it is neither a file nor a directory" -e "DEPRECATION" \
                -e "dependency resolver does not currently take into account" \
                -e "dm-acme 0.4.0 requires dm-launchpad==0.5.0" || true; }; }
pip install --no-deps -r requirements/lock.txt
pip install "$ROOT[studies]"
cd "$DIR"  # so that the import comes from the install, not the checkout
"$DIR/venv/bin/python" -c "import bangbang_acme, sys; assert 'site-packages' in bangbang_acme.__file__, bangbang_acme.__file__"
"$DIR/venv/bin/bangbang-study" heads --smoke --tasks cartpole:swingup --heads bang_bang \
  --out "$DIR/out"
test -s "$DIR/out/heads/heads.png" && test -s "$DIR/out/heads/table.md"
echo "check_install: pip install .[studies] ran a study smoke"
