"""Console scripts: `bangbang-train` (one process) and `bangbang-launch` (a Launchpad program of
replay, counter, learner, N actors and an evaluator). Both take the same experiment flags."""
from __future__ import annotations

import argparse
import os
import sys
import time

from bangbang_acme import _quiet  # noqa: F401


def split_list(values) -> list:
  """A list flag's values as given: space-separated, the spelling every command documents (a
  comma inside one value also separates, as older commands wrote it)."""
  if values is None:
    return None
  values = [values] if isinstance(values, str) else values
  return [part for value in values for part in str(value).split(",") if part]


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
  """Shows each flag's default once: not where its help already says it, nor a None."""

  def _get_help_string(self, action):
    if "(default:" in (action.help or "") or action.default is None:
      return action.help
    return super()._get_help_string(action)


def _head_help() -> str:
  from bangbang_acme import heads
  return "policy head: " + heads.VALID


def _parser(prog: str, description: str) -> argparse.ArgumentParser:
  from bangbang_acme import agents
  from bangbang_acme.experiment import ExperimentConfig
  defaults = ExperimentConfig()
  parser = argparse.ArgumentParser(
      prog=prog, description=description, formatter_class=HelpFormatter,
      epilog="The config is resolved in this order, each overriding the one before: the "
      "defaults (bangbang_acme/experiment.py), configs/<domain>_<task>.toml of --task when it "
      "exists, each --config file in turn, each --set, then the flags above.")
  parser.add_argument("--config", action="append", default=[], metavar="FILE",
                      help="TOML file (or a run's config.json); may be given more than once, "
                      "later files overriding earlier ones, e.g. --config configs/paper.toml")
  parser.add_argument("--task", help="domain:task; loads configs/<domain>_<task>.toml when it "
                      f"exists (default: {defaults.task})")
  parser.add_argument("--head", "--policy", dest="policy",
                      help=f"{_head_help()} (default: {defaults.policy})")
  parser.add_argument("--agent", choices=agents.NAMES,
                      help=f"the algorithm, configured by its section [<agent>] "
                      f"(default: {defaults.agent})")
  parser.add_argument("--seed", type=int, help=f"(default: {defaults.seed})")
  parser.add_argument("--num_env_steps", type=int, help="total agent steps (default: the "
                      f"config's, {defaults.num_env_steps} without a task file)")
  parser.add_argument("--eval_every", type=int, help="env steps between evaluations "
                      f"(default: {defaults.eval_every})")
  parser.add_argument("--eval_episodes", type=int, help="greedy episodes per evaluation "
                      f"(default: {defaults.eval_episodes})")
  parser.add_argument("--print_config", action="store_true",
                      help="print the resolved config as TOML and exit")
  parser.add_argument("--run_dir", help="where config, logs and checkpoints go "
                      "(default runs/<task>-<policy>-<seed>-<time>)")
  parser.add_argument("--resume", action="store_true", help="continue the run in --run_dir "
                      "from its newest good checkpoint")
  parser.add_argument("--checkpoint_minutes", type=float, default=10.0,
                      help="minutes between learner checkpoints")
  parser.add_argument("--bind_all_interfaces", action="store_true",
                      help="let the Reverb and Courier servers listen on every network "
                      "interface (default: loopback only)")
  parser.add_argument("--set", dest="overrides", action="append", default=[],
                      metavar="KEY=VALUE", help="override a config key, e.g. "
                      "--set mpo.batch_size=64 --set environment.action_repeat=2")
  return parser


def parse_args(argv=None):
  return _parser("bangbang-train", "Train MPO, SAC or PPO (Gaussian or bang-bang policies) on a "
                 "DeepMind Control Suite task, everything in one process with a local Reverb "
                 "server."
                 ).parse_args(argv)


def _error(prog: str, message) -> int:
  print(f"{prog}: error: {message}", file=sys.stderr)
  return 2


def _experiment(args, prog: str):
  """(config, run_dir) from the flags, or raises ValueError with what is wrong."""
  from bangbang_acme import agents
  from bangbang_acme.environments import parse_task
  from bangbang_acme.experiment import load_config
  fields = {k: getattr(args, k) for k in ("task", "agent", "policy", "seed", "num_env_steps",
                                           "eval_every", "eval_episodes")
            if getattr(args, k) is not None}
  if args.resume:
    if not args.run_dir:
      raise ValueError("--resume needs the --run_dir of the run to continue")
    return resumed_config(args.run_dir, args.config, args.overrides, fields), args.run_dir
  config = load_config(config_files(args.task, args.config), args.overrides, **fields)
  parse_task(config.task)
  run_dir = args.run_dir or os.path.join(
      "runs", f"{config.task.replace(':', '_')}"
      f"{'' if config.agent == agents.DEFAULT else '-' + config.agent}"
      f"-{config.head.name.replace(':', '')}"
      f"-{config.seed}-{time.strftime('%Y%m%d-%H%M%S')}")
  return config, run_dir


def config_files(task, files) -> list:
  """The task's config file (when there is one), then the --config files in order."""
  from bangbang_acme.experiment import task_config_file
  found = task_config_file(task)
  return ([found] if found else []) + list(files or [])


def print_config(args, prog: str) -> int:
  """--print_config: the resolved config as TOML on stdout; exit 0, or 2 with the error."""
  from bangbang_acme.experiment import to_toml
  try:
    config, _ = _experiment(args, prog)
  except ValueError as e:
    return _error(prog, e)
  print(to_toml(config), end="")
  return 0


def resumed_config(run_dir: str, path=None, overrides=(), fields=None):
  """The config of the run in `run_dir` (its config.json), with budget keys (num_env_steps,
  eval_every, eval_episodes) changed as asked. A `--config` file or `--set` that changes the
  experiment itself is a ValueError listing each difference."""
  import json
  from bangbang_acme.experiment import BUDGET_KEYS, config_from_dict, differences, load_config
  saved_path = os.path.join(run_dir, "config.json")
  if not os.path.isdir(run_dir):
    raise ValueError(f"--resume: {run_dir} does not exist; pass the --run_dir of an existing "
                     "run, or leave out --resume to start a new one there")
  if not os.path.exists(saved_path):
    raise ValueError(f"--resume: {run_dir} holds no run to resume (no config.json)")
  try:
    with open(saved_path) as f:
      saved = config_from_dict(json.load(f))
  except (OSError, json.JSONDecodeError) as e:
    raise ValueError(f"--resume: cannot read {saved_path} ({e}); restore it, or start a new "
                     "run directory") from None
  # Without --config the saved config is the base; with it, the file's experiment must be
  # the saved one.
  given = load_config(path, overrides, base=None if path else saved, **(fields or {}))
  changed = differences(saved, given, ignore=BUDGET_KEYS)
  if changed:
    raise ValueError(
        f"--resume: the run in {run_dir} was made with another config; only "
        f"{', '.join(BUDGET_KEYS)} may change on resume. Differences (saved -> given):\n  "
        + "\n  ".join(changed) + "\nLeave out --config to resume with the saved one "
        f"({saved_path}).")
  return given


def main(argv=None) -> int:
  args = parse_args(argv)
  if args.print_config:
    return print_config(args, "bangbang-train")
  if argv is None:  # a command line: restart with the in-process Reverb server on loopback
    from bangbang_acme import loopback
    try:
      loopback.restart_preloaded(args.bind_all_interfaces)
    except loopback.LoopbackError as e:
      return _error("bangbang-train", e)
  try:
    config, run_dir = _experiment(args, "bangbang-train")
  except ValueError as e:
    return _error("bangbang-train", e)
  from bangbang_acme import checkpoint, local
  from bangbang_acme.run_dir import RunDirError
  try:
    result = local.run(config, run_dir, resume=args.resume,
                       checkpoint_minutes=args.checkpoint_minutes)
  except (checkpoint.CheckpointError, FileExistsError, RunDirError) as e:
    return _error("bangbang-train", e)
  print(f"done: {result['env_steps']} env steps, {result['learner_steps']} learner steps, "
        f"eval return {result['eval_return_mean']:.1f} ± {result['eval_return_std']:.1f}, "
        f"{result['wall_seconds']:.0f} s; run directory {run_dir}")
  return 0


def main_distributed(argv=None) -> int:
  # First, before anything slow is imported: a Ctrl-C or SIGTERM from here on is a request that
  # the launcher acts on (never an exception that a callback could swallow), and a closed
  # stdout/stderr cannot break it (bangbang_acme.stopping).
  from bangbang_acme import stopping
  stopping.safe_stdio()
  stop = stopping.StopRequest.install()
  parser = _parser("bangbang-launch", "Train MPO, SAC or PPO as a Launchpad program on this machine: a "
                   "Reverb replay server, a counter, the learner, N actors and an evaluator, "
                   "each its own process (logs in <run_dir>/nodes/).")
  parser.add_argument("--num_actors", type=int, default=2, help="actor processes")
  args = parser.parse_args(argv)
  if args.print_config:
    return print_config(args, "bangbang-launch")
  try:
    config, run_dir = _experiment(args, "bangbang-launch")
    if args.num_actors < 1:
      raise ValueError(f"--num_actors must be >= 1, got {args.num_actors}")
  except ValueError as e:
    return _error("bangbang-launch", e)
  from bangbang_acme import checkpoint, launcher, loopback
  from bangbang_acme.run_dir import RunDirError
  try:
    return launcher.run(config, run_dir, num_actors=args.num_actors, resume=args.resume,
                        checkpoint_minutes=args.checkpoint_minutes, stop=stop,
                        bind_all_interfaces=args.bind_all_interfaces)
  except (checkpoint.CheckpointError, FileExistsError, ImportError, RunDirError,
          loopback.LoopbackError) as e:
    return _error("bangbang-launch", e)


if __name__ == "__main__":
  sys.exit(main())
