# Every target first makes sure .venv exists and matches requirements/lock.txt (a no-op if so).
PY := .venv/bin/python
PYTEST_ARGS ?=

.PHONY: setup train test test-all bench clean-venv

setup:
	@bash scripts/setup_env.sh

## Train bang-bang MPO on cartpole swing-up in one process (pass more flags with ARGS="...").
ARGS ?=
train: setup
	.venv/bin/bangbang-train --config configs/cartpole_swingup.toml $(ARGS)

## The default suite (~minutes on 2 cores). CI runs exactly this.
test: setup
	$(PY) -m pytest -q tests $(PYTEST_ARGS)

## Also the slow tests (long learning checks).
test-all: setup
	$(PY) -m pytest -q tests --runslow $(PYTEST_ARGS)

clean-venv:
	rm -rf .venv

## Learner throughput (prints ratios measured side by side).
bench: setup
	$(PY) bench/learner.py
