"""The program as separate services (bangbang_acme/services.py, what docker-compose runs): actor
ids by name, and a real program of six `bangbang-node` processes on loopback that trains, stops
on SIGTERM with every final checkpoint, and resumes to its step limit."""
import csv
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

from bangbang_acme import checkpoint, services

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_actor_ids_are_kept_per_name_and_reused_after_a_restart(tmp_path):
  os.makedirs(tmp_path / "nodes")
  counter = services.ServiceCounter(str(tmp_path), threading.Event())
  assert [counter.claim_actor_id(n) for n in ("a:7", "b:7", "a:7", "c:7")] == [0, 1, 0, 2]
  # A restarted counter (docker compose stop/start): the same names get their ids back, in any
  # order; a name it has never seen takes the smallest id nobody has claimed since it started.
  counter = services.ServiceCounter(str(tmp_path), threading.Event())
  assert counter.claim_actor_id("b:7") == 1
  assert counter.claim_actor_id("new:9") == 0  # a:7 has not come back: its id is free
  assert counter.claim_actor_id("a:7") == 2    # c:7's stale id; a:7 lost 0 to new:9
  assert counter.claim_actor_id("c:7") == 3
  assert json.loads((tmp_path / "nodes" / services.ACTOR_IDS_FILE).read_text()) == {
      "b:7": 1, "new:9": 0, "a:7": 2, "c:7": 3}


def test_a_stop_request_stops_the_counter_after_its_grace_period(tmp_path):
  stop = threading.Event()
  counter = services.ServiceCounter(str(tmp_path), stop, grace_seconds=0.2)
  assert not counter.stop_requested()
  counter.request_stop("test")
  counter.request_stop("twice")  # one timer
  assert counter.stop_requested() and not stop.is_set()
  assert stop.wait(5)


def test_a_service_says_what_to_do(tmp_path):
  def run(*args, **env):
    result = subprocess.run([sys.executable, "-m", "bangbang_acme.services", *args],
                            capture_output=True, text=True, timeout=120, cwd=REPO,
                            env=dict(os.environ, **env))
    return result.returncode, result.stderr
  code, err = run("learner", "--run_dir", str(tmp_path))
  assert code == 2 and "bangbang-node init" in err
  code, err = run("init", "--run_dir", str(tmp_path), "--set", "mpo.bogus=1")
  assert code == 2 and "bogus" in err and not (tmp_path / "config.json").exists()
  assert run("init", "--run_dir", str(tmp_path), "--config", "configs/smoke.toml")[0] == 0
  with socket.socket() as s:  # a port where nothing listens
    s.bind(("127.0.0.1", 0))
    free = s.getsockname()[1]
  code, err = run("learner", "--run_dir", str(tmp_path), "--peer_timeout", "1",
                  "--counter", f"localhost:{free}", "--replay", f"localhost:{free}")
  assert code == 2 and f"nothing listens at localhost:{free}" in err, err
  with socket.socket() as taken:
    taken.bind(("", 0))
    taken.listen()
    code, err = run("counter", "--run_dir", str(tmp_path), "--port",
                    str(taken.getsockname()[1]))
  assert code == 2 and "cannot listen on port" in err and "--port" in err, err


def _free_ports(n):
  sockets = [socket.socket() for _ in range(n)]
  for s in sockets:
    s.bind(("127.0.0.1", 0))
  ports = [s.getsockname()[1] for s in sockets]
  for s in sockets:
    s.close()
  return ports


class _Program:
  """The six services of a run, as compose starts them, each its own process."""

  def __init__(self, run_dir, log_dir):
    replay, counter, learner = _free_ports(3)
    self.env = dict(os.environ, BBA_RUN_DIR=str(run_dir), BBA_POLL_SECONDS="0.5",
                    BBA_REPLAY_ADDRESS=f"localhost:{replay}",
                    BBA_COUNTER_ADDRESS=f"localhost:{counter}",
                    BBA_LEARNER_ADDRESS=f"localhost:{learner}")
    self.ports = {"replay": replay, "counter": counter, "learner": learner}
    self.log_dir = log_dir
    self.processes = {}

  def init(self, *flags):
    result = subprocess.run([sys.executable, "-m", "bangbang_acme.services", "init", *flags],
                            capture_output=True, text=True, timeout=120, cwd=REPO, env=self.env)
    assert result.returncode == 0, result.stderr
    return result.stdout

  def start(self, stage):
    names = ["counter", "replay", "learner", "actor/0", "actor/1", "evaluator"]
    for name in names:
      group = name.split("/")[0]
      port = ["--port", str(self.ports[group])] if group in self.ports else []
      log = open(os.path.join(self.log_dir, f"{stage}-{name.replace('/', '')}.log"), "w")
      self.processes[name] = subprocess.Popen(
          [sys.executable, "-m", "bangbang_acme.services", group, *port], cwd=REPO,
          env=self.env, stdout=log, stderr=subprocess.STDOUT)

  def stop(self):
    """SIGTERM in compose's order (reverse dependencies): actors and evaluator, the learner,
    then counter and replay."""
    for stage in (("actor/0", "actor/1", "evaluator"), ("learner",), ("counter", "replay")):
      for name in stage:
        self.processes[name].send_signal(signal.SIGTERM)
      for name in stage:
        self.processes[name].wait(timeout=60)
    return self.codes()

  def codes(self, timeout=0):
    return {name: p.wait(timeout=timeout) for name, p in self.processes.items()}

  def log(self, stage, name):
    with open(os.path.join(self.log_dir, f"{stage}-{name.replace('/', '')}.log")) as f:
      return f.read()


def _rows(path):
  try:
    with open(path, newline="") as f:
      return list(csv.DictReader(f))
  except OSError:
    return []


@pytest.mark.slow
def test_services_train_stop_with_final_checkpoints_and_resume(tmp_path):
  run_dir, log_dir = tmp_path / "run", tmp_path / "logs"
  log_dir.mkdir()
  program = _Program(run_dir, log_dir)
  assert "new run" in program.init("--config", "configs/smoke.toml", "--num_env_steps", "1000000",
                                   "--eval_every", "1000")
  program.start("first")
  evaluator_csv = run_dir / "logs" / "evaluator.csv"
  deadline = time.time() + 400
  while not (_rows(evaluator_csv) and int(_rows(evaluator_csv)[-1]["learner_steps"]) > 0):
    assert time.time() < deadline and all(
        p.poll() is None for p in program.processes.values()), program.log("first", "learner")
    time.sleep(1)
  stopped_at = time.time()
  assert program.stop() == {name: 0 for name in program.processes}
  saved = checkpoint.latest(str(run_dir / "checkpoints"))
  assert saved is not None and os.path.getmtime(saved.path) >= stopped_at
  steps = int(saved.meta["learner_steps"])
  assert steps > 0
  assert os.path.getmtime(run_dir / "counter.json") >= stopped_at
  done = [os.path.getmtime(os.path.join(run_dir, "replay", d, "DONE"))
          for d in os.listdir(run_dir / "replay")]
  assert max(done) >= stopped_at
  env_steps = json.loads((run_dir / "counter.json").read_text())["counts"]["env_steps"]
  ids = json.loads((run_dir / "nodes" / services.ACTOR_IDS_FILE).read_text())
  assert sorted(ids.values()) == [0, 1]

  # Resume with 3000 more env steps: the run ends by itself, every service with code 0.
  budget = int(env_steps) + 3000
  assert "resuming" in program.init("--num_env_steps", str(budget))
  program.start("second")
  codes = program.codes(timeout=400)
  assert codes == {name: 0 for name in program.processes}, program.log("second", "learner")
  assert f"restored {saved.path} at learner step {steps}" in program.log("second", "learner")
  last = _rows(evaluator_csv)[-1]
  assert int(last["env_steps"]) >= budget and int(last["learner_steps"]) > steps
  assert f"step limit {budget} reached" in program.log("second", "evaluator")
  # The new processes (new pids) took the two ids the first ones had.
  ids = json.loads((run_dir / "nodes" / services.ACTOR_IDS_FILE).read_text())
  assert sorted(ids.values()) == [0, 1] and len(ids) == 2
  actor_logs = program.log("second", "actor/0") + program.log("second", "actor/1")
  assert sorted(re.findall(r"actor id (\d)", actor_logs)) == ["0", "1"]
