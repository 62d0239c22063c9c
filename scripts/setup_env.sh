#!/usr/bin/env bash
# Creates .venv from a Python 3.10 built with a shared libpython and installs the verified lock.
# A no-op when .venv already matches the lock. Every `make` target calls it first.
#
# Python 3.10 is looked for, in order: $BBA_PYTHON, `python3.10` on PATH, pyenv's 3.10 versions.
# Why 3.10 and why --no-deps: see docs/development.md.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

VENV=${BBA_VENV:-.venv}
LOCK=requirements/lock.txt
TEST_LOCK=requirements/test.txt
CLUSTER_LOCK=requirements/cluster.txt
STAMP="$VENV/.bangbang-lock.sha256"
want=$(cat "$LOCK" "$TEST_LOCK" "$CLUSTER_LOCK" setup.py | sha256sum | cut -d' ' -f1)

if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$want" ] && [ -x "$VENV/bin/python" ]; then
  exit 0
fi

. scripts/find_python.sh

if ! PY=$(find_python); then
  cat >&2 <<'MSG'
error: no suitable Python 3.10 found.
bangbang-acme needs CPython 3.10 built with a shared libpython (--enable-shared): dm-launchpad
publishes wheels only up to 3.10 and its courier library links libpython3.10.so.
Do one of:
  * pyenv:  PYTHON_CONFIGURE_OPTS=--enable-shared pyenv install 3.10.13
  * point at one you have:  BBA_PYTHON=/path/to/python3.10 make test
  * use the Docker image:   docker compose -f docker/docker-compose.yml up
MSG
  exit 1
fi

echo "setup: creating $VENV with $PY" >&2
start=$SECONDS
rm -rf "$VENV"
"$PY" -m venv "$VENV"
# --no-deps: dm-acme 0.4.0 pins versions that no longer install together; the lock is the
# complete, verified closure, so pip's resolver is not needed (and would undo it).
pip_install() {
  # Some machines list local package indexes that do not exist; pip warns once per package.
  "$VENV/bin/python" -m pip --disable-pip-version-check -q install --no-deps "$@" 2>&1 \
    | { grep -v -e "is ignored: it is neither a file nor a directory" -e "DEPRECATION: dm-acme" || true; }
}
pip_install -r "$LOCK"
pip_install -r "$TEST_LOCK"
pip_install -r "$CLUSTER_LOCK"  # the cluster extra (Ray): its tests run in make test-all
pip_install --no-build-isolation -e .
"$VENV/bin/python" -c "import bangbang_acme, jax, haiku, optax, rlax, dm_control, reverb, launchpad" \
  || { echo "error: the installed stack does not import; see the traceback above" >&2; exit 1; }
echo "$want" > "$STAMP"
echo "setup: done in $((SECONDS - start)) s" >&2
