"""bench/learning.py --smoke: two real runs one after another, their table, CSVs and figure."""
import csv
import os
import subprocess
import sys


def test_smoke_writes_runs_evaluations_and_figure(tmp_path):
  out = tmp_path / "bench"
  done = subprocess.run([sys.executable, "bench/learning.py", "--smoke", "--runner", "local",
                         "--out", str(out)], capture_output=True, text=True, timeout=600)
  assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
  runs = list(csv.DictReader(open(out / "runs.csv")))
  assert [(r["head"], r["seed"]) for r in runs] == [("gaussian", "0"), ("bang_bang", "0")]
  evaluations = list(csv.DictReader(open(out / "evaluations.csv")))
  for run in runs:
    mine = [e for e in evaluations if e["head"] == run["head"]]
    assert [int(e["env_steps"]) for e in mine] == [1000, 2000]
    seconds = [float(e["seconds"]) for e in mine]
    assert 0 < seconds[0] < seconds[1] <= float(run["wall_seconds"])
    assert float(run["sgd_steps_per_second"]) > 0 and int(run["learner_steps"]) > 0
    assert float(run["final_return"]) == float(mine[-1]["return"])
    for threshold in ("50", "100"):  # reached at an evaluation, or not at all
      steps = run[f"steps_to_{threshold}"]
      assert steps == "nan" or int(float(steps)) in (1000, 2000)
  assert os.path.getsize(out / "learning.png") > 10_000
  assert "| gaussian | 1 |" in done.stdout and "| bang_bang | 1 |" in done.stdout
  # A second call reads the finished runs back instead of training again.
  again = subprocess.run([sys.executable, "bench/learning.py", "--smoke", "--runner", "local",
                          "--out", str(out)], capture_output=True, text=True, timeout=120)
  assert again.returncode == 0 and "run_local.py" not in again.stdout
  assert list(csv.DictReader(open(out / "runs.csv"))) == runs
