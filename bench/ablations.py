"""Ablations of the learning defaults: one change at a time against the defaults, same seeds.

Each variant is a set of `--set` overrides (or the paper's config) on top of the task config;
every (variant, seed) is one run of `bench/learning.py`'s `train` (one after another, so runs
never share cores; a finished run is read back, not rerun). It prints and writes
`ablations.md` / `ablations.csv`: the return at given env steps, the mean over all evaluations
(area under the curve), env steps and seconds to a threshold, SGD steps per env step and per
second, and the wall-clock of each run.

  .venv/bin/python bench/ablations.py [--head gaussian] [--seeds 0,1] [--num_env_steps 40000] \\
      [--eval_every 5000] [--runner local] [--only defaults,n_step] [--out bench/out/ablations]
"""
from __future__ import annotations

import argparse
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import learning  # noqa: E402  (bench/learning.py)
from bangbang_acme.cli import HelpFormatter
from bangbang_acme.cli import split_list  # noqa: E402

# name -> (what it changes, overrides, config file or None for the task config)
VARIANTS = {
    "defaults": ("the defaults (batch 64, lr 3e-4, ε_mean 0.01, SPI 48, critic 256³ on "
                 "clipped actions, Retrace, T 4, N 20, target period 100)", [], None),
    "no_clip_critic_actions": ("critic sees the unclipped Gaussian sample",
                               ["network.clip_critic_actions=False"], None),
    "epsilon_mean_paper": ("ε_mean 0.0025 (paper)", ["mpo.epsilon_mean=0.0025"], None),
    "lr_1e-4": ("policy and critic lr 1e-4 (paper)",
                ["mpo.policy_learning_rate=1e-4", "mpo.critic_learning_rate=1e-4"], None),
    "n_step": ("n-step targets instead of Retrace", ["mpo.critic_type=n_step"], None),
    "spi_24": ("samples_per_insert 24 (half the SGD steps)", ["replay.samples_per_insert=24.0"],
               None),
    "batch_128": ("batch 128 (same states per env step, half the SGD steps)",
                  ["mpo.batch_size=128"], None),
    "num_samples_10": ("10 action samples per state", ["mpo.num_bootstrap_samples=10",
                                                       "mpo.num_samples=10"], None),
    "target_period_250": ("target networks updated every 250 steps",
                          ["mpo.target_update_period=250"], None),
    "critic_512": ("critic 512-512-256 (paper)", ["network.critic_layer_sizes=[512,512,256]"],
                   None),
    "sequence_8": ("sequences of 8 steps (period 7)", ["mpo.sequence_length=8"], None),
    "paper": ("all the paper's settings (configs/paper.toml)", [], "configs/paper.toml"),
}


def run_args(args, variant: str):
  _, overrides, config = VARIANTS[variant]
  if config:  # the paper's settings on top of the task config: pass the task explicitly
    overrides = [f"task={args.task}"] + list(overrides)
  return argparse.Namespace(config=config or args.config, runner=args.runner,
                            num_env_steps=args.num_env_steps, eval_every=args.eval_every,
                            num_actors=args.num_actors, overrides=list(overrides))


def return_at(evaluations: list, steps: int) -> float:
  for e in evaluations:
    if e["env_steps"] >= steps:
      return e["return"]
  return math.nan


def main(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                   formatter_class=HelpFormatter)
  parser.add_argument("--config", default="configs/cartpole_swingup.toml", help="TOML file")
  parser.add_argument("--task", default="cartpole:swingup", help="for the paper's config")
  parser.add_argument("--head", default="gaussian", help="policy head")
  parser.add_argument("--seeds", nargs="+", default=["0", "1"], help="seeds")
  parser.add_argument("--runner", choices=sorted(learning.RUNNERS), default="local",
                      help="bangbang-train (local) or the main command (distributed)")
  parser.add_argument("--num_actors", type=int, default=2, help="with --runner distributed")
  parser.add_argument("--num_env_steps", type=int, default=40_000, help="budget per run")
  parser.add_argument("--eval_every", type=int, default=5_000, help="env steps")
  parser.add_argument("--at", nargs="+", default=["20000", "40000"],
                      help="env steps to report the return at")
  parser.add_argument("--threshold", type=float, default=500.0,
                      help="report the first env step and second at this return")
  parser.add_argument("--only", nargs="+", help="variant names (default: all)")
  parser.add_argument("--out", default=os.path.join(learning.ROOT, "bench", "out", "ablations"),
                      help="output folder")
  args = parser.parse_args(argv)
  names = split_list(args.only) if args.only else list(VARIANTS)
  unknown = [n for n in names if n not in VARIANTS]
  if unknown:
    parser.error(f"unknown variant(s) {', '.join(unknown)}; valid: {', '.join(VARIANTS)}")
  at = [int(s) for s in split_list(args.at)]
  seeds = [int(s) for s in split_list(args.seeds)]
  rows, lines = [], []
  header = (["variant", "change"] + [f"return at {s // 1000}k" for s in at] +
            ["mean of evaluations", f"first ≥ {args.threshold:g}: steps / s", "SGD / env step",
             "SGD/s", "wall s"])
  lines.append("| " + " | ".join(header) + " |")
  lines.append("|" + " --- |" * len(header))
  for name in names:
    results = [learning.train(run_args(args, name), args.head, seed, os.path.join(
        args.out, "runs", f"{name}-{args.head.replace(':', '')}-s{seed}")) for seed in seeds]
    for r in results:
      curve = " ".join(f"{e['return']:.0f}" for e in r["evaluations"])
      print(f"{name} seed {r['seed']}: {curve}  ({r['wall_seconds']:.0f} s)", flush=True)
    reach = [learning.first_reaching(r["evaluations"], args.threshold) for r in results]
    row = {"variant": name, "change": VARIANTS[name][0]}
    for s in at:
      row[f"return_at_{s}"] = [return_at(r["evaluations"], s) for r in results]
    row["mean_of_evaluations"] = [np.mean([e["return"] for e in r["evaluations"]])
                                  for r in results]
    row["steps_to_threshold"] = [steps for steps, _ in reach]
    row["seconds_to_threshold"] = [seconds for _, seconds in reach]
    row["sgd_per_env_step"] = [r["learner_steps"] / max(1, r["env_steps"]) for r in results]
    row["sgd_per_second"] = [r["sgd_steps_per_second"] for r in results]
    row["wall_seconds"] = [r["wall_seconds"] for r in results]
    rows.append(row)
    ms = learning.mean_std
    cells = [name, row["change"]] + [ms(row[f"return_at_{s}"]) for s in at] + [
        ms(row["mean_of_evaluations"]),
        ms(row["steps_to_threshold"]) + " / " + ms(row["seconds_to_threshold"]),
        ms(row["sgd_per_env_step"], 3), ms(row["sgd_per_second"], 1), ms(row["wall_seconds"])]
    lines.append("| " + " | ".join(cells) + " |")
  table = "\n".join(lines)
  print(f"\n{args.head}, seeds {args.seeds}, {args.num_env_steps} env steps, {args.runner} "
        f"runner, {args.config}; mean ± std over seeds\n" + table)
  with open(os.path.join(args.out, "ablations.md"), "w") as f:
    f.write(table + "\n")
  learning.write_csv(os.path.join(args.out, "ablations.csv"), [
      {k: (";".join(f"{x:.4g}" for x in v) if isinstance(v, list) else v)
       for k, v in row.items()} for row in rows])
  print(f"wrote {args.out}/ablations.md, ablations.csv")
  return 0


if __name__ == "__main__":
  sys.exit(main())
