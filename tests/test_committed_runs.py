"""Committed results standing in for runs a machine lacks (`bangbang-study --committed`), on
the heads study's smoke runs (the session's `out` fixture, tests/conftest.py)."""
import json
import os

from bangbang_acme.studies import base
from study_commands import SMOKE, study


def test_committed_runs_are_done_on_a_machine_without_them(out, tmp_path):
  """A results folder (as docs/results/ is) stands in for runs the runs folder lacks, as on a
  new machine: nothing trains, the data and per-run analyses come from there; a run whose
  committed config or budget is not the study's is not taken."""
  import shutil
  committed, empty = str(tmp_path / "committed"), str(tmp_path / "runs")
  study("histograms", *SMOKE, "--out", out)
  for name in ("heads", "histograms"):
    shutil.copytree(os.path.join(out, name), os.path.join(committed, name))
  with open(os.path.join(committed, "histograms", "table.md")) as f:
    histograms_table = f.read()
  new = str(tmp_path / "new")
  for name in ("heads", "histograms"):
    result = study(name, *SMOKE, "--out", new, "--runs_dir", empty, "--committed", committed)
    assert "training" not in result.stdout, result.stdout
    assert "3 of 3 runs are complete in" in result.stdout
    with open(os.path.join(committed, name, "manifest.json")) as f, \
         open(os.path.join(new, name, "manifest.json")) as g:
      assert json.load(f) == json.load(g)
  # An export into the committed folder itself (scripts/sweep.sh export) keeps its runs.
  result = study("heads", *SMOKE, "--no_train", "--out", committed, "--runs_dir", empty,
                 "--committed", committed)
  assert "--no_train: 3 of 3 runs are complete" in result.stdout
  with open(os.path.join(committed, "heads", "manifest.json")) as f, \
       open(os.path.join(new, "heads", "manifest.json")) as g:
    assert json.load(f) == json.load(g)
  # One run complete here and two only committed: each keeps its own analysis.
  mixed_runs, mixed = str(tmp_path / "mixed-runs"), str(tmp_path / "mixed")
  gaussian = base.RunSpec("cartpole:swingup", "gaussian", 0).key
  shutil.copytree(os.path.join(out, "runs", gaussian), os.path.join(mixed_runs, gaussian))
  study("histograms", *SMOKE, "--out", mixed, "--runs_dir", mixed_runs, "--committed", committed)
  for head in base.HEADS:
    key = base.RunSpec("cartpole:swingup", head, 0).key
    assert os.path.exists(os.path.join(mixed, "histograms", "runs", key, "histogram.json")), key
  assert not os.path.exists(empty)
  with open(os.path.join(new, "histograms", "table.md")) as f:
    assert f.read() == histograms_table
  gaussian = base.RunSpec("cartpole:swingup", "gaussian", 0).key
  assert os.path.exists(os.path.join(new, "histograms", "runs", gaussian, "histogram.json"))
  status = study("heads", *SMOKE, "--out", new, "--runs_dir", empty, "--committed", committed,
                 "--status")
  assert "3/3 runs done" in status.stdout and status.stdout.count("done (committed)") == 3
  # Another budget, or a config that is not the study's: those runs are not done.
  status = study("heads", *SMOKE, "--num_env_steps", "500", "--out", new, "--runs_dir", empty,
                 "--committed", committed, "--status")
  assert "0/3 runs done" in status.stdout
  def change(key, section, name_):  # in both folders: heads would take the run from either
    for name in ("heads", "histograms"):
      path = os.path.join(committed, name, "runs", key, "config.json")
      with open(path) as f:
        config = json.load(f)
      config[section][name_] += 1
      with open(path, "w") as f:
        json.dump(config, f)
  change(gaussian, "mpo", "num_samples")
  # An agent's section that the run does not train with (a default changed since) is no
  # difference: this MPO run is still done.
  bang_bang = base.RunSpec("cartpole:swingup", "bang_bang", 0).key
  change(bang_bang, "ppo", "kl_threshold")
  status = study("heads", *SMOKE, "--out", new, "--runs_dir", empty, "--committed", committed,
                 "--status")
  assert "2/3 runs done" in status.stdout and f"{gaussian:<52} missing" in status.stdout
  assert f"{bang_bang:<52} done (committed)" in status.stdout


def test_a_curves_study_takes_committed_runs_from_another_studys_folder(out, tmp_path):
  """A run key and config name one run: `heads` takes it from another study's committed folder
  (its evaluator log, not that study's analyses); `histograms`, whose analysis needs the run's
  checkpoint, does not."""
  import shutil
  committed, empty, new = (str(tmp_path / name) for name in ("committed", "runs", "new"))
  shutil.copytree(os.path.join(out, "heads"), os.path.join(committed, "other"))
  gaussian = base.RunSpec("cartpole:swingup", "gaussian", 0).key
  with open(os.path.join(committed, "other", "runs", gaussian, "analysis.json"), "w") as f:
    f.write("{}")
  result = study("heads", *SMOKE, "--out", new, "--runs_dir", empty, "--committed", committed)
  assert "training" not in result.stdout and "3 of 3 runs are complete in" in result.stdout
  data = os.path.join(new, "heads", "runs", gaussian)
  assert os.path.exists(os.path.join(data, "logs", "evaluator.csv"))
  assert not os.path.exists(os.path.join(data, "analysis.json"))
  status = study("histograms", *SMOKE, "--runs_dir", empty, "--committed", committed,
                 "--status")
  assert "0/3 runs done" in status.stdout


def test_another_training_of_a_committed_run_leaves_it_in_place(out, tmp_path):
  """An export into the committed folder (scripts/sweep.sh export) takes a run complete in the
  runs folder when the committed one is its own copy, but keeps the committed run when the runs
  folder's is another training of it (retrained there because checkpoints are not committed,
  as cloning retrains its teachers)."""
  import shutil
  committed, runs_dir = str(tmp_path / "committed"), str(tmp_path / "runs")
  shutil.copytree(os.path.join(out, "heads"), os.path.join(committed, "heads"))
  shutil.copytree(os.path.join(out, "runs"), runs_dir)
  gaussian, bang_bang = (base.RunSpec("cartpole:swingup", head, 0).key
                         for head in ("gaussian", "bang_bang"))
  def evaluator(folder, key):
    return os.path.join(folder, key, "logs", "evaluator.csv")
  for key in (gaussian, bang_bang):  # new returns in the runs folder's copy of both runs
    with open(evaluator(runs_dir, key)) as f:
      header, *rows = f.read().splitlines()
    fields = rows[-1].split(",")
    fields[header.split(",").index("return_mean")] = "12345.0"
    with open(evaluator(runs_dir, key), "w") as f:
      f.write("\n".join([header, *rows[:-1], ",".join(fields)]) + "\n")
  path = os.path.join(runs_dir, gaussian, "provenance.json")
  with open(path) as f:
    provenance = json.load(f)
  provenance[0]["time"] = "2030-01-01T00:00:00Z"  # the Gaussian: another training of it
  with open(path, "w") as f:
    json.dump(provenance, f)
  with open(evaluator(os.path.join(committed, "heads", "runs"), gaussian)) as f:
    before = f.read()
  result = study("heads", *SMOKE, "--no_train", "--out", committed, "--runs_dir", runs_dir,
                 "--committed", committed)
  assert f"other trainings of committed runs; the committed ones are kept: {gaussian} (" \
      in result.stdout, result.stdout
  data = os.path.join(committed, "heads", "runs")
  with open(evaluator(data, gaussian)) as f:
    assert f.read() == before
  with open(evaluator(data, bang_bang)) as f:
    assert "12345.0" in f.read()
