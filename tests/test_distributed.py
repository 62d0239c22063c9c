"""The Launchpad program for real: local_mp processes, a Reverb node, Courier nodes, MuJoCo.

A step-limited run with 2 actors; Ctrl-C, SIGKILL of an actor and SIGKILL of the launcher, each
followed by checks that no node process is left and that `--resume` continues from what was
saved.
"""
import csv
import glob
import json
import os
import re
import signal
import subprocess
import sys
import time

import psutil
import pytest

from bangbang_acme import checkpoint

LAUNCH = [sys.executable, "launch/run_distributed.py", "--config", "configs/smoke.toml",
          "--num_actors", "2"]


@pytest.fixture
def start():
  """Starts the launcher in its own process group; whatever a failing test leaves running
  (launcher and nodes) is killed with that group afterwards."""
  started = []

  def launch(run_dir, *args):
    process = subprocess.Popen(LAUNCH + ["--run_dir", run_dir, *args], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True)
    started.append(process)
    return process

  yield launch
  for process in started:
    try:
      os.killpg(process.pid, signal.SIGKILL)
    except ProcessLookupError:
      pass


def node_pids(run_dir):
  """{'actor/0': pid, ...} from each node's first log line."""
  pids = {}
  for path in glob.glob(os.path.join(run_dir, "nodes", "*", "*")):
    found = re.search(r"\] pid (\d+),", open(path, errors="replace").read())
    if found:
      pids[os.path.relpath(path, os.path.join(run_dir, "nodes"))] = int(found.group(1))
  return pids


def alive(pids):
  return [p for p in pids if psutil.pid_exists(p) and
          psutil.Process(p).status() != psutil.STATUS_ZOMBIE]


def wait_for(condition, timeout, what):
  deadline = time.time() + timeout
  while not condition():
    assert time.time() < deadline, f"timed out after {timeout} s waiting for {what}"
    time.sleep(0.5)


def rows(path):
  with open(path, newline="") as f:
    return list(csv.DictReader(f))


def counts(run_dir):
  with open(os.path.join(run_dir, "counter.json")) as f:
    return json.load(f)["counts"]


def all_nodes_up(run_dir):
  return len(node_pids(run_dir)) == 6


def test_step_limited_run_with_two_actors(tmp_path, start):
  run_dir = str(tmp_path / "run")
  process = start(run_dir, "--num_env_steps", "3000")
  stdout, stderr = process.communicate(timeout=400)
  assert process.returncode == 0, stderr[-3000:]
  pids = node_pids(run_dir)
  assert sorted(pids) == ["actor/0", "actor/1", "counter/0", "evaluator/0", "learner/0",
                          "replay/0"]
  assert not alive(pids.values())
  final = counts(run_dir)
  # Both actors' episodes reached the counter; at most one episode (1000 steps) each over.
  actor_rows = [rows(os.path.join(run_dir, "logs", f"actor_{i}.csv")) for i in range(2)]
  assert all(actor_rows)
  assert 3000 <= final["env_steps"] <= 3000 + 2 * 1000
  assert final["env_steps"] == 1000 * sum(len(r) for r in actor_rows)
  assert final["learner_steps"] > 0
  assert rows(os.path.join(run_dir, "logs", "learner.csv"))
  evaluations = rows(os.path.join(run_dir, "logs", "evaluator.csv"))
  assert evaluations and int(evaluations[-1]["env_steps"]) >= 3000
  assert f"done: {final['env_steps']} env steps" in stdout
  assert glob.glob(os.path.join(run_dir, "checkpoints", "ckpt-*.pkl"))
  assert glob.glob(os.path.join(run_dir, "replay", "*", "DONE"))


def test_ctrl_c_then_actor_killed_then_resume(tmp_path, start):
  run_dir = str(tmp_path / "run")
  # Ctrl-C (SIGINT to the launcher): exit 0, every node gone within ~10 s, final checkpoints.
  process = start(run_dir, "--num_env_steps", "1000000")
  learner_csv = os.path.join(run_dir, "logs", "learner.csv")
  wait_for(lambda: all_nodes_up(run_dir) and os.path.exists(learner_csv) and rows(learner_csv),
           300, "the learner's first step")
  pids = node_pids(run_dir)
  process.send_signal(signal.SIGINT)
  stopped_at = time.time()
  _, stderr = process.communicate(timeout=60)
  wait_for(lambda: not alive(pids.values()), 15, "the node processes to end")
  assert time.time() - stopped_at < 15
  assert process.returncode == 0, stderr[-3000:]
  learner_ckpt = sorted(glob.glob(os.path.join(run_dir, "checkpoints", "ckpt-*.pkl")))[-1]
  saved = checkpoint.load(learner_ckpt)["learner"]
  assert int(saved.steps) > 0
  assert glob.glob(os.path.join(run_dir, "replay", "*", "DONE"))
  saved_counts = counts(run_dir)

  # Resume: the learner starts from the saved step; counter and replay come back. Then SIGKILL
  # one actor: the program stops (exit 1, a message naming the logs), no process left.
  process = start(run_dir, "--resume", "--num_env_steps", "1000000")
  wait_for(lambda: all_nodes_up(run_dir) and "restored" in open(
      os.path.join(run_dir, "nodes", "learner", "0")).read(), 300, "the resumed learner")
  learner_log = open(os.path.join(run_dir, "nodes", "learner", "0")).read()
  assert f"at learner step {int(saved.steps)}" in learner_log
  # Counts go on from the saved ones (the counter saves every 5 s).
  wait_for(lambda: counts(run_dir).get("learner_steps", 0) > saved_counts["learner_steps"],
           120, "the resumed learner to step")
  pids = node_pids(run_dir)
  os.kill(pids["actor/0"], signal.SIGKILL)
  _, stderr = process.communicate(timeout=60)
  assert process.returncode == 1 and "a node failed" in stderr and "--resume" in stderr
  wait_for(lambda: not alive(pids.values()), 15, "the node processes to end")
  newest = sorted(glob.glob(os.path.join(run_dir, "checkpoints", "ckpt-*.pkl")))[-1]
  assert int(checkpoint.load(newest)["learner"].steps) >= int(saved.steps)


def test_sigkill_of_the_launcher_leaves_no_node_behind(tmp_path, start):
  run_dir = str(tmp_path / "run")
  process = start(run_dir, "--num_env_steps", "1000000")
  wait_for(lambda: all_nodes_up(run_dir), 300, "all six nodes")
  pids = node_pids(run_dir)
  process.kill()
  process.communicate(timeout=30)
  wait_for(lambda: not alive(pids.values()), 30, "orphaned nodes to stop")
