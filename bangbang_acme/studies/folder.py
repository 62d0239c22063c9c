"""A study's folder (`<out>/<name>/`): beside its figures and tables, the data they are drawn
from: `manifest.json` (the runs, their budgets, runners and commits) and, per run,
`runs/<key>/config.json`, `runs/<key>/logs/evaluator.csv`, `runs/<key>/provenance.json` and
whatever per-run files the study adds (e.g. `histogram.json`). All small text: the folder is
what docs/results/ commits, and `bangbang-study NAME --report` redraws from it alone."""
from __future__ import annotations

import dataclasses
import json
import os

from bangbang_acme import runs
from bangbang_acme.experiment import trains_the_same
from bangbang_acme.run_dir import atomic_write
from bangbang_acme.studies.base import Options, RunSpec, run_config, run_dir

MANIFEST = "manifest.json"
DATA_FILES = ("config.json", "logs/evaluator.csv", "provenance.json")


def data_dir(out_dir: str, spec: RunSpec) -> str:
  return os.path.join(out_dir, "runs", spec.key)


def read_run_data(out_dir: str, spec: RunSpec, name: str) -> dict:
  """A study's per-run file `name` (JSON) from its folder; a clear error if it is not there."""
  path = os.path.join(data_dir(out_dir, spec), name)
  if not os.path.exists(path):
    raise ValueError(f"{path} is missing (a folder written before the study kept it, or its "
                     "analysis did not finish): run the study without --report to remake it")
  with open(path) as f:
    return json.load(f)


def latest_checkpoint(directory: str):
  """The run's newest good checkpoint, or None (none yet, or none that loads)."""
  from bangbang_acme import checkpoint
  try:
    return checkpoint.latest(os.path.join(directory, "checkpoints"))
  except checkpoint.CheckpointError:
    return None


def analysed(data_path: str, run_directory: str, **settings):
  """(source, up to date): `source` names what a study's per-run analysis is made from (the
  run's newest checkpoint and the analysis' `settings`, e.g. episodes); up to date when
  `data_path` already holds an analysis of that same source, so the rollouts need not run
  again (a complete run's checkpoint never changes)."""
  saved = latest_checkpoint(run_directory)
  source = {"checkpoint": os.path.basename(saved.path) if saved else None, **settings}
  try:
    with open(data_path) as f:
      return source, json.load(f).get("source") == source
  except (OSError, ValueError, AttributeError):
    return source, False


def runner_of(saved) -> str:
  """'local' or 'distributed' from a checkpoint (`latest_checkpoint`), '?' without one."""
  return saved.meta.get("runner", "?") if saved else "?"


def env_steps_done(directory: str, saved) -> int:
  """Env steps a run has trained: its checkpoint's count, or the distributed program's counter
  where that is fresher."""
  steps = int(saved.meta.get("counts", {}).get("env_steps", 0)) if saved else 0
  try:
    with open(os.path.join(directory, runs.COUNTER_FILE)) as f:
      steps = max(steps, int(json.load(f)["counts"]["env_steps"]))
  except (OSError, ValueError, KeyError, TypeError):
    pass
  return steps


def committed_runs(options: Options, name: str, specs_and_budgets, shared: bool = False) -> dict:
  """key -> manifest entry (plus the `folder` it is in) of each run that `options.committed`'s
  folder of study `name` (e.g. docs/results/heads/) holds complete, with the config this study
  would train it with. Such a run is done: it is not trained again, and its data comes from
  there. So a new machine, whose runs folder is empty, trains only what the committed results
  lack. A run complete in the runs folder too is the runs folder's when it is the same training
  as the committed one (its checkpoint is there, so its analyses can be made again); another
  training of it (one retrained because checkpoints are not committed, e.g. a cloning teacher)
  leaves the committed run in place, and its entry names it under `replaces`. `shared`: a study
  that keeps no per-run analysis (its curves are its evaluator logs) also takes such a run from
  another study's folder (a run key and config name one run: algorithms' MPO runs are the heads
  runs). Checkpoints are not committed, so an analysis that a folder does not hold cannot be
  made."""
  if not options.committed:
    return {}
  folders = [os.path.join(options.committed, name)]
  if shared and os.path.isdir(options.committed):
    folders += sorted(os.path.join(options.committed, other)
                      for other in os.listdir(options.committed) if other != name)
  found, settled = {}, set()  # settled: the runs folder's own training is the committed one
  wanted = [(spec, budget, run_dir(options, spec)) for spec, budget in specs_and_budgets]
  for folder in folders:
    try:
      _, manifest = read_manifest(folder)
    except ValueError:
      continue
    if manifest.get("smoke") != bool(options.smoke):
      continue
    entries = {e["key"]: e for e in manifest["runs"]}
    for spec, budget, here in wanted:
      entry = entries.get(spec.key)
      if (spec.key in found or spec.key in settled or entry is None
          or int(entry["budget"]) != budget or int(entry["env_steps"]) < budget):
        continue
      try:
        saved = runs.read_config(data_dir(folder, spec))
      except (FileNotFoundError, ValueError):
        continue
      if not trains_the_same(saved, run_config(spec, options, budget)):
        continue
      if not runs.is_complete(here, budget):
        found[spec.key] = dict(entry, folder=folder)
      elif same_training(here, data_dir(folder, spec)):
        settled.add(spec.key)
      else:
        found[spec.key] = dict(entry, folder=folder, replaces=here)
  return found


def same_training(run_directory: str, data_directory: str) -> bool:
  """Whether two folders hold one training of a run: the same first entry (the start: time,
  commit, machine) in their provenance (`runs.record_provenance`)."""
  first = [runs.read_provenance(d)[:1] for d in (run_directory, data_directory)]
  return bool(first[0]) and first[0] == first[1]


def _copy_files(source: str, target: str, names=None):
  """The files `names` (relative paths; default: every file) under `source` to the same place
  under `target`, each written atomically."""
  if names is None:
    names = [os.path.relpath(os.path.join(parent, n), source)
             for parent, _, files in os.walk(source) for n in files]
  for name in names:
    path = os.path.join(source, name)
    if os.path.exists(path):
      with open(path, "rb") as f:
        atomic_write(os.path.join(target, name), f.read(), mode="wb")


def export(options: Options, specs_and_budgets, out_dir: str, collect=None, log=print):
  """Copies each run's small files into `out_dir/runs/<key>/` and writes the manifest.
  `collect(spec, run_directory, data_directory)` adds a study's own per-run files. A run that
  is done in the committed results (`committed_runs`) keeps its data and entry from there."""
  entries, name = [], os.path.basename(os.path.normpath(out_dir))
  committed = committed_runs(options, name, specs_and_budgets, shared=collect is None)
  for spec, budget in specs_and_budgets:
    source, target = run_dir(options, spec), data_dir(out_dir, spec)
    if spec.key in committed:
      entry = dict(committed[spec.key])
      folder = entry.pop("folder")
      entry.pop("replaces", None)
      if os.path.basename(folder) != name:  # another study's: its run, not its analyses
        _copy_files(data_dir(folder, spec), target, DATA_FILES)
      elif os.path.realpath(folder) != os.path.realpath(out_dir):
        _copy_files(data_dir(folder, spec), target)
      entries.append(entry)
      continue
    _copy_files(source, target, DATA_FILES)
    if collect is not None:
      collect(spec, source, target)
    saved = latest_checkpoint(source)
    entries.append({**dataclasses.asdict(spec), "overrides": list(spec.overrides),
                    "key": spec.key, "budget": int(budget), "runner": runner_of(saved),
                    "commits": sorted({e.get("commit") or "unknown"
                                       for e in runs.read_provenance(source)}),
                    "env_steps": env_steps_done(source, saved)})
  atomic_write(os.path.join(out_dir, MANIFEST), json.dumps(
      {"smoke": bool(options.smoke), "runs": entries}, indent=1))
  log(f"exported {len(entries)} run(s) into {os.path.join(out_dir, 'runs')}"
      + (f" ({len(committed)} of them as committed in {options.committed})" if committed
         else ""))


def read_manifest(out_dir: str):
  """(specs_and_budgets, manifest) of a study folder that `export` wrote; a clear error if
  there is none."""
  path = os.path.join(out_dir, MANIFEST)
  if not os.path.exists(path):
    raise ValueError(f"{out_dir} holds no {MANIFEST}: it is not a study's results folder. Run "
                     "the study (without --report) first, or pass the --out that holds it")
  with open(path) as f:
    manifest = json.load(f)
  specs = [(RunSpec(e["task"], e["head"], int(e["seed"]), e["variant"], tuple(e["overrides"])),
            int(e["budget"])) for e in manifest["runs"]]
  return specs, manifest


def manifest_line(manifest: dict, budgets: str | None = None) -> str:
  """The budgets (per task unless given), seeds, runners and commits of a study's runs, for
  its table."""
  entries = manifest["runs"]
  budgets = budgets or ", ".join(f"{t} {b:,} env steps" for t, b in sorted(
      {(e["task"], e["budget"]) for e in entries}))
  seeds = sorted({e["seed"] for e in entries})
  runners = sorted({e["runner"] for e in entries})
  commits = sorted({c[:10] if c != "unknown" else c for e in entries for c in e["commits"]})
  return (f"Budgets: {budgets}; seeds {', '.join(map(str, seeds))}; {' and '.join(runners)} "
          f"runner; trained at commit(s) {', '.join(commits) or 'unknown'}"
          + ("; SMOKE (tiny networks, not results)" if manifest.get("smoke") else "") + ".\n")


def stamp_smoke(figure, manifest: dict):
  """Writes SMOKE across a figure drawn from smoke runs."""
  if manifest.get("smoke"):
    figure.text(0.5, 0.5, "SMOKE", fontsize=60, color="grey", alpha=0.35, ha="center",
                va="center", rotation=20, transform=figure.transFigure, zorder=100)
