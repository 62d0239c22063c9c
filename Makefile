# Every target first makes sure .venv exists and matches requirements/lock.txt (a no-op if so).
PY := .venv/bin/python
PYTEST_ARGS ?=

.PHONY: setup train train-local test test-all test-docker bench clean-venv

setup:
	@bash scripts/setup_env.sh

## Train bang-bang MPO on cartpole swing-up as a Launchpad program: replay, counter, learner,
## 2 actors and an evaluator, each a local process (pass more flags with ARGS="...").
ARGS ?=
train: setup
	.venv/bin/bangbang-launch --config configs/cartpole_swingup.toml --num_actors 2 $(ARGS)

## The same experiment in one process.
train-local: setup
	.venv/bin/bangbang-train --config configs/cartpole_swingup.toml $(ARGS)

## The default suite (under 10 minutes on 2 cores): everything but the tests marked slow.
## CI runs exactly this.
test: setup
	$(PY) -m pytest -q tests $(PYTEST_ARGS)

## Also the slow tests (more fault paths of the program, study smokes, the start-up sweep).
test-all: setup
	$(PY) -m pytest -q tests --runslow $(PYTEST_ARGS)

## docker-compose for real (tests/test_compose.py): builds the image on a base made here
## (docker/make_local_base.sh) and runs the program with a service per node group. Needs root,
## a running Docker daemon and docker-compose; ~6 min with the image's lock layer cached.
test-docker: setup
	$(PY) -m pytest -q tests/test_compose.py --docker $(PYTEST_ARGS)

clean-venv:
	rm -rf .venv

## Learner, actor and program throughput (each prints ratios measured side by side).
bench: setup
	$(PY) bench/learner.py
	$(PY) bench/step_profile.py
	$(PY) bench/actor.py
	$(PY) bench/throughput.py
	$(PY) bench/learner_in_program.py
	$(PY) bench/data_path.py
