"""The Launchpad program for real: local_mp processes, a Reverb node, Courier nodes, MuJoCo.

A step-limited run with 2 actors; Ctrl-C, SIGKILL of an actor and SIGKILL of the launcher, each
followed by checks that no node process is left and that `--resume` continues from what was
saved.
"""
import csv
import glob
import ipaddress
import json
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import psutil
import pytest

from bangbang_acme import checkpoint, runs, stopping

LAUNCH = [sys.executable, "launch/run_distributed.py", "--config", "configs/smoke.toml",
          "--num_actors", "2"]


@pytest.fixture
def start():
  """Starts the launcher in its own process group; whatever a failing test leaves running
  (launcher and nodes) is killed with that group afterwards."""
  started = []

  def launch(run_dir, *args, base=LAUNCH):
    process = subprocess.Popen(base + ["--run_dir", run_dir, *args], stdout=subprocess.PIPE,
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
  return stopping.node_pids(os.path.join(run_dir, "nodes"))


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


def exit_codes(run_dir):
  """Every node's exit code, as the launcher recorded it."""
  with open(os.path.join(run_dir, "nodes", "exit_codes.json")) as f:
    return json.load(f)


def session_processes(session):
  """Processes still alive in the launcher's session (its nodes, whatever they became)."""
  left = []
  for process in psutil.process_iter(["status"]):
    try:
      if os.getsid(process.pid) == session and process.info["status"] != psutil.STATUS_ZOMBIE:
        left.append(process.pid)
    except (ProcessLookupError, PermissionError):
      pass
  return left


def listening(pids):
  """{pid: [(ip, port), ...]}: the TCP sockets each process listens on."""
  return {pid: [c.laddr[:2] for c in psutil.Process(pid).net_connections("tcp")
                if c.status == psutil.CONN_LISTEN] for pid in pids}


def is_loopback(ip):
  address = ipaddress.ip_address(ip.split("%")[0])
  return (getattr(address, "ipv4_mapped", None) or address).is_loopback


def learner_stepped(run_dir):
  learner_csv = os.path.join(run_dir, "logs", "learner.csv")
  return all_nodes_up(run_dir) and os.path.exists(learner_csv) and len(rows(learner_csv)) > 2


def test_step_limited_run_with_two_actors(tmp_path, start):
  run_dir = str(tmp_path / "run")
  process = start(run_dir, "--num_env_steps", "3000", "--set", "eval_sampled_episodes=1")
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
  # The sampled policy's column is filled: a 1000-step cartpole return, in [0, 1000].
  assert all(0.0 <= float(e["sampled_return_mean"]) <= 1000.0 for e in evaluations)
  assert f"done: {final['env_steps']} env steps" in stdout
  # Every node exits 0 after the clean stop (no abort or crash in interpreter teardown), and the
  # launcher says which final checkpoints it found.
  assert exit_codes(run_dir) == dict.fromkeys(pids, 0), stderr[-3000:]
  assert "final checkpoints written: learner step" in stderr and "NOT written" not in stderr
  assert "Waiting for workers" not in stdout + stderr and "Logs are being" not in stdout
  assert glob.glob(os.path.join(run_dir, "replay", "*", "DONE"))
  # One checkpoint schema: the single-process runner continues the program's run.
  saved = checkpoint.latest(os.path.join(run_dir, "checkpoints"))
  assert saved.meta["runner"] == "distributed" and saved.meta["counts"]["env_steps"] == \
      final["env_steps"] and runs.is_complete(run_dir)
  target = final["env_steps"] + 1000
  local = subprocess.run([sys.executable, "launch/run_local.py", "--run_dir", run_dir,
                          "--resume", "--num_env_steps", str(target)],
                         capture_output=True, text=True, timeout=300)
  assert local.returncode == 0, local.stderr[-3000:]
  assert f"at {final['env_steps']} env steps" in local.stderr
  assert f"done: {target} env steps" in local.stdout
  resumed = checkpoint.latest(os.path.join(run_dir, "checkpoints"))
  assert resumed.meta["runner"] == "local" and resumed.meta["counts"]["env_steps"] == target
  assert resumed.meta["learner_steps"] > saved.meta["learner_steps"]
  assert counts(run_dir)["env_steps"] == target  # what bangbang-launch --resume counts from
  # The single-process runner evaluates the sampled policy too (the config it resumed asks so).
  assert 0.0 <= float(rows(os.path.join(run_dir, "logs", "evaluator.csv"))[-1][
      "sampled_return_mean"]) <= 1000.0


def test_ctrl_c_then_actor_killed_then_resume(tmp_path, start):
  run_dir = str(tmp_path / "run")
  # Ctrl-C (SIGINT to the launcher): exit 0, every node gone within ~10 s, final checkpoints.
  process = start(run_dir, "--num_env_steps", "1000000")
  learner_csv = os.path.join(run_dir, "logs", "learner.csv")
  wait_for(lambda: all_nodes_up(run_dir) and os.path.exists(learner_csv) and rows(learner_csv),
           300, "the learner's first step")
  pids = node_pids(run_dir)
  # Every node's servers (Reverb, Courier) listen on loopback only (bangbang_acme/loopback.c).
  sockets = listening(pids.values())
  assert all(sockets[pids[name]] for name in ("replay/0", "counter/0", "learner/0")), sockets
  assert all(is_loopback(ip) for addresses in sockets.values() for ip, _ in addresses), sockets
  process.send_signal(signal.SIGINT)
  stopped_at = time.time()
  _, stderr = process.communicate(timeout=60)
  wait_for(lambda: not alive(pids.values()), 15, "the node processes to end")
  assert time.time() - stopped_at < 15
  assert process.returncode == 0, stderr[-3000:]
  assert exit_codes(run_dir) == dict.fromkeys(pids, 0), stderr[-3000:]
  learner_ckpt = sorted(glob.glob(os.path.join(run_dir, "checkpoints", "ckpt-*.npz")))[-1]
  saved_steps = checkpoint.load(learner_ckpt).meta["learner_steps"]
  assert saved_steps > 0
  assert glob.glob(os.path.join(run_dir, "replay", "*", "DONE"))
  saved_counts = counts(run_dir)

  # Resume: the learner starts from the saved step; counter and replay come back. Then SIGKILL
  # one actor: the program stops (exit 1, a message naming the logs), no process left.
  # --resume with --run_dir alone: the run's saved config; a changed experiment is refused.
  changed = subprocess.run(LAUNCH + ["--run_dir", run_dir, "--resume", "--set", "mpo.batch_size=8"],
                           capture_output=True, text=True, timeout=120)
  assert changed.returncode == 2 and "mpo.batch_size: 16 -> 8" in changed.stderr
  process = start(run_dir, "--resume", "--num_env_steps", "1000000", base=LAUNCH[:2])
  wait_for(lambda: all_nodes_up(run_dir) and "restored" in open(
      os.path.join(run_dir, "nodes", "learner", "0")).read(), 300, "the resumed learner")
  learner_log = open(os.path.join(run_dir, "nodes", "learner", "0")).read()
  assert f"at learner step {saved_steps}" in learner_log
  # Counts go on from the saved ones (the counter saves every 5 s).
  wait_for(lambda: counts(run_dir).get("learner_steps", 0) > saved_counts["learner_steps"],
           120, "the resumed learner to step")
  pids = node_pids(run_dir)
  os.kill(pids["actor/0"], signal.SIGKILL)
  _, stderr = process.communicate(timeout=60)
  assert process.returncode == 1 and "a node failed: actor/0 exited with code -9" in stderr
  assert "--resume" in stderr and "final checkpoints written: learner step" in stderr
  wait_for(lambda: not alive(pids.values()), 15, "the node processes to end")
  codes = exit_codes(run_dir)
  assert codes.pop("actor/0") == -9 and set(codes.values()) == {0}, stderr[-3000:]
  newest = sorted(glob.glob(os.path.join(run_dir, "checkpoints", "ckpt-*.npz")))[-1]
  assert checkpoint.load(newest).meta["learner_steps"] >= saved_steps


@pytest.mark.slow  # ~30-60 s; make test-all runs it
def test_sigkill_of_the_launcher_leaves_no_node_behind(tmp_path, start):
  run_dir = str(tmp_path / "run")
  process = start(run_dir, "--num_env_steps", "1000000")
  wait_for(lambda: all_nodes_up(run_dir), 300, "all six nodes")
  pids = node_pids(run_dir)
  process.kill()
  process.communicate(timeout=30)
  wait_for(lambda: not alive(pids.values()), 30, "orphaned nodes to stop")


@pytest.mark.slow  # ~30-60 s; make test-all runs it
def test_sigterm_with_closed_pipes_then_a_corrupt_replay_checkpoint(tmp_path, start):
  """A supervisor's SIGTERM after the launcher's stdout and stderr have gone (a dead `tee`):
  exit 0 within 10 s, final checkpoints, every node exit 0. Then a corrupt replay checkpoint:
  the replay node fails with the builder's advice, and the launcher says so."""
  run_dir = str(tmp_path / "run")
  process = start(run_dir, "--num_env_steps", "1000000")
  wait_for(lambda: learner_stepped(run_dir), 300, "the learner's first steps")
  pids = node_pids(run_dir)
  process.stdout.close()
  process.stderr.close()
  process.send_signal(signal.SIGTERM)
  stopped_at = time.time()
  assert process.wait(timeout=30) == 0
  assert time.time() - stopped_at < 10
  assert not session_processes(process.pid)
  assert exit_codes(run_dir) == dict.fromkeys(pids, 0)
  newest = sorted(glob.glob(os.path.join(run_dir, "checkpoints", "ckpt-*.npz")))[-1]
  assert os.path.getmtime(newest) >= stopped_at and checkpoint.load(newest).meta["learner_steps"]

  tables, = glob.glob(os.path.join(run_dir, "replay", "*", "tables.tfrecord"))
  with open(tables, "r+b") as f:
    f.seek(20)
    f.write(b"garbagegarbage")
  process = start(run_dir, "--resume")
  _, stderr = process.communicate(timeout=300)
  assert process.returncode == 1
  assert "a node failed: replay/0 exited with code 1" in stderr
  assert "the replay checkpoint in" in stderr and "Move that folder away" in stderr
  assert "--resume --run_dir" in stderr
  assert not session_processes(process.pid)
  codes = exit_codes(run_dir)
  assert codes.pop("replay/0") == 1
  assert set(codes.values()) <= {0, -signal.SIGTERM}  # stopped running or while starting


def fill(directory):
  """Writes zeros into `directory/filler` until the filesystem is full."""
  with open(os.path.join(directory, "filler"), "wb") as f:
    try:
      while True:
        f.write(b"\0" * (1 << 20))
        f.flush()
    except OSError:
      pass


@pytest.mark.slow  # ~30-60 s; make test-all runs it
def test_full_disk_is_reported_and_resume_says_what_it_starts_from(tmpfs, start):
  small_disk = tmpfs("96m")
  run_dir = str(small_disk / "run")
  process = start(run_dir, "--num_env_steps", "1000000")
  wait_for(lambda: learner_stepped(run_dir) and os.path.exists(os.path.join(
      run_dir, "counter.json")) and counts(run_dir).get("learner_steps", 0) > 0, 300,
           "the learner's first steps, counted")
  fill(small_disk)
  process.send_signal(signal.SIGINT)
  _, stderr = process.communicate(timeout=120)
  assert process.returncode == 1, stderr[-3000:]
  assert not session_processes(process.pid)
  assert "final checkpoints NOT written: learner" in stderr, stderr[-3000:]
  assert "final checkpoints written: learner" not in stderr
  assert not glob.glob(os.path.join(run_dir, "checkpoints", "ckpt-*.npz"))
  print(stderr[-2000:])  # shown with -s: the launcher's report, for the README's table

  # Free the space: --resume says that the learner starts from 0, and the counter's
  # learner_steps follow the learner, not the count saved before.
  os.unlink(small_disk / "filler")
  saved_learner_steps = counts(run_dir).get("learner_steps", 0)
  assert saved_learner_steps > 0
  process = start(run_dir, "--resume", base=LAUNCH[:2])
  wait_for(lambda: learner_stepped(run_dir) and "no learner checkpoint" in open(
      os.path.join(run_dir, "nodes", "learner", "0")).read(), 300, "the resumed learner")
  process.send_signal(signal.SIGINT)
  _, stderr = process.communicate(timeout=60)
  assert process.returncode == 0, stderr[-3000:]
  assert "no learner checkpoint: the learner starts from step 0" in stderr
  newest = sorted(glob.glob(os.path.join(run_dir, "checkpoints", "ckpt-*.npz")))[-1]
  learner_steps = checkpoint.load(newest).meta["learner_steps"]
  assert abs(counts(run_dir)["learner_steps"] - learner_steps) <= 1


def stop_during_start_up(tmp_path, delay):
  """Ctrl-C `delay` s after the launcher starts: it ends within 15 s, leaves no process, and
  everything in the run directory is whole."""
  run_dir = str(tmp_path / f"run-{delay}")
  process = subprocess.Popen(LAUNCH + ["--run_dir", run_dir], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, start_new_session=True)
  try:
    time.sleep(delay)
    process.send_signal(signal.SIGINT)
    stopped_at = time.time()
    _, stderr = process.communicate(timeout=60)
    assert time.time() - stopped_at < 15, stderr[-2000:]
    assert process.returncode == 0, stderr[-3000:]
    wait_for(lambda: not session_processes(process.pid), 5, "no process left")
    assert not glob.glob(os.path.join(run_dir, "**", ".tmp*"), recursive=True)
    json.load(open(os.path.join(run_dir, "config.json")))
    for path in glob.glob(os.path.join(run_dir, "checkpoints", "*")):
      checkpoint.load(path)
    if os.path.exists(os.path.join(run_dir, "counter.json")):
      counts(run_dir)
    for folder in glob.glob(os.path.join(run_dir, "replay", "*")):
      assert os.path.exists(os.path.join(folder, "DONE"))
    return stderr
  finally:
    if process.poll() is None:
      os.killpg(process.pid, signal.SIGKILL)


@pytest.mark.parametrize("delay", [7.0])  # the slow sweep covers 0.5 ... 20 s
def test_ctrl_c_during_start_up_is_never_lost(tmp_path, delay):
  stop_during_start_up(tmp_path, delay)


@pytest.mark.slow
def test_ctrl_c_start_up_sweep(tmp_path):
  for delay in (0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 14.0, 20.0):
    stop_during_start_up(tmp_path, delay)


@pytest.mark.parametrize("agent, head, steps, columns, state_leaf", [
    ("sac", "bang_bang", 2000, ("loss/temperature", "policy/target_entropy"), ".log_alpha"),
    # PPO: 4000 steps, more than its queue and the dataset's prefetch hold (~1500 with the
    # smoke config), so that the actors must wait for the learner to train: with 2000 a
    # loaded machine finished before the learner's first step had compiled. 36 s beside a
    # training run (2026-12-25); in the default suite, as the PPO issue asks.
    ("ppo", "gaussian", 4000, ("policy/clip_fraction", "policy/approx_kl"), ".opt_state"),
])
def test_other_agents_program_stops_cleanly_and_both_runners_resume_it(
    tmp_path, start, agent, head, steps, columns, state_leaf):
  """`--agent sac|ppo` through the same program: Reverb table (PPO's a queue), actors,
  evaluator, checkpoints; then the single-process runner resumes the run from its checkpoint."""
  run_dir = str(tmp_path / "run")
  process = start(run_dir, "--agent", agent, "--head", head, "--num_env_steps", str(steps))
  stdout, stderr = process.communicate(timeout=400)
  assert process.returncode == 0, stderr[-3000:]
  pids = node_pids(run_dir)
  assert exit_codes(run_dir) == dict.fromkeys(pids, 0), stderr[-3000:]
  learner = rows(os.path.join(run_dir, "logs", "learner.csv"))
  assert learner and all(c in learner[-1] for c in columns)
  saved = checkpoint.latest(os.path.join(run_dir, "checkpoints"))
  assert saved.meta["counts"]["learner_steps"] > 0 and runs.is_complete(run_dir)
  assert any(k.startswith(state_leaf) for k in saved.flat("learner"))  # the agent's own state
  assert runs.read_config(run_dir).agent == agent
  target = saved.meta["counts"]["env_steps"] + 1000
  local = subprocess.run([sys.executable, "launch/run_local.py", "--run_dir", run_dir,
                          "--resume", "--num_env_steps", str(target)],
                         capture_output=True, text=True, timeout=300)
  assert local.returncode == 0, local.stderr[-3000:]
  resumed = checkpoint.latest(os.path.join(run_dir, "checkpoints"))
  assert resumed.meta["counts"]["env_steps"] == target
  assert resumed.meta["learner_steps"] > saved.meta["learner_steps"]
  # The run API reads the policy back and acts with it (a bang-bang one at the bounds only).
  run = runs.load_run(run_dir)
  trajectory = runs.rollout(run.make_environment(), runs.policy(run, greedy=False))[0]
  if head == "bang_bang":
    assert set(np.unique(trajectory.actions)) <= {-1.0, 1.0}
  assert np.all(np.isfinite(trajectory.actions))
