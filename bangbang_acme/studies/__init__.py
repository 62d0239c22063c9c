"""The paper's studies, one command each: `bangbang-study NAME` trains the runs a study needs
(those already complete in `<runs_dir>/` are reused, interrupted ones resumed) and writes
`<out>/NAME/`: PNG figures, `table.md` (mean ± std over seeds), `results.json` and the data
they are drawn from (`manifest.json`, per run its config, evaluator CSV and provenance).

    bangbang-study heads --tasks cartpole:swingup --seeds 0 1
    bangbang-study heads --status            # each run: done / partial / missing, time left
    bangbang-study heads --report            # redraw docs/results/heads/ from its data alone
    bangbang-study histograms --smoke

The benchmark's budgets, heads and seeds per task are `configs/protocol.toml`.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

from bangbang_acme import cli, heads, runs
from bangbang_acme.studies import (algorithms, base, behaviour, distillation, exploration,
                                   folder, learning_curves, optimal_control, penalties,
                                   progress)


STUDIES = {study.name: study for study in (
    learning_curves.Heads(), behaviour.Histograms(), behaviour.Disturbances(),
    penalties.Penalties(), learning_curves.Sparse(), optimal_control.Pendulum(),
    distillation.Cloning(), learning_curves.Physics(), behaviour.PhysicsTransfer(),
    exploration.Pointmass(), algorithms.Algorithms())}


def committed_runs(study, options: base.Options, specs) -> dict:
  """The study's runs done in `options.committed` (`folder.committed_runs`); a study drawn from
  evaluator logs alone may take them from any study's folder there."""
  return folder.committed_runs(options, study.name, specs,
                               shared=not getattr(study, "per_run_analysis", True))


def run_study(name: str, options: base.Options, log=print, report: bool = False) -> str:
  """Trains what study `name` needs, analyses it; returns its output directory. `report`:
  redraws the figures and tables from the study folder alone, training and reading nothing
  else. `options.no_train`: analyses only the runs that are complete."""
  if name not in STUDIES:
    raise ValueError(f"unknown study {name!r}; studies: {', '.join(STUDIES)}")
  study = STUDIES[name]
  out_dir = os.path.join(options.out, name)
  if report:  # every study redraws from its folder alone
    study.report(out_dir)
    log(f"redrew {out_dir} from its data ({', '.join(sorted(os.listdir(out_dir)))})")
    return out_dir
  specs = study.runs(options)
  from bangbang_acme.environments import parse_task
  for spec, _ in specs:  # every run's config is checked before anything trains
    parse_task(spec.task)
    base.run_config(spec, options, 1)
  start = time.time()
  committed = committed_runs(study, options, specs)
  if committed:
    log(f"{len(committed)} of {len(specs)} runs are complete in the committed results "
        f"({options.committed}): they are not trained again")
  replaced = sorted(key for key, entry in committed.items() if "replaces" in entry)
  if replaced:
    log(f"{len(replaced)} run(s) complete in the runs folder are other trainings of committed "
        f"runs; the committed ones are kept: {', '.join(replaced)} (to take the new training "
        f"instead, delete the run's folder under {options.committed}/<study>/runs/)")
  def complete(specs):
    return [(s, b) for s, b in specs
            if s.key in committed or runs.is_complete(base.run_dir(options, s), b)]
  if options.no_train:
    done = complete(specs)
    log(f"--no_train: {len(done)} of {len(specs)} runs are complete")
    if not done:
      raise ValueError("no run of this study is complete yet; see --status")
    specs = done
  else:
    base.train(specs, options, log, done=committed)
    if options.until is not None:  # the runs --until did not start are not analysed
      specs = complete(specs)
      if not specs:
        log(f"--until: no run of this study is complete yet; nothing written to {out_dir}")
        return out_dir
  log(f"analysing {len(specs)} run(s) into {out_dir}")
  study.analyse(options, specs, out_dir)
  log(f"wrote {out_dir} ({', '.join(sorted(os.listdir(out_dir)))}) in "
      f"{time.time() - start:.0f} s")
  return out_dir


def parse_until(text: str) -> float:
  """`--until`: 'HH:MM' (the next such time on this machine's clock) or an ISO 8601 date and
  time -> epoch seconds."""
  import datetime
  try:
    if len(text) <= 5 and ":" in text:
      hours, minutes = map(int, text.split(":"))
      now = datetime.datetime.now()
      when = now.replace(hour=hours, minute=minutes, second=0, microsecond=0)
      return (when if when > now else when + datetime.timedelta(days=1)).timestamp()
    return datetime.datetime.fromisoformat(text).timestamp()
  except ValueError:
    raise argparse.ArgumentTypeError(f"{text!r} is not a time: give HH:MM (e.g. 06:20) or an "
                                     "ISO date and time (e.g. 2026-12-17T06:20)") from None


def parse_args(argv=None):
  parser = argparse.ArgumentParser(
      prog="bangbang-study", formatter_class=cli.HelpFormatter, description="Reproduce one of the paper's studies: train the runs "
      "it needs (reusing complete ones, resuming interrupted ones) and write its figures and "
      "table.", epilog="studies: " + "; ".join(f"{n}: {s.doc}" for n, s in STUDIES.items()))
  parser.add_argument("name", help=" | ".join(STUDIES))
  parser.add_argument("--out", help="output folder: the study writes OUT/NAME/ (default: "
                      "studies; with --report, docs/results)")
  parser.add_argument("--runs_dir", help="where the runs live (default: OUT/runs)")
  parser.add_argument("--smoke", action="store_true",
                      help="tiny networks, one 250-step episode per run (action repeat 4): "
                      "checks the pipeline in about a minute, no results")
  parser.add_argument("--status", action="store_true",
                      help="list each run of the study (done / partial / missing) and the time "
                      "left at the rates measured so far; trains nothing")
  parser.add_argument("--report", action="store_true",
                      help="redraw OUT/NAME/'s figures and tables from its data alone; trains "
                      "and reads nothing else")
  parser.add_argument("--no_train", action="store_true",
                      help="analyse the runs that are complete, train nothing")
  parser.add_argument("--until", metavar="TIME", type=parse_until,
                      help="start no run that is not expected to end by TIME (HH:MM, the next "
                      "such time on this machine's clock, or an ISO date and time), at the env "
                      "steps/s its task's runs measured; the runs that fit are trained in order, "
                      "the study's figures drawn from the complete ones")
  parser.add_argument("--committed", metavar="RESULTS",
                      help="a results folder (e.g. docs/results) whose study folders' complete "
                      "runs count as done when their config is the one this study trains: not "
                      "trained again, their data taken from there (a new machine trains only "
                      "what the committed results lack)")
  parser.add_argument("--seeds", type=int, nargs="+",
                      help="seeds (default: the protocol's per task, configs/protocol.toml)")
  parser.add_argument("--tasks", nargs="+", help="domain:task names (default: the study's)")
  parser.add_argument("--heads", nargs="+", help=f"policy heads: {heads.VALID} (default: the "
                      "protocol's per task)")
  parser.add_argument("--agents", nargs="+", choices=algorithms.Algorithms.AGENTS,
                      help="the algorithms study's agents to train and draw (default: all)")
  parser.add_argument("--num_env_steps", type=int, help="budget of every run")
  parser.add_argument("--episodes", type=int, help="greedy evaluation episodes per run in the "
                      "analyses (default: the study's)")
  parser.add_argument("--runner", choices=("local", "distributed"), default="local",
                      help="bangbang-train (one process per run) or bangbang-launch")
  parser.add_argument("--parallel", type=int, default=1,
                      help="runs trained at the same time (child processes)")
  parser.add_argument("--num_actors", type=int, default=2, help="with --runner distributed")
  parser.add_argument("--checkpoint_minutes", type=float,
                      help="minutes between each run's learner checkpoints (default: the "
                      "runner's, 10)")
  parser.add_argument("--ray", metavar="ADDRESS",
                      help="train the runs as tasks on the Ray cluster at ADDRESS ('auto': the "
                      "one this machine belongs to); needs --runs_dir on storage every node sees")
  parser.add_argument("--ray_cpus", type=float, default=1.0,
                      help="CPUs one run's task asks for (a distributed run takes about "
                      "num_actors + 2)")
  parser.add_argument("--ray_retries", type=int, default=3,
                      help="times a run whose node was lost is started again elsewhere")
  return parser.parse_args(argv)


def main(argv=None) -> int:
  # A study started in the background by a non-interactive shell inherits SIGINT ignored (and
  # Python then never raises KeyboardInterrupt): take Ctrl-C / SIGINT back, so that a stop
  # reaches the study as well as its runs.
  import signal
  signal.signal(signal.SIGINT, signal.default_int_handler)
  args = parse_args(argv)
  if args.committed and not os.path.isdir(args.committed):
    print(f"bangbang-study: error: --committed {args.committed} is not a folder: pass the "
          "results folder that holds the study folders (e.g. docs/results)", file=sys.stderr)
    return 2
  if args.agents and args.name != "algorithms":
    print(f"bangbang-study: error: --agents selects the algorithms study's agents; the "
          f"{args.name} study trains MPO only: drop --agents, or run `bangbang-study "
          "algorithms --agents ...`", file=sys.stderr)
    return 2
  if argv is None:  # a command line: restart with every run's Reverb server on loopback
    from bangbang_acme import loopback
    try:
      loopback.restart_preloaded()
    except loopback.LoopbackError as e:
      print(f"bangbang-study: error: {e}", file=sys.stderr)
      return 2
  out = args.out or ("docs/results" if args.report else "studies")
  options = base.Options(out=out, runs_dir=args.runs_dir, no_train=args.no_train,
                         smoke=args.smoke, seeds=args.seeds, tasks=args.tasks,
                         heads=args.heads, num_env_steps=args.num_env_steps,
                         runner=args.runner, parallel=max(1, args.parallel),
                         num_actors=args.num_actors, episodes=args.episodes,
                         checkpoint_minutes=args.checkpoint_minutes, ray=args.ray,
                         ray_cpus=args.ray_cpus, ray_retries=args.ray_retries,
                         agents=args.agents, committed=args.committed, until=args.until)
  from bangbang_acme import checkpoint
  try:
    if args.status:
      if args.name not in STUDIES:
        raise ValueError(f"unknown study {args.name!r}; studies: {', '.join(STUDIES)}")
      specs = STUDIES[args.name].runs(options)
      print(progress.status(options, specs, committed_runs(STUDIES[args.name], options, specs)))
      return 0
    run_study(args.name, options, log=lambda m: print(m, flush=True), report=args.report)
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
