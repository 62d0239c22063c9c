"""Learning speed: return against env steps and against wall-clock seconds, per head and seed.

Runs each (head, seed) one after another, so runs never share cores. Each goes through the
README's main command (the distributed program, `launch/run_distributed.py`), or the
single-process runner with `--runner local`. Per run and as mean ± std over seeds, it prints
the return at each evaluation, the env steps and wall-clock seconds (from the command's start)
to first reach each threshold, the lowest return after the first at or above `--steady`
(a steady climb stays near it), the final return over the best, learner SGD steps/s and env
steps/s. It writes `runs.csv`, `evaluations.csv` and `learning.png` (return vs env steps and
vs seconds, one line per head, ± std shaded) into `--out`. Runs made with
`--set eval_sampled_episodes=N` also evaluated their sampled policy: the report adds its
steady-climb column and curves, and `sampled.png` draws both curves of each run. A run whose
directory already holds a finished run is read, not rerun, so an interrupted benchmark
continues where it stopped.
`--report` trains nothing: it reads the finished runs among --heads x --seeds (per head, the
seeds it has) and reports them; a run directory without this script's result (a study's run,
or its data copied into a results folder) is read from its evaluator CSV.

  .venv/bin/python bench/learning.py --heads gaussian,bang_bang --seeds 0,1 \\
      [--config configs/cartpole_swingup.toml] [--num_env_steps 100000] [--runner local] \\
      [--set mpo.batch_size=64 ...] [--thresholds 500,700,800] [--out bench/out/learning]
  .venv/bin/python bench/learning.py --report --out bench/out/learning   # read back only
  .venv/bin/python bench/learning.py --smoke   # tiny networks, 2000 steps, under 2 minutes
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import subprocess
import sys
import textwrap
import time

import numpy as np

from bangbang_acme.cli import HelpFormatter
from bangbang_acme import runs
from bangbang_acme.cli import split_list
from bangbang_acme.studies.base import head_style

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RUNNERS = {"distributed": "launch/run_distributed.py", "local": "launch/run_local.py"}
RESULT = "bench-result.json"  # in each run directory, once the run has finished


def train(args, head: str, seed: int, run_dir: str):
  """Runs (or reads back) one training run; returns its result (None: not run, --report)."""
  result_path = os.path.join(run_dir, RESULT)
  if os.path.exists(result_path):
    with open(result_path) as f:
      return json.load(f)
  if args.report:
    return result_from_logs(run_dir, head, seed)
  if os.path.exists(run_dir):
    raise SystemExit(f"{run_dir} holds an unfinished run: move it away to rerun it")
  command = [sys.executable, os.path.join(ROOT, RUNNERS[args.runner]), "--config", args.config,
             "--head", head, "--seed", str(seed), "--run_dir", run_dir]
  if args.num_env_steps:
    command += ["--num_env_steps", str(args.num_env_steps)]
  if args.eval_every:
    command += ["--eval_every", str(args.eval_every)]
  if args.runner == "distributed":
    command += ["--num_actors", str(args.num_actors)]
  for override in args.overrides:
    command += ["--set", override]
  os.makedirs(os.path.dirname(run_dir), exist_ok=True)
  print(f"  {head} seed {seed}: {' '.join(command[1:])}", flush=True)
  start = time.time()
  with open(run_dir + ".log", "w") as log:
    code = subprocess.call(command, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
  wall = time.time() - start
  if code != 0:
    raise SystemExit(f"the run {run_dir} failed (exit {code}); see {run_dir}.log")
  result = result_of(run_dir, head, seed, start, wall)
  with open(result_path, "w") as f:
    json.dump(result, f)
  return result


def result_from_logs(run_dir: str, head: str, seed: int):
  """The result of a run that another command trained (a study's run, or its data copied into
  a results folder: no bench-result.json), from its evaluator CSV; None without one. Its
  seconds count from its start as provenance.json records it when it ran in one stretch, else
  (resumed: the clock would count the pause) from its first evaluation."""
  import datetime
  evaluator = runs.read_log(run_dir, "evaluator")
  if not evaluator or not len(evaluator.get("env_steps", ())):
    return None
  times = evaluator["time"]
  stretches = runs.read_provenance(run_dir)
  start = float(times[0])
  if len(stretches) == 1 and stretches[0].get("time"):
    start = datetime.datetime.strptime(stretches[0]["time"], "%Y-%m-%dT%H:%M:%SZ").replace(
        tzinfo=datetime.timezone.utc).timestamp()
  return result_of(run_dir, head, seed, start, max(float(times[-1] - start), 1e-9))


def result_of(run_dir: str, head: str, seed: int, start: float, wall: float) -> dict:
  """A run's result from its logs: each evaluation's env steps, seconds since `start` and
  return; learner steps from its learner CSV, else its evaluator's column (a study folder
  keeps no learner CSV)."""
  evaluator = runs.read_log(run_dir, "evaluator")
  evaluations = [{"env_steps": int(steps), "seconds": float(when) - start, "return": float(ret)}
                 for steps, when, ret in zip(evaluator.get("env_steps", ()),
                                             evaluator.get("time", ()),
                                             evaluator.get("return_mean", ()))]
  # With --set eval_sampled_episodes=N: the sampled policy's return beside the greedy one.
  for e, sampled in zip(evaluations, evaluator.get("sampled_return_mean", ())):
    e["sampled_return"] = float(sampled)
  steps_log = runs.read_log(run_dir, "learner") or evaluator
  learner_steps = int(steps_log["learner_steps"][-1]) if "learner_steps" in steps_log else 0
  env_steps = max([e["env_steps"] for e in evaluations], default=0)
  return {"head": head, "seed": seed, "wall_seconds": wall, "env_steps": env_steps,
          "learner_steps": learner_steps, "sgd_steps_per_second": learner_steps / wall,
          "env_steps_per_second": env_steps / wall, "evaluations": evaluations}


def first_reaching(evaluations: list, threshold: float):
  """(env steps, seconds) of the first evaluation at or above `threshold`, or (nan, nan)."""
  for e in evaluations:
    if e["return"] >= threshold:
      return e["env_steps"], e["seconds"]
  return math.nan, math.nan


def mean_std(values, digits: int = 0) -> str:
  """mean ± std of the finite values, with how many there were if some were not (nan)."""
  values = np.asarray(values, float)
  reached = values[np.isfinite(values)]
  if not reached.size:
    return "-"
  text = f"{reached.mean():.{digits}f} ± {reached.std():.{digits}f}"
  return text if reached.size == values.size else f"{text} ({reached.size}/{values.size})"


def lowest_after(evaluations: list, threshold: float) -> float:
  """The lowest return after the first evaluation at or above `threshold` (nan if none comes
  after it): how far a run falls back once it got there."""
  for i, e in enumerate(evaluations):
    if e["return"] >= threshold:
      return min((later["return"] for later in evaluations[i + 1:]), default=math.nan)
  return math.nan


def sampled_evaluations(result: dict) -> list:
  """The run's evaluations of the sampled policy (`--set eval_sampled_episodes=N`), as
  evaluations with that return; [] for a run that evaluated the greedy policy only."""
  return [dict(e, **{"return": e["sampled_return"]}) for e in result["evaluations"]
          if "sampled_return" in e]


def summarise(results: list, thresholds: list, steady: float = 700.0) -> list:
  """Rows of runs.csv: one per run, each threshold's env steps and seconds, the lowest return
  after the first at or above `steady`, and the final return over the best."""
  rows = []
  for r in results:
    row = {k: r[k] for k in ("head", "seed", "wall_seconds", "env_steps", "learner_steps",
                             "sgd_steps_per_second", "env_steps_per_second")}
    row["final_return"] = r["evaluations"][-1]["return"] if r["evaluations"] else math.nan
    row["best_return"] = max((e["return"] for e in r["evaluations"]), default=math.nan)
    row[f"lowest_after_{steady:g}"] = lowest_after(r["evaluations"], steady)
    row[f"sampled_lowest_after_{steady:g}"] = lowest_after(sampled_evaluations(r), steady)
    # Only for a positive best: a ratio of a zero or negative return (a penalised task) says
    # nothing, and 0 / 0 would end the report after hours of runs.
    best = row["best_return"]
    row["final_over_best"] = row["final_return"] / best if best > 0 else math.nan
    for t in thresholds:
      row[f"steps_to_{t:g}"], row[f"seconds_to_{t:g}"] = first_reaching(r["evaluations"], t)
    rows.append(row)
  return rows


def print_report(rows: list, results: list, thresholds: list, steady: float = 700.0):
  for r in results:
    curve = " ".join(f"{e['return']:.0f}" for e in r["evaluations"])
    print(f"{r['head']:>14} seed {r['seed']}: returns {curve}")
    sampled = sampled_evaluations(r)
    if sampled:
      curve = " ".join(f"{e['return']:.0f}" for e in sampled)
      print(f"{'':>14}  sampled policy: {curve}")
  heads = list(dict.fromkeys(row["head"] for row in rows))
  with_sampled = any(sampled_evaluations(r) for r in results)
  columns = (["final", "best", "final / best", f"lowest after first ≥ {steady:g}"] +
             ([f"sampled policy: lowest after first ≥ {steady:g}"] if with_sampled else []) +
             [f"to {t:g}: steps / s" for t in thresholds] + ["SGD/s", "env/s"])
  print("| head | seeds | " + " | ".join(columns) + " |")
  print("|" + " --- |" * (len(columns) + 2))
  for head in heads:
    mine = [row for row in rows if row["head"] == head]
    cells = [mean_std([m["final_return"] for m in mine]), mean_std([m["best_return"] for m in mine]),
             mean_std([m["final_over_best"] for m in mine], 2),
             mean_std([m[f"lowest_after_{steady:g}"] for m in mine])]
    if with_sampled:
      cells.append(mean_std([m[f"sampled_lowest_after_{steady:g}"] for m in mine]))
    for t in thresholds:
      cells.append(mean_std([m[f"steps_to_{t:g}"] for m in mine]) + " / " +
                   mean_std([m[f"seconds_to_{t:g}"] for m in mine]))
    cells += [mean_std([m["sgd_steps_per_second"] for m in mine]).replace(" ± ", "±"),
              mean_std([m["env_steps_per_second"] for m in mine]).replace(" ± ", "±")]
    print(f"| {head} | {len(mine)} | " + " | ".join(cells) + " |")


def peer_style(head: str):
  """(style, line style): the project's one palette (bangbang_acme/studies/base.py) by head; a
  peer's run (`sb3_<algo>_<head>`, bench/peer_sb3.py) takes its head's colour, dashed."""
  parts = head.split("_", 2)
  if parts[0] == "sb3" and len(parts) == 3:
    return head_style(parts[2]), "--"
  return head_style(head), "-"


def plot(results: list, path: str, title: str):
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  fig, axes = plt.subplots(1, 2, figsize=(11, 4))
  heads = list(dict.fromkeys(r["head"] for r in results))
  for head in heads:
    runs = [r for r in results if r["head"] == head and r["evaluations"]]
    if not runs:
      continue
    # By env steps: evaluations fall at the same multiples of eval_every in every seed.
    n = min(len(r["evaluations"]) for r in runs)
    steps = np.array([e["env_steps"] for e in runs[0]["evaluations"][:n]])
    returns = np.array([[e["return"] for e in r["evaluations"][:n]] for r in runs])
    style, dashes = peer_style(head)
    line, = axes[0].plot(steps, returns.mean(0), color=style["color"], marker=style["marker"],
                         markevery=max(1, len(steps) // 10), markersize=4, linestyle=dashes,
                         label=f"{head} ({len(runs)} seed{'s' if len(runs) > 1 else ''})")
    axes[0].fill_between(steps, returns.mean(0) - returns.std(0),
                         returns.mean(0) + returns.std(0), color=line.get_color(), alpha=0.2)
    # By seconds: each seed interpolated onto a grid that every seed covers (between its
    # first and last evaluations; nothing is drawn where no seed was measured).
    begin = max(r["evaluations"][0]["seconds"] for r in runs)
    end = min(r["evaluations"][n - 1]["seconds"] for r in runs)
    grid = np.linspace(begin, max(begin, end), 100)
    curves = np.array([np.interp(grid, [e["seconds"] for e in r["evaluations"][:n]],
                                 [e["return"] for e in r["evaluations"][:n]])
                       for r in runs])
    axes[1].plot(grid, curves.mean(0), color=line.get_color(), linestyle=dashes, label=head)
    axes[1].fill_between(grid, curves.mean(0) - curves.std(0), curves.mean(0) + curves.std(0),
                         color=line.get_color(), alpha=0.2)
  axes[0].set_xlabel("env steps")
  axes[1].set_xlabel("wall-clock seconds (from the command's start)")
  for ax in axes:
    ax.set_ylabel("greedy evaluation return")
    ax.grid(alpha=0.3)
  # Below the panels, never over a curve.
  handles, labels = axes[0].get_legend_handles_labels()
  fig.legend(handles, labels, loc="lower center", ncol=min(4, max(1, len(labels))),
             fontsize=8, frameon=False)
  fig.suptitle(textwrap.fill(title, 130), fontsize=9)
  fig.tight_layout(rect=(0, 0.08, 1, 1))
  fig.savefig(path, dpi=100)
  plt.close(fig)


def plot_sampled(results: list, path: str, title: str, steady: float) -> bool:
  """One panel per run that also evaluated its sampled policy: the greedy and the sampled
  return against env steps, with the steady-climb lines. False (no figure) if none did."""
  runs = [r for r in results if sampled_evaluations(r)]
  if not runs:
    return False
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  columns = min(len(runs), 2)
  rows = (len(runs) + columns - 1) // columns
  fig, axes = plt.subplots(rows, columns, figsize=(5.5 * columns, 3.2 * rows), squeeze=False,
                           sharex=True, sharey=True)
  for ax, r in zip(axes.flat, runs):
    steps = [e["env_steps"] for e in r["evaluations"]]
    ax.plot(steps, [e["return"] for e in r["evaluations"]], label="greedy (mode)")
    ax.plot(steps, [e["sampled_return"] for e in r["evaluations"]], label="sampled", ls="--")
    for level in (steady, 600):
      ax.axhline(level, color="grey", lw=0.6, ls=":")
    ax.set_title(f"{r['head']} seed {r['seed']}", fontsize=9)
    ax.grid(alpha=0.3)
  for ax in axes.flat[len(runs):]:
    ax.axis("off")
  for ax in axes[-1]:
    ax.set_xlabel("env steps")
  for ax in axes[:, 0]:
    ax.set_ylabel("evaluation return")
  axes.flat[0].legend(fontsize=8)
  fig.suptitle(textwrap.fill(title, 110), fontsize=9)
  fig.tight_layout()
  fig.savefig(path, dpi=100)
  plt.close(fig)
  return True


def write_csv(path: str, rows: list):
  with open(path, "w", newline="") as f:
    # Every key of every row (runs that evaluated their sampled policy have one more).
    writer = csv.DictWriter(f, list(dict.fromkeys(k for row in rows for k in row)))
    writer.writeheader()
    writer.writerows(rows)


def main(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                   formatter_class=HelpFormatter)
  parser.add_argument("--config", default="configs/cartpole_swingup.toml", help="TOML file")
  parser.add_argument("--heads", nargs="+", default=["gaussian", "bang_bang", "bang_off_bang",
                                                     "categorical:5"], help="policy heads")
  parser.add_argument("--seeds", nargs="+", default=["0", "1"], help="seeds")
  parser.add_argument("--runner", choices=sorted(RUNNERS), default="distributed",
                      help="the main command (distributed) or bangbang-train (local)")
  parser.add_argument("--num_actors", type=int, default=2, help="with --runner distributed")
  parser.add_argument("--num_env_steps", type=int, help="budget (default: the config's)")
  parser.add_argument("--eval_every", type=int, help="(default: the config's)")
  parser.add_argument("--thresholds", nargs="+", default=["500", "700", "800"],
                      help="returns to report the first env step and second at")
  parser.add_argument("--steady", type=float, default=700.0,
                      help="report each run's lowest return after its first at or above this")
  parser.add_argument("--set", dest="overrides", action="append", default=[],
                      metavar="KEY=VALUE", help="config override, as in bangbang-train")
  parser.add_argument("--out", default=os.path.join(ROOT, "bench", "out", "learning"),
                      help="output folder (runs in OUT/runs)")
  parser.add_argument("--report", action="store_true",
                      help="train nothing: report the finished runs in --out")
  parser.add_argument("--smoke", action="store_true",
                      help="configs/smoke.toml, 2000 env steps, gaussian and bang_bang, seed 0")
  args = parser.parse_args(argv)
  if args.smoke:
    args.config, args.heads, args.seeds = "configs/smoke.toml", ["gaussian", "bang_bang"], ["0"]
    args.num_env_steps, args.eval_every = args.num_env_steps or 2000, args.eval_every or 1000
    args.thresholds = ["50", "100"]
  args.heads, args.seeds = split_list(args.heads), [int(s) for s in split_list(args.seeds)]
  thresholds = [float(t) for t in split_list(args.thresholds)]
  os.makedirs(args.out, exist_ok=True)
  print(f"{args.config} ({args.runner} runner), heads {args.heads}, seeds {args.seeds}; "
        f"runs in {args.out}/runs")
  results = [train(args, head, int(seed), os.path.join(
      args.out, "runs", f"{head.replace(':', '')}-s{seed}"))
             for head in args.heads for seed in args.seeds]
  results = [r for r in results if r is not None]
  if not results:
    raise SystemExit(f"no finished runs of heads {args.heads}, seeds {args.seeds} in "
                     f"{args.out}/runs: check --out, or run without --report to train them")
  rows = summarise(results, thresholds, args.steady)
  write_csv(os.path.join(args.out, "runs.csv"), rows)
  write_csv(os.path.join(args.out, "evaluations.csv"),
            [dict(head=r["head"], seed=r["seed"], **e) for r in results for e in r["evaluations"]])
  print_report(rows, results, thresholds, args.steady)
  title = (f"{os.path.basename(args.config)}, {args.runner} runner" +
           (f", {' '.join(args.overrides)}" if args.overrides else ""))
  plot(results, os.path.join(args.out, "learning.png"), title)
  sampled = plot_sampled(results, os.path.join(args.out, "sampled.png"), title, args.steady)
  print(f"wrote {args.out}/runs.csv, evaluations.csv, learning.png"
        + (", sampled.png" if sampled else ""))
  return 0


if __name__ == "__main__":
  sys.exit(main())
