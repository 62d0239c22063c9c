"""bench/learning.py --smoke: two real runs one after another, their table, CSVs and figure;
bench/ablations.py's variants and table; every bench script imports and parses its flags."""
import argparse
import csv
import math
import os
import subprocess
import sys

import pytest


@pytest.mark.slow  # ~40 s (two training runs and four --report calls); make test-all runs it
def test_smoke_writes_runs_evaluations_and_figure(tmp_path):
  out = tmp_path / "bench"
  # The single-process runner, which evaluates the sampled policy too when asked.
  done = subprocess.run([sys.executable, "bench/learning.py", "--smoke", "--runner", "local",
                         "--set", "eval_sampled_episodes=1", "--out", str(out)],
                        capture_output=True, text=True, timeout=600)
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
  # The sampled policy's column is filled: a 1000-step cartpole return, in [0, 1000].
  assert all(0.0 <= float(e["sampled_return"]) <= 1000.0 for e in evaluations)
  for run in runs:  # nan exactly when no sampled evaluation reached 700, else the lowest after
    sampled = [float(e["sampled_return"]) for e in evaluations if e["head"] == run["head"]]
    lowest = float(run["sampled_lowest_after_700"])
    reached = [i for i, r in enumerate(sampled) if r >= 700]
    assert math.isnan(lowest) if not reached else lowest == min(sampled[reached[0]:])
  assert os.path.getsize(out / "sampled.png") > 10_000 and "sampled policy:" in done.stdout
  assert "| gaussian | 1 |" in done.stdout and "| bang_bang | 1 |" in done.stdout
  # A second call reads the finished runs back instead of training again.
  again = subprocess.run([sys.executable, "bench/learning.py", "--smoke", "--runner", "local",
                          "--set", "eval_sampled_episodes=1", "--out", str(out)],
                         capture_output=True, text=True, timeout=120)
  assert again.returncode == 0 and "run_local.py" not in again.stdout
  assert list(csv.DictReader(open(out / "runs.csv"))) == runs
  # --report reads what is finished and trains nothing, not even the runs that are missing.
  report = [sys.executable, "bench/learning.py", "--report", "--heads",
            "gaussian,bang_off_bang,bang_bang", "--seeds", "0,1", "--thresholds", "50,100"]
  read = subprocess.run(report + ["--out", str(out)], capture_output=True, text=True,
                        timeout=120)
  assert read.returncode == 0, read.stderr[-2000:]
  assert sorted(os.listdir(out / "runs")) == ["bang_bang-s0", "bang_bang-s0.log",
                                              "gaussian-s0", "gaussian-s0.log"]
  assert [(r["head"], r["seed"]) for r in csv.DictReader(open(out / "runs.csv"))] == [
      ("gaussian", "0"), ("bang_bang", "0")]
  empty = subprocess.run(report + ["--out", str(tmp_path / "empty")], capture_output=True,
                         text=True, timeout=120)
  assert empty.returncode != 0 and "no finished runs" in empty.stderr
  assert not os.path.exists(tmp_path / "empty" / "runs")
  # A run another command trained (only its evaluator CSV, as a study folder holds it) is read
  # from that CSV: the same returns at the same env steps.
  import shutil
  os.makedirs(out / "runs" / "gaussian-s1" / "logs")
  shutil.copy(out / "runs" / "gaussian-s0" / "logs" / "evaluator.csv",
              out / "runs" / "gaussian-s1" / "logs" / "evaluator.csv")
  read = subprocess.run(report + ["--out", str(out)], capture_output=True, text=True,
                        timeout=120)
  assert read.returncode == 0, read.stderr[-2000:]
  rows = list(csv.DictReader(open(out / "evaluations.csv")))
  by_seed = {seed: [(e["env_steps"], e["return"]) for e in rows
                    if e["head"] == "gaussian" and e["seed"] == seed] for seed in ("0", "1")}
  assert by_seed["1"] == by_seed["0"] and len(by_seed["1"]) == 2
  # Its seconds count from its start where provenance.json records one stretch.
  import datetime
  import json
  first = float(next(csv.DictReader(open(out / "runs" / "gaussian-s1" / "logs" /
                                         "evaluator.csv")))["time"])
  started = datetime.datetime.fromtimestamp(int(first) - 30, datetime.timezone.utc)
  (out / "runs" / "gaussian-s1" / "provenance.json").write_text(json.dumps(
      [{"time": started.strftime("%Y-%m-%dT%H:%M:%SZ"), "commit": "x"}]))
  subprocess.run(report + ["--out", str(out)], check=True, capture_output=True, timeout=120)
  seconds = [float(e["seconds"]) for e in csv.DictReader(open(out / "evaluations.csv"))
             if e["head"] == "gaussian" and e["seed"] == "1"]
  assert 30 <= seconds[0] < 31


def test_every_ablation_variant_is_a_valid_config_that_differs_from_the_defaults(monkeypatch):
  monkeypatch.syspath_prepend("bench")
  import ablations
  from bangbang_acme.experiment import load_config
  args = argparse.Namespace(
      config="configs/cartpole_swingup.toml", task="cartpole:swingup", runner="local",
      num_env_steps=1000, eval_every=500, num_actors=2)
  defaults = load_config("configs/cartpole_swingup.toml")
  for name in ablations.VARIANTS:
    run = ablations.run_args(args, name)
    config = load_config(run.config, run.overrides)  # raises on an unknown key or bad value
    assert config.task == "cartpole:swingup"
    assert (config == defaults) == (name == "defaults"), name


def test_ablation_table_from_recorded_runs(tmp_path, monkeypatch, capsys):
  """The table's cells from given evaluations (train replaced: one piece, no training)."""
  monkeypatch.syspath_prepend("bench")
  import ablations
  curves = {0: [(5000, 10, 100.0), (10000, 20, 600.0)], 1: [(5000, 12, 200.0), (10000, 25, 400.0)]}

  def fake_train(run, head, seed, run_dir):
    evaluations = [dict(env_steps=s, seconds=t, **{"return": r}) for s, t, r in curves[seed]]
    return {"head": head, "seed": seed, "wall_seconds": 30.0, "env_steps": 10000,
            "learner_steps": 2500, "sgd_steps_per_second": 2500 / 30.0, "evaluations": evaluations}
  monkeypatch.setattr(ablations.learning, "train", fake_train)
  assert ablations.main(["--only", "defaults", "--at", "5000,10000", "--out", str(tmp_path)]) == 0
  row = open(tmp_path / "ablations.md").read().splitlines()[2]
  cells = [c.strip() for c in row.strip("|").split("|")]
  assert cells[0] == "defaults"
  assert cells[2:5] == ["150 ± 50", "500 ± 100", "325 ± 25"]  # at 5k, at 10k, mean of evals
  assert cells[5] == "10000 ± 0 (1/2) / 20 ± 0 (1/2)"  # only seed 0 reaches 500
  assert cells[6] == "0.250 ± 0.000"


def test_summary_of_given_curves_first_reaching_lowest_after_and_final_over_best(monkeypatch):
  monkeypatch.syspath_prepend("bench")
  import learning
  returns = [100.0, 720.0, 650.0, 810.0, 790.0]
  result = {"head": "gaussian", "seed": 0, "wall_seconds": 50.0, "env_steps": 5000,
            "learner_steps": 1000, "sgd_steps_per_second": 20.0, "env_steps_per_second": 100.0,
            "evaluations": [{"env_steps": 1000 * (i + 1), "seconds": 10.0 * (i + 1), "return": r}
                            for i, r in enumerate(returns)]}
  row, = learning.summarise([result], [700, 800, 900], steady=700)
  assert (row["steps_to_700"], row["seconds_to_700"]) == (2000, 20.0)
  assert (row["steps_to_800"], row["seconds_to_800"]) == (4000, 40.0)
  assert math.isnan(row["steps_to_900"])
  assert row["lowest_after_700"] == 650.0  # the dip after the first evaluation above 700
  assert row["final_over_best"] == 790.0 / 810.0
  never, = learning.summarise([dict(result, evaluations=result["evaluations"][:1])], [700])
  assert math.isnan(never["lowest_after_700"]) and never["final_over_best"] == 1.0
  assert math.isnan(row["sampled_lowest_after_700"])  # greedy evaluations only
  # With eval_sampled_episodes, the sampled policy's returns get their own steady-climb column.
  sampled = [500.0, 710.0, 760.0, 700.0, 820.0]
  both = dict(result, evaluations=[dict(e, sampled_return=r)
                                   for e, r in zip(result["evaluations"], sampled)])
  row, = learning.summarise([both], [700], steady=700)
  assert row["lowest_after_700"] == 650.0 and row["sampled_lowest_after_700"] == 700.0


BENCH = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "bench")


@pytest.mark.parametrize("script", sorted(name[:-3] for name in os.listdir(BENCH)
                                          if name.endswith(".py")))
def test_every_bench_script_imports_and_parses(script):
  # The benchmarks share helpers (bench/learner.py's); a renamed one breaks the others at import.
  done = subprocess.run([sys.executable, f"bench/{script}.py", "--help"], capture_output=True,
                        text=True, timeout=120)
  assert done.returncode == 0, done.stderr[-2000:]
  assert "usage:" in done.stdout


def test_a_peers_line_takes_its_heads_colour_dashed(monkeypatch):
  monkeypatch.syspath_prepend(BENCH)
  import learning
  from bangbang_acme.studies.base import head_style
  assert learning.peer_style("sb3_ppo_bang_bang") == (head_style("bang_bang"), "--")
  assert learning.peer_style("sb3_sac_gaussian") == (head_style("gaussian"), "--")
  assert learning.peer_style("bang_off_bang") == (head_style("bang_off_bang"), "-")
