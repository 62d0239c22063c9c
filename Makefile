# Every target first makes sure .venv exists and matches requirements/lock.txt (a no-op if so).
PY := .venv/bin/python
PYTEST_ARGS ?=

.PHONY: setup test test-all clean-venv

setup:
	@bash scripts/setup_env.sh

## The default suite (~minutes on 2 cores). CI runs exactly this.
test: setup
	$(PY) -m pytest -q tests $(PYTEST_ARGS)

## Also the slow tests (long learning checks).
test-all: setup
	$(PY) -m pytest -q tests --runslow $(PYTEST_ARGS)

clean-venv:
	rm -rf .venv
