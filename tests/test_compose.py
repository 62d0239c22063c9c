"""docker/docker-compose.yml for real: the image built from docker/Dockerfile on a base made
here (docker/make_local_base.sh), a service per node group with two actor replicas, a stop with
every final checkpoint and exit code 0, and `up` again resuming to the step limit.

Needs root and a running Docker daemon with docker-compose; run with `make test-docker` (or
pytest --docker). Takes ~5 min with the base and the lock's layer cached, ~12 min without."""
import csv
import json
import os
import shutil
import subprocess
import time
import uuid

import pytest

from bangbang_acme import checkpoint

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
COMPOSE = os.path.join(REPO, "docker", "docker-compose.yml")
BASE = "bangbang-base:local"
NODES = ("counter", "replay", "learner", "actor", "evaluator")

pytestmark = pytest.mark.docker


def _run(*command, env=None, timeout=1800, check=True):
  result = subprocess.run(command, capture_output=True, text=True, timeout=timeout, cwd=REPO,
                          env=env)
  if check and result.returncode != 0:
    raise AssertionError(f"{' '.join(command)} exited {result.returncode}:\n"
                         f"{result.stdout[-3000:]}\n{result.stderr[-3000:]}")
  return result.stdout


@pytest.fixture(scope="module")
def compose():
  """`compose(*args, **env)` runs docker-compose on a project of its own; removed afterwards
  with its containers, networks and volume (the images stay, as a build cache)."""
  if shutil.which("docker-compose") is None or subprocess.run(
      ["docker", "info"], capture_output=True).returncode != 0:
    pytest.fail("this test needs docker-compose and a running Docker daemon: as root, "
                "`apt-get install docker.io docker-compose debootstrap` and start `dockerd`")
  if subprocess.run(["docker", "image", "inspect", BASE, f"{BASE}-dev"],
                    capture_output=True).returncode != 0:
    _run("bash", "docker/make_local_base.sh", env=dict(os.environ, TAG=BASE))
  project = f"bbatest{uuid.uuid4().hex[:8]}"
  base_env = dict(os.environ, BBA_BASE=BASE, BBA_BUILD_BASE=f"{BASE}-dev",
                  BBA_PIP_CERT="/etc/ssl/certs/ca-certificates.crt",
                  BBA_IMAGE="bangbang-acme:test", RUN_NAME="test")

  def run(*args, timeout=1800, **env):
    return _run("docker-compose", "-f", COMPOSE, "-p", project, *args,
                env=dict(base_env, **env), timeout=timeout)
  run.project = project
  yield run
  run("down", "--volumes", "--timeout", "60", timeout=300)


def _containers(compose, service):
  ids = compose("ps", "-q", service).split()
  assert ids, f"no container for {service}"
  return ids


def _state(container):
  return json.loads(_run("docker", "inspect", "-f", "{{json .State}}", container))


def _rows(path):
  try:
    with open(path, newline="") as f:
      return list(csv.DictReader(f))
  except OSError:
    return []


def _logs(compose, service):
  return compose("logs", "--no-color", service)


def test_compose_trains_stops_with_final_checkpoints_and_resumes(compose):
  compose("build", "init", timeout=3600)
  first = "--config configs/smoke.toml --num_env_steps 1000000 --eval_every 1000"
  compose("up", "-d", "--scale", "actor=2", TRAIN_ARGS=first)
  volume = json.loads(_run("docker", "volume", "inspect", f"{compose.project}_runs"))[0]
  run_dir = os.path.join(volume["Mountpoint"], "test")
  evaluator_csv = os.path.join(run_dir, "logs", "evaluator.csv")

  # The nodes' network is internal; TensorBoard is published on 127.0.0.1 only.
  network = json.loads(_run("docker", "network", "inspect", f"{compose.project}_nodes"))[0]
  assert network["Internal"] is True
  assert compose("port", "tensorboard", "6006").strip() == "127.0.0.1:6006"
  owner = os.stat(volume["Mountpoint"]).st_uid
  assert owner == 1000, "the run volume should belong to the image's user (uid 1000)"

  def train_then_stop(since_env_steps):
    """Until an evaluation after `since_env_steps` with learner steps; then `compose stop`:
    every node exits 0 with its final checkpoints. Returns (learner step, env steps, ids)."""
    deadline = time.time() + 600
    while not (_rows(evaluator_csv) and int(_rows(evaluator_csv)[-1]["learner_steps"]) > 0
               and int(_rows(evaluator_csv)[-1]["env_steps"]) > since_env_steps):
      assert time.time() < deadline, _logs(compose, "learner")[-3000:]
      time.sleep(2)
    stopped_at = time.time()
    compose("stop", timeout=600)
    codes = {c: _state(c)["ExitCode"] for s in NODES for c in _containers(compose, s)}
    assert set(codes.values()) == {0} and len(codes) == 6, codes
    saved = checkpoint.latest(os.path.join(run_dir, "checkpoints"))
    assert saved is not None and os.path.getmtime(saved.path) >= stopped_at - 1
    assert os.path.getmtime(os.path.join(run_dir, "counter.json")) >= stopped_at - 1
    replay_done = [os.path.getmtime(os.path.join(run_dir, "replay", d, "DONE"))
                   for d in os.listdir(os.path.join(run_dir, "replay"))]
    assert max(replay_done) >= stopped_at - 1
    with open(os.path.join(run_dir, "counter.json")) as f:
      env_steps = int(json.load(f)["counts"]["env_steps"])
    with open(os.path.join(run_dir, "nodes", "actor_ids.json")) as f:
      ids = json.load(f)
    assert sorted(ids.values()) == [0, 1]
    return int(saved.meta["learner_steps"]), env_steps, ids

  steps, env_steps, ids = train_then_stop(0)
  # `up` again as it was: the same containers start, every node resumes from its final
  # checkpoint, and each actor keeps its id.
  compose("up", "-d", "--scale", "actor=2", TRAIN_ARGS=first)
  resumed_steps, env_steps, resumed_ids = train_then_stop(env_steps)
  assert f"restored /runs/test/checkpoints/ckpt-{steps:012d}.npz at learner step {steps}" in (
      _logs(compose, "learner"))
  assert resumed_ids == ids and resumed_steps > steps
  steps = resumed_steps

  # `up` with 3000 more env steps (a budget may change on resume): compose recreates `init` and
  # the services that depend on it, which resume from the final checkpoints and end by
  # themselves at the step limit.
  budget = env_steps + 3000
  second = f"--config configs/smoke.toml --num_env_steps {budget} --eval_every 1000"
  compose("up", "-d", "--scale", "actor=2", TRAIN_ARGS=second)
  nodes = [c for s in NODES for c in _containers(compose, s)]
  deadline = time.time() + 600
  while any(_state(c)["Running"] for c in nodes):
    assert time.time() < deadline, _logs(compose, "evaluator")[-3000:]
    time.sleep(2)
  codes = {c: _state(c)["ExitCode"] for c in nodes}
  assert set(codes.values()) == {0}, codes
  assert "resuming in /runs/test" in _logs(compose, "init")
  assert f"at learner step {steps}" in _logs(compose, "learner")
  last = _rows(evaluator_csv)[-1]
  assert int(last["env_steps"]) >= budget and int(last["learner_steps"]) > steps
  assert f"step limit {budget} reached" in _logs(compose, "evaluator")
  with open(os.path.join(run_dir, "nodes", "actor_ids.json")) as f:
    assert sorted(json.load(f).values()) == [0, 1]  # new containers, the same two ids
