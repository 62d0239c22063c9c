"""The launcher of the distributed program: checks the run directory, starts the Launchpad
program with local processes, shows progress from the counter's and evaluator's files, and
turns a node failure into a message that says where its log is and how to resume."""
from __future__ import annotations

import csv
import json
import os
import sys
import threading

from bangbang_acme import nodes
from bangbang_acme.experiment import ExperimentConfig
from bangbang_acme.local import prepare_run_dir
from bangbang_acme.progress import Progress


def read_counts(run_dir: str) -> dict:
  """The counter node's last saved counts ({} before its first save)."""
  try:
    with open(os.path.join(run_dir, nodes.COUNTER_FILE)) as f:
      return json.load(f).get("counts", {})
  except (OSError, ValueError):
    return {}


def last_evaluation(run_dir: str):
  try:
    with open(os.path.join(run_dir, "logs", "evaluator.csv"), newline="") as f:
      rows = list(csv.DictReader(f))
  except OSError:
    return None
  return rows[-1] if rows else None


def _show_progress(config: ExperimentConfig, run_dir: str, done: threading.Event):
  progress = Progress(config.num_env_steps, int(read_counts(run_dir).get("env_steps", 0)))
  while not done.wait(2.0):
    counts = read_counts(run_dir)
    evaluation = last_evaluation(run_dir)
    progress.update(int(counts.get("env_steps", 0)), int(counts.get("learner_steps", 0)),
                    float(evaluation["return_mean"]) if evaluation else float("nan"))
  progress.close()


def run(config: ExperimentConfig, run_dir: str, *, num_actors: int, resume: bool = False,
        checkpoint_minutes: float = 10.0) -> int:
  if sys.version_info[:2] != (3, 10):
    raise ImportError("the distributed program needs Launchpad, which exists for Python 3.10 "
                      "only: run it from the venv that `make setup` creates")
  from bangbang_acme import distributed
  prepare_run_dir(config, run_dir, resume)
  run_dir = os.path.abspath(run_dir)
  log_dir = os.path.join(run_dir, distributed.NODE_LOG_DIR)
  program = distributed.make_program(config, run_dir, num_actors=num_actors, resume=resume,
                                     checkpoint_minutes=checkpoint_minutes)
  print(f"run directory {run_dir}; node logs in {log_dir}/<group>/<index>", file=sys.stderr)
  manager = distributed.launch(program, run_dir)
  done = threading.Event()
  threading.Thread(target=_show_progress, args=(config, run_dir, done), daemon=True).start()
  try:
    manager.wait()
  except RuntimeError as e:  # Launchpad: "One of the workers exited with code N."
    done.set()
    manager.wait(raise_error=False)  # it has already asked the others to stop
    print(f"\nbangbang-launch: a node failed ({e}); the program was stopped. Its log is in "
          f"{log_dir} (search for 'failed' or 'Traceback'). The other nodes wrote their "
          f"final checkpoints: continue with --resume --run_dir {run_dir}", file=sys.stderr)
    return 1
  done.set()
  counts = read_counts(run_dir)
  evaluation = last_evaluation(run_dir) or {}
  print(f"done: {counts.get('env_steps', 0)} env steps, {counts.get('learner_steps', 0)} "
        f"learner steps, eval return {float(evaluation.get('return_mean', 'nan')):.1f} ± "
        f"{float(evaluation.get('return_std', 'nan')):.1f}; run directory {run_dir}")
  return 0
