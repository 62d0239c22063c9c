"""Why the Gaussian failed the old pendulum study: its learner's logs on dm_control's sparse
swing-up (1 within 8 degrees of upright, c = 0.05) beside the dense swing-up the study now uses
(c = 0.5), per cost (MS / MF / ME), Gaussian head, from the runs' own logs.

Keeps, per run, a thinned copy of the logs it draws (`<out>/<run>/logs/{evaluator,learner,actor}.csv`,
the learner's every 10th row of the columns below), so `--report` redraws from `<out>` alone:

  .venv/bin/python bench/pendulum_diagnosis.py --runs RUN_DIR ... --out docs/results/pendulum-diagnosis
  .venv/bin/python bench/pendulum_diagnosis.py --report --out docs/results/pendulum-diagnosis
"""
from __future__ import annotations

import argparse
import csv
import os

import numpy as np

from bangbang_acme import runs
from bangbang_acme.cli import HelpFormatter

LEARNER = ("learner_steps", "q/mean", "dual/temperature", "policy/stddev", "policy/saturation",
           "kl/mean")
THIN = 10


def write(path, columns: dict, every: int = 1):
  keys = list(columns)
  with open(path, "w", newline="") as f:
    writer = csv.writer(f)
    writer.writerow(keys)
    for i in range(0, len(columns[keys[0]]), every):
      writer.writerow([f"{columns[k][i]:.6g}" for k in keys])


def keep(run_dir, out):
  name = os.path.basename(os.path.normpath(run_dir))
  target = os.path.join(out, name, "logs")
  os.makedirs(target, exist_ok=True)
  evaluator, actor, learner = (runs.read_log(run_dir, n) for n in ("evaluator", "actor", "learner"))
  write(os.path.join(target, "evaluator.csv"),
        {k: evaluator[k] for k in ("env_steps", "return_mean")})
  write(os.path.join(target, "actor.csv"), {k: actor[k] for k in ("env_steps", "episode_return")})
  write(os.path.join(target, "learner.csv"), {k: learner[k] for k in LEARNER}, THIN)


def label(name):
  reward = "dense" if "dense" in name else "sparse"
  cost = "ME" if "-ME-" in name else "MF" if "-MF-" in name else "MS"
  return reward, cost


def draw(out):
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  names = sorted(d for d in os.listdir(out) if os.path.isdir(os.path.join(out, d)))
  if not names:
    raise SystemExit(f"{out} holds no runs' logs: give --runs RUN_DIR ... first (without --report)")
  panels = [("evaluation return (greedy)", "evaluator", "env_steps", "return_mean"),
            ("mean Q of replayed states", "learner", "learner_steps", "q/mean"),
            ("policy stddev", "learner", "learner_steps", "policy/stddev"),
            ("P(sampled |a| in the outer bins)", "learner", "learner_steps", "policy/saturation")]
  figure, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.4))
  colours = {"MS": "tab:blue", "MF": "tab:orange", "ME": "tab:purple"}
  rows = []
  for name in names:
    reward, cost = label(name)
    logs = {n: runs.read_log(os.path.join(out, name), n) for n in ("evaluator", "learner", "actor")}
    for ax, (title, log, x, y) in zip(axes, panels):
      ax.plot(logs[log][x], logs[log][y], color=colours[cost],
              ls="-" if reward == "dense" else "--", label=f"{reward} {cost}")
      ax.set_title(title, fontsize=9)
      ax.set_xlabel(x.replace("_", " "))
    learner, actor, evaluator = logs["learner"], logs["actor"], logs["evaluator"]
    rows.append([reward, cost, f"{np.mean(evaluator['return_mean'][-4:]):.1f}",
                 f"{np.max(actor['episode_return']):.1f}", f"{learner['q/mean'][-1]:.3g}",
                 f"{learner['policy/stddev'][-1]:.3f}", f"{learner['policy/saturation'][-1]:.2f}",
                 f"{learner['dual/temperature'][-1]:.3g}"])
  handles, labels = axes[0].get_legend_handles_labels()
  figure.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
  figure.suptitle("Gaussian MPO on the pendulum: sparse reward, c = 0.05 (dashed) against dense "
                  "reward, c = 0.5 (solid), seed 0", fontsize=10)
  figure.tight_layout(rect=(0, 0.07, 1, 1))
  figure.savefig(os.path.join(out, "diagnosis.png"), dpi=110)
  header = ["reward", "cost", "final return (last 4 evaluations)", "best training episode",
            "Q mean (end)", "policy stddev (end)", "P(outer bins) (end)", "temperature (end)"]
  table = "| " + " | ".join(header) + " |\n| " + " | ".join("---" for _ in header) + " |\n"
  table += "".join("| " + " | ".join(r) + " |\n" for r in sorted(rows))
  with open(os.path.join(out, "table.md"), "w") as f:
    f.write(table)
  print(table)


def main(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                   formatter_class=HelpFormatter)
  parser.add_argument("--runs", nargs="*", default=[], help="run directories to keep and draw")
  parser.add_argument("--out", required=True, help="the folder of kept logs, figure and table")
  parser.add_argument("--report", action="store_true", help="redraw from --out alone")
  args = parser.parse_args(argv)
  os.makedirs(args.out, exist_ok=True)
  if not args.report:
    for run_dir in args.runs:
      keep(run_dir, args.out)
  draw(args.out)


if __name__ == "__main__":
  main()
