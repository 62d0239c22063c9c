"""A short real run through the launch script: logs and checkpoint written, resume continues the
step count, a corrupt checkpoint gives the documented error, bad input a clear one."""
import csv
import glob
import json
import os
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


def test_run_resume_and_corrupt_checkpoint(tmp_path):
  run_dir = str(tmp_path / "run")
  out = run("--run_dir", run_dir, "--num_env_steps", "2000")
  assert "done: 2000 env steps" in out.stdout
  assert "Traceback" not in out.stderr and "Exception ignored" not in out.stderr
  config = json.load(open(os.path.join(run_dir, "config.json")))
  assert config["task"] == "cartpole:swingup" and config["num_env_steps"] == 2000
  learner = rows(os.path.join(run_dir, "logs", "learner.csv"))
  assert len(learner) > 10 and "loss/critic" in learner[0] and "policy/saturation" in learner[0]
  assert rows(os.path.join(run_dir, "logs", "actor.csv"))[-1]["env_steps"] == "2000"
  evaluations = rows(os.path.join(run_dir, "logs", "evaluator.csv"))
  assert evaluations and float(evaluations[-1]["return_mean"]) >= 0
  first, = glob.glob(os.path.join(run_dir, "checkpoints", "ckpt-*.pkl"))
  saved = checkpoint.load(first)
  assert saved["counts"]["env_steps"] == 2000

  # A new run into the same directory is refused; --resume continues the step count.
  refused = run("--run_dir", run_dir, "--num_env_steps", "2000", check=False)
  assert refused.returncode == 2 and "--resume" in refused.stderr
  out = run("--run_dir", run_dir, "--resume", "--set", "seed=5", check=False)
  assert out.returncode == 2 and "different config" in out.stderr  # the config must match
  out = run("--run_dir", run_dir, "--resume", "--num_env_steps", "3000")
  assert "resumed from" in out.stderr and "done: 3000 env steps" in out.stdout
  newest = sorted(glob.glob(os.path.join(run_dir, "checkpoints", "ckpt-*.pkl")))[-1]
  resumed = checkpoint.load(newest)
  assert resumed["counts"]["env_steps"] == 3000
  assert resumed["counts"]["learner_steps"] > saved["counts"]["learner_steps"]
  assert int(resumed["learner"].steps) == resumed["counts"]["learner_steps"]
  first = newest

  # Corrupt the newest checkpoint: the error names it and the file is kept as it was.
  with open(first, "r+b") as f:
    f.seek(100)
    f.write(b"garbage")
  with pytest.raises(checkpoint.CheckpointError, match="corrupt"):
    checkpoint.load(first)
  # Resuming skips it (saying so) for the newest good one, which stays as it was.
  good = os.path.join(run_dir, "checkpoints", "ckpt-000000002000.pkl")
  before = open(good, "rb").read()
  out = run("--run_dir", run_dir, "--resume", "--num_env_steps", "3000")
  assert "corrupt" in out.stderr and "ckpt-000000002000.pkl at 2000 env steps" in out.stderr
  assert open(good, "rb").read() == before
  assert checkpoint.load(first)["counts"]["env_steps"] == 3000  # rewritten whole by that run
  # With every checkpoint corrupt, resuming is an error that names them.
  for path in glob.glob(os.path.join(run_dir, "checkpoints", "ckpt-*.pkl")):
    with open(path, "r+b") as f:
      f.seek(60)
      f.write(b"garbage")
  out = run("--run_dir", run_dir, "--resume", check=False)
  assert out.returncode == 2 and "no checkpoint in" in out.stderr and "Traceback" not in out.stderr


@pytest.mark.parametrize("args,message", [
    (["--task", "cartpole:flip"], "unknown task"),
    (["--policy", "bang"], "unknown policy head"),
    (["--set", "mpo.batchsize=3"], "unknown config key 'mpo.batchsize'"),
    (["--set", "mpo.batch_size=big"], "needs a int"),
])
def test_bad_input_is_a_clear_error(tmp_path, args, message):
  out = run("--run_dir", str(tmp_path / "r"), *args, check=False)
  assert out.returncode == 2
  assert message in out.stderr and "Traceback" not in out.stderr
