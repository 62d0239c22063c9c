"""A short real run through the launch script: logs and checkpoint written, resume continues the
step count, a corrupt checkpoint gives the documented error, bad input a clear one."""
import csv
import glob
import json
import os
import re
import subprocess
import sys

import pytest

from bangbang_acme import checkpoint

LAUNCH = [sys.executable, "launch/run_local.py", "--config", "configs/smoke.toml"]


def run(*args, check=True):
  out = subprocess.run(LAUNCH + list(args), capture_output=True, text=True, timeout=300)
  if check and out.returncode != 0:
    raise AssertionError(f"exit {out.returncode}\n{out.stdout}\n{out.stderr[-3000:]}")
  return out


def rows(path):
  with open(path, newline="") as f:
    return list(csv.DictReader(f))


@pytest.mark.slow  # ~30-60 s; make test-all runs it
def test_run_resume_and_corrupt_checkpoint(tmp_path):
  run_dir = str(tmp_path / "run")
  out = run("--run_dir", run_dir, "--num_env_steps", "2000")
  assert "done: 2000 env steps" in out.stdout
  assert "Traceback" not in out.stderr and "Exception ignored" not in out.stderr
  config = json.load(open(os.path.join(run_dir, "config.json")))
  assert config["task"] == "cartpole:swingup" and config["num_env_steps"] == 2000
  learner = rows(os.path.join(run_dir, "logs", "learner.csv"))
  assert len(learner) >= 3 and "loss/critic" in learner[0] and "policy/saturation" in learner[0]
  assert rows(os.path.join(run_dir, "logs", "actor.csv"))[-1]["env_steps"] == "2000"
  evaluations = rows(os.path.join(run_dir, "logs", "evaluator.csv"))
  assert evaluations and 0.0 <= float(evaluations[-1]["return_mean"]) <= 1000.0
  # Rows through a 1 s time filter: the first step, then at most one a second, then the last.
  steps = [int(r["learner_steps"]) for r in learner]
  assert steps[0] == 1 and steps == sorted(set(steps))
  for source, tag in (("learner", "learner/loss/critic"), ("actor", "actor/episode_return"),
                      ("evaluator", "evaluator/return_mean")):
    assert tag in tensorboard_tags(os.path.join(run_dir, "logs", "tensorboard", source))
  first, = glob.glob(os.path.join(run_dir, "checkpoints", "ckpt-*.npz"))
  at_2000 = first
  saved = checkpoint.load(first)
  assert saved.meta["counts"]["env_steps"] == 2000
  assert steps[-1] == saved.meta["counts"]["learner_steps"]  # flushed before the checkpoint
  assert glob.glob(os.path.join(run_dir, "replay", "*", "DONE"))  # Reverb's checkpoint

  # A new run into the same directory is refused; --resume continues the step count.
  refused = run("--run_dir", run_dir, "--num_env_steps", "2000", check=False)
  assert refused.returncode == 2 and "--resume" in refused.stderr
  out = run("--run_dir", run_dir, "--resume", "--set", "seed=5", check=False)
  assert out.returncode == 2 and "made with another config" in out.stderr  # it must match
  assert "seed: 0 -> 5" in out.stderr and "Traceback" not in out.stderr
  # --resume without --config: the run's saved config (here with a budget change only).
  out = subprocess.run([sys.executable, "launch/run_local.py", "--run_dir", run_dir, "--resume",
                        "--num_env_steps", "3000"], capture_output=True, text=True, timeout=300)
  assert "resumed from" in out.stderr and "done: 3000 env steps" in out.stdout
  # The replay table came back: 2000 steps of sequences with period 3 (plus the padded ends).
  restored = int(re.search(r"replay table of (\d+) items", out.stderr).group(1))
  assert 2000 // 3 <= restored <= 2000 // 3 + 2
  newest = sorted(glob.glob(os.path.join(run_dir, "checkpoints", "ckpt-*.npz")))[-1]
  resumed = checkpoint.load(newest)
  assert resumed.meta["counts"]["env_steps"] == 3000
  assert resumed.meta["counts"]["learner_steps"] > saved.meta["counts"]["learner_steps"]
  assert int(resumed.flat("learner")[".steps"]) == resumed.meta["counts"]["learner_steps"]
  first = newest

  # Corrupt the newest checkpoint: the error names it and the file is kept as it was.
  with open(first, "r+b") as f:
    f.seek(100)
    f.write(b"garbage")
  with pytest.raises(checkpoint.CheckpointError, match="corrupt"):
    checkpoint.load(first)
  # Resuming skips it (saying so) for the newest good one, which stays as it was.
  good = at_2000
  before = open(good, "rb").read()
  out = run("--run_dir", run_dir, "--resume", "--num_env_steps", "3000")
  assert "corrupt" in out.stderr and f"{os.path.basename(good)} at 2000 env steps" in out.stderr
  assert open(good, "rb").read() == before
  # That run's own checkpoint (named by learner step) is the newest that loads.
  assert checkpoint.latest(os.path.dirname(good)).meta["counts"]["env_steps"] == 3000
  # The logs of the lost stretch (2000 to 3000, trained again) are dropped, not logged twice.
  assert "dropped the log rows past the checkpoint" in out.stderr
  for name, key in (("actor", "env_steps"), ("evaluator", "env_steps"),
                    ("learner", "learner_steps")):
    logged = [float(r[key]) for r in rows(os.path.join(run_dir, "logs", f"{name}.csv"))]
    assert logged == sorted(logged), name
  assert rows(os.path.join(run_dir, "logs", "actor.csv"))[-1]["env_steps"] == "3000"
  # A corrupt replay checkpoint is an error that says what to do.
  tables, = glob.glob(os.path.join(run_dir, "replay", "*", "tables.tfrecord"))
  with open(tables, "r+b") as f:
    f.seek(20)
    f.write(b"garbagegarbage")
  out = run("--run_dir", run_dir, "--resume", "--num_env_steps", "4000", check=False)
  assert out.returncode == 2 and "replay checkpoint" in out.stderr
  assert "Move that folder away" in out.stderr and "Traceback" not in out.stderr
  # With every checkpoint corrupt, resuming is an error that names them.
  for path in glob.glob(os.path.join(run_dir, "checkpoints", "ckpt-*.npz")):
    with open(path, "r+b") as f:
      f.seek(60)
      f.write(b"garbage")
  out = run("--run_dir", run_dir, "--resume", check=False)
  assert out.returncode == 2 and "no checkpoint in" in out.stderr and "Traceback" not in out.stderr


@pytest.mark.slow  # ~40 s; make test-all runs it
def test_sac_ctrl_c_then_resume(tmp_path, interrupted):
  """`bangbang-train --agent sac`: a SIGINT mid-run stops it cleanly with its checkpoint, and
  `--resume` continues the SAC learner from it."""
  run_dir = str(tmp_path / "run")
  actor_log = os.path.join(run_dir, "logs", "actor.csv")
  code, stdout, stderr = interrupted(
      LAUNCH + ["--agent", "sac", "--head", "gaussian", "--run_dir", run_dir,
                "--num_env_steps", "100000"], actor_log, rows=2)
  assert code == 0 and "Traceback" not in stderr, stderr[-3000:]
  steps = int(re.search(r"done: (\d+) env steps", stdout).group(1))
  saved = checkpoint.latest(os.path.join(run_dir, "checkpoints"))
  assert saved.meta["counts"]["env_steps"] == steps and ".log_alpha" in saved.flat("learner")
  out = run("--agent", "sac", "--head", "gaussian", "--run_dir", run_dir, "--resume",
            "--num_env_steps", str(steps + 1000))
  assert f"done: {steps + 1000} env steps" in out.stdout
  resumed = checkpoint.latest(os.path.join(run_dir, "checkpoints"))
  assert resumed.meta["counts"]["learner_steps"] > saved.meta["counts"]["learner_steps"]
  learner = rows(os.path.join(run_dir, "logs", "learner.csv"))
  assert "loss/temperature" in learner[-1] and float(learner[-1]["dual/temperature"]) > 0


def tensorboard_tags(logdir):
  from tensorboard.backend.event_processing import event_accumulator
  events = event_accumulator.EventAccumulator(logdir)
  events.Reload()
  return set(events.Tags()["tensors"]) | set(events.Tags()["scalars"])


@pytest.mark.parametrize("agent,head", [("sac", "bang_bang"), ("mpo", "gaussian")])
def test_the_learner_never_samples_ahead_of_the_server(tmp_path, agent, head):
  """The single-process runner steps the learner only on items the server has completed: a
  sample below min_replay_size waits for an insert that this process, blocked in the sample,
  never makes. The schedule's estimate from step counts ran 3 items ahead of the server here
  (the study smoke's settings: sequences of 2, min_replay_size 50, action repeat 4) and the
  run hung; it must end, having trained."""
  out = run("--run_dir", str(tmp_path / "run"), "--agent", agent, "--head", head,
            "--num_env_steps", "250", "--set", "environment.action_repeat=4",
            "--set", "replay.min_replay_size=50", "--set", "replay.samples_per_insert=4.0",
            "--set", "sac.batch_size=8", "--set", "mpo.batch_size=8")
  learner_steps = int(re.search(r"done: 250 env steps, (\d+) learner steps", out.stdout).group(1))
  assert learner_steps > 0


def test_ctrl_c_stops_cleanly(tmp_path, interrupted):
  """SIGINT mid-run: exit code 0, no traceback, the final checkpoint and logs written."""
  run_dir = str(tmp_path / "run")
  actor_log = os.path.join(run_dir, "logs", "actor.csv")
  code, stdout, stderr = interrupted(LAUNCH + ["--run_dir", run_dir, "--num_env_steps", "100000"],
                                     actor_log, rows=2)
  assert code == 0, stderr[-3000:]
  assert "SIGINT: stopping" in stderr and "Traceback" not in stderr
  steps = int(re.search(r"done: (\d+) env steps", stdout).group(1))
  assert 2000 <= steps < 100000
  newest = sorted(glob.glob(os.path.join(run_dir, "checkpoints", "ckpt-*.npz")))[-1]
  assert checkpoint.load(newest).meta["counts"]["env_steps"] == steps
  assert int(rows(actor_log)[-1]["env_steps"]) <= steps


@pytest.mark.parametrize("args,message", [
    (["--task", "cartpole:flip"], "unknown task"),
    (["--policy", "bang"], "unknown policy head"),
    (["--set", "mpo.batchsize=3"], "unknown config key 'mpo.batchsize'"),
    (["--set", "mpo.batch_size=big"], "needs a int"),
    (["--agent", "dreamer"], "invalid choice: 'dreamer'"),
    (["--set", "agent=dreamer"], "unknown agent 'dreamer'; valid: mpo | sac | ppo"),
])
def test_bad_input_is_a_clear_error(tmp_path, args, message):
  out = run("--run_dir", str(tmp_path / "r"), *args, check=False)
  assert out.returncode == 2
  assert message in out.stderr and "Traceback" not in out.stderr
