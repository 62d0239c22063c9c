"""The paper's studies, one command each: `bangbang-study NAME` trains the runs a study needs
(those already complete in `<out>/runs/` are reused) and writes `<out>/NAME/`: PNG figures,
`table.md` (mean ± std over seeds) and `results.json`.

    bangbang-study heads --tasks cartpole:swingup --seeds 0 1
    bangbang-study histograms --smoke
"""
from __future__ import annotations

import argparse
import os
import sys
import time

from bangbang_acme.studies import (base, behaviour, distillation, exploration,
                                   learning_curves, optimal_control)

STUDIES = {study.name: study for study in (
    learning_curves.Heads(), behaviour.Histograms(), behaviour.Disturbances(),
    learning_curves.Penalties(), learning_curves.Sparse(), optimal_control.Pendulum(),
    distillation.Cloning(), behaviour.Physics(), exploration.Pointmass())}


def run_study(name: str, options: base.Options, log=print) -> str:
  """Trains what study `name` needs, analyses it; returns its output directory."""
  if name not in STUDIES:
    raise ValueError(f"unknown study {name!r}; studies: {', '.join(STUDIES)}")
  study = STUDIES[name]
  specs = study.runs(options)
  from bangbang_acme.environments import parse_task
  for spec, _ in specs:  # every run's config is checked before anything trains
    parse_task(spec.task)
    base.run_config(spec, options, 1)
  start = time.time()
  base.train(specs, options, log)
  out_dir = os.path.join(options.out, name)
  log(f"analysing {len(specs)} run(s) into {out_dir}")
  study.analyse(options, specs, out_dir)
  log(f"wrote {out_dir} ({', '.join(sorted(os.listdir(out_dir)))}) in "
      f"{time.time() - start:.0f} s")
  return out_dir


def parse_args(argv=None):
  parser = argparse.ArgumentParser(
      prog="bangbang-study", description="Reproduce one of the paper's studies: train the runs "
      "it needs (reusing complete ones, resuming interrupted ones) and write its figures and "
      "table.", epilog="studies: " + "; ".join(f"{n}: {s.doc}" for n, s in STUDIES.items()))
  parser.add_argument("name", help=" | ".join(STUDIES))
  parser.add_argument("--out", default="studies", help="output folder (runs in OUT/runs/)")
  parser.add_argument("--smoke", action="store_true",
                      help="tiny networks, one 1000-step episode per run: checks the pipeline "
                      "in about a minute, no results")
  parser.add_argument("--seeds", type=int, nargs="+")
  parser.add_argument("--tasks", nargs="+", help="domain:task names")
  parser.add_argument("--heads", nargs="+", help="gaussian bang_bang bang_off_bang categorical:K")
  parser.add_argument("--num_env_steps", type=int, help="budget of every run")
  parser.add_argument("--episodes", type=int, help="greedy evaluation episodes per run in the "
                      "analyses (default: the study's)")
  parser.add_argument("--runner", choices=("local", "distributed"), default="local",
                      help="bangbang-train (one process per run) or bangbang-launch")
  parser.add_argument("--parallel", type=int, default=1,
                      help="runs trained at the same time (child processes)")
  parser.add_argument("--num_actors", type=int, default=2, help="with --runner distributed")
  return parser.parse_args(argv)


def main(argv=None) -> int:
  args = parse_args(argv)
  if argv is None:  # a command line: restart with every run's Reverb server on loopback
    from bangbang_acme import loopback
    try:
      loopback.restart_preloaded()
    except loopback.LoopbackError as e:
      print(f"bangbang-study: error: {e}", file=sys.stderr)
      return 2
  options = base.Options(out=args.out, smoke=args.smoke, seeds=args.seeds, tasks=args.tasks,
                         heads=args.heads, num_env_steps=args.num_env_steps,
                         runner=args.runner, parallel=max(1, args.parallel),
                         num_actors=args.num_actors, episodes=args.episodes)
  from bangbang_acme import checkpoint
  try:
    run_study(args.name, options, log=lambda m: print(m, flush=True))
  except base.StudyInterrupted as e:
    print(f"bangbang-study: {e}", file=sys.stderr)
    return 130
  except KeyboardInterrupt:
    print("bangbang-study: interrupted; run the same command again to continue (complete runs "
          "are kept)", file=sys.stderr)
    return 130
  except (ValueError, FileExistsError, checkpoint.CheckpointError, RuntimeError) as e:
    print(f"bangbang-study: error: {e}", file=sys.stderr)
    return 2
  return 0


if __name__ == "__main__":
  sys.exit(main())
