"""The launch commands' answers to bad input and unusable run directories: a clear message,
exit code 2, and nothing created or lost. Also: resuming takes the run's saved config."""
import json
import os
import subprocess
import sys

import pytest

from bangbang_acme import cli
from bangbang_acme.experiment import load_config, save_config

RUNNERS = {"local": [sys.executable, "launch/run_local.py"],
           "distributed": [sys.executable, "launch/run_distributed.py"]}


def run(runner, *args):
  return subprocess.run(RUNNERS[runner] + list(args), capture_output=True, text=True,
                        timeout=120)


@pytest.mark.parametrize("runner", sorted(RUNNERS))
def test_resume_of_a_missing_directory_creates_nothing(tmp_path, runner):
  missing = tmp_path / "no-such-run"
  out = run(runner, "--resume", "--run_dir", str(missing))
  assert out.returncode == 2 and "does not exist" in out.stderr, out.stderr[-2000:]
  assert "Traceback" not in out.stderr and not missing.exists()


@pytest.mark.parametrize("runner", sorted(RUNNERS))
def test_a_directory_as_config_is_a_clear_error(tmp_path, runner):
  out = run(runner, "--config", "configs", "--run_dir", str(tmp_path / "r"))
  assert out.returncode == 2 and "is a directory" in out.stderr, out.stderr[-2000:]
  assert "Traceback" not in out.stderr and not (tmp_path / "r").exists()


@pytest.mark.parametrize("runner", sorted(RUNNERS))
def test_a_read_only_run_directory_is_a_clear_error(tmpfs, runner):
  read_only = tmpfs("1m", read_only=True)
  out = run(runner, "--config", "configs/smoke.toml", "--run_dir", str(read_only / "run"))
  assert out.returncode == 2, out.stderr[-2000:]
  assert "cannot write to the run directory" in out.stderr and "Traceback" not in out.stderr


def test_resume_takes_the_saved_config_and_refuses_changes(tmp_path):
  saved = load_config("configs/smoke.toml", ["seed=3"])
  save_config(saved, str(tmp_path / "config.json"))
  # No --config: the saved config, with budget keys as given.
  resumed = cli.resumed_config(str(tmp_path), fields={"num_env_steps": 9000})
  assert resumed.seed == 3 and resumed.network == saved.network
  assert resumed.num_env_steps == 9000
  # The same file and flags as the original run are fine; the run's config.json too.
  assert cli.resumed_config(str(tmp_path), "configs/smoke.toml", ["seed=3"]) == saved
  assert cli.resumed_config(str(tmp_path), str(tmp_path / "config.json")) == saved
  # A change of the experiment lists each difference.
  with pytest.raises(ValueError) as error:
    cli.resumed_config(str(tmp_path), "configs/cartpole_swingup.toml")
  assert "mpo.batch_size: 16 -> 64" in str(error.value) and "seed: 3 -> 0" in str(error.value)
  with pytest.raises(ValueError, match="policy: 'bang_bang' -> 'gaussian'"):
    cli.resumed_config(str(tmp_path), fields={"policy": "gaussian"})
  (tmp_path / "config.json").write_text("{broken")
  with pytest.raises(ValueError, match="cannot read"):
    cli.resumed_config(str(tmp_path))
  # What resume reads back is what was saved: the JSON round trip loses nothing.
  from bangbang_acme.experiment import config_from_dict
  assert config_from_dict(json.loads(json.dumps(saved.to_dict()))) == saved


def test_dockerignore_keeps_venv_runs_and_git_out_of_the_build_context():
  import fnmatch
  patterns = [line.strip().rstrip("/") for line in open(".dockerignore")
              if line.strip() and not line.startswith("#")]
  def ignored(path):
    parts = path.split("/")
    return any(fnmatch.fnmatch("/".join(parts[:i]), p.lstrip("/"))
               for p in patterns for i in range(1, len(parts) + 1))
  for path in (".venv/lib/python3.10/site.py", "runs/a/checkpoints/ckpt.npz", ".git/HEAD",
               "studies/runs/a/config.json",
               "bangbang_acme/__pycache__/x.pyc"):
    assert ignored(path), path
  for path in ("bangbang_acme/agents/mpo/learning.py", "requirements/lock.txt", "setup.py",
               "docker/entrypoint.sh", "configs/smoke.toml", "bangbang_acme/loopback.c"):
    assert not ignored(path), path


def test_the_progress_bar_keeps_its_total_past_the_limit():
  import io
  from bangbang_acme.progress import Progress
  stream = io.StringIO()
  progress = Progress(20000, stream=stream, bar=True)
  progress._last_line = 0
  progress.update(21000, 50, 1.0)
  progress.close()
  text = stream.getvalue()
  assert "20000/20000" in text and "21000step" not in text


def test_a_config_saved_before_clip_critic_actions_existed_keeps_training_unclipped():
  from bangbang_acme.experiment import config_from_dict
  saved = load_config("configs/cartpole_swingup.toml").to_dict()
  assert saved["network"].pop("clip_critic_actions") is True  # the default now
  assert config_from_dict(saved).network.clip_critic_actions is False
  saved["network"]["clip_critic_actions"] = True
  assert config_from_dict(saved).network.clip_critic_actions is True


def test_boolean_overrides_take_the_config_files_spelling():
  # `--set mpo.enumerate_actions=false` as in configs/paper.toml; Python's False still works.
  for raw, value in (("false", False), ("true", True), ("False", False)):
    assert load_config(None, [f"mpo.enumerate_actions={raw}"]).mpo.enumerate_actions is value
  with pytest.raises(ValueError, match="needs a bool, got 'maybe'"):
    load_config(None, ["mpo.enumerate_actions=maybe"])


def test_task_loads_its_config_file_and_config_files_stack(capsys):
  """`--task walker:walk` loads configs/walker_walk.toml; `--config` stacks, later files
  overriding earlier ones; `--print_config` prints the resolved config and starts nothing."""
  from bangbang_acme.experiment import load_config
  assert cli.main(["--task", "walker:walk", "--print_config"]) == 0
  printed = capsys.readouterr().out
  assert 'task = "walker:walk"' in printed and "num_env_steps = 1000000" in printed
  assert cli.main(["--task", "walker:walk", "--config", "configs/paper.toml", "--head",
                   "gaussian", "--set", "mpo.num_samples=30", "--print_config"]) == 0
  printed = capsys.readouterr().out
  assert "num_env_steps = 1000000" in printed and "batch_size = 256" in printed
  assert 'policy = "gaussian"' in printed and "num_samples = 30" in printed
  # Later --config files win; the printed TOML reads back to the same config.
  assert cli.main(["--config", "configs/paper.toml", "--config", "configs/smoke.toml",
                   "--print_config"]) == 0
  printed = capsys.readouterr().out
  stacked = load_config(["configs/paper.toml", "configs/smoke.toml"])
  assert "num_env_steps = 3000" in printed
  assert stacked.mpo.batch_size == load_config("configs/smoke.toml",
                                               base=load_config("configs/paper.toml")
                                               ).mpo.batch_size
  import tempfile
  with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as f:
    f.write(printed)
  assert load_config(f.name) == stacked
  os.unlink(f.name)
  # A task without a file of its own takes the defaults.
  assert cli.main(["--task", "reacher:easy", "--print_config"]) == 0
  assert "num_env_steps = 200000" in capsys.readouterr().out
  # Errors name the program.
  assert cli.main(["--task", "walker:walk", "--set", "mpo.batchsize=3", "--print_config"]) == 2
  assert "bangbang-train: error: unknown config key 'mpo.batchsize'" in capsys.readouterr().err


def _hold_lock(run_dir):
  """A process that takes the run directory's lock, says so, and waits to be killed."""
  code = ("import sys, time; from bangbang_acme import runs; runs.lock_run_dir(sys.argv[1]); "
          "print('locked', flush=True); time.sleep(600)")
  holder = subprocess.Popen([sys.executable, "-c", code, str(run_dir)], stdout=subprocess.PIPE,
                            text=True)
  assert holder.stdout.readline().strip() == "locked"
  return holder


@pytest.mark.parametrize("runner", sorted(RUNNERS))
def test_a_run_directory_another_process_trains_in_is_a_clear_error(tmp_path, runner):
  run_dir = tmp_path / "run"
  run_dir.mkdir()
  save_config(load_config("configs/smoke.toml"), str(run_dir / "config.json"))
  before = (run_dir / "config.json").read_text()
  holder = _hold_lock(run_dir)
  try:
    out = run(runner, "--resume", "--run_dir", str(run_dir))
    assert out.returncode == 2, out.stderr[-2000:]
    assert f"another process (pid {holder.pid}) is training in" in out.stderr
    assert "Traceback" not in out.stderr
    assert (run_dir / "config.json").read_text() == before
    assert sorted(os.listdir(run_dir)) == [".lock", "config.json"]
  finally:
    holder.kill()
    holder.wait()


def test_the_lock_of_a_killed_process_is_gone(tmp_path):
  """SIGKILL leaves no stale lock: the next trainer takes it; the same process may take it again."""
  from bangbang_acme import runs
  from bangbang_acme.run_dir import RunDirError
  holder = _hold_lock(tmp_path)
  try:
    with pytest.raises(RunDirError, match=f"pid {holder.pid}"):
      runs.lock_run_dir(str(tmp_path))
  finally:
    holder.kill()
    holder.wait()
  runs.lock_run_dir(str(tmp_path))
  runs.lock_run_dir(str(tmp_path))  # this process holds it already
  assert (tmp_path / runs.LOCK_FILE).read_text().strip() == str(os.getpid())
