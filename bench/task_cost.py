"""What one run of each task costs here: env steps/s and SGD steps/s of the main command.

For each task x head it launches the README's main command (the distributed program, 2 actors,
the task's config file) with a budget it will not reach, lets it learn for --seconds after the
learner's first SGD step, stops it with SIGINT, and reads the rates off the run's own logs over
that window (actor rows: env steps; learner rows: SGD steps). Runs go one at a time. The rate
limiter ties env steps to SGD steps (samples_per_insert / (batch_size x sequence period) SGD
steps per env step), so the learner's speed sets both. It prints a table with the hours that
the budgets of the benchmark protocol (configs/protocol.toml) would take at these rates.

  .venv/bin/python bench/task_cost.py [--tasks walker:walk finger:spin] [--heads gaussian
      bang_bang] [--seconds 60] [--out bench/out/task-cost]
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from bangbang_acme.cli import HelpFormatter
from bangbang_acme import runs  # noqa: E402
from bangbang_acme.studies import protocol  # noqa: E402

DEFAULT_TASKS = ("cartpole:swingup_sparse", "finger:spin", "walker:walk", "cheetah:run",
                 "quadruped:run")


def _rows(run_dir: str, source: str):
  return runs.read_log(run_dir, source)


def rates(run_dir: str, start: float, end: float) -> dict:
  """env steps/s (summed over actors) and SGD steps/s over [start, end] (unix seconds)."""
  env = []
  for name in sorted(os.listdir(os.path.join(run_dir, "logs"))):
    if name.startswith("actor") and name.endswith(".csv"):
      log = _rows(run_dir, name[:-4])
      env.append(log)
  times = np.concatenate([log["time"] for log in env])
  steps = np.concatenate([log["env_steps"] for log in env])  # the shared counter's count
  inside = (times >= start) & (times <= end)
  learner = _rows(run_dir, "learner")
  lin = (learner["time"] >= start) & (learner["time"] <= end)

  def slope(t, y):
    return float(np.polyfit(t, y, 1)[0]) if len(t) >= 2 else float("nan")

  return {"env_steps_per_second": slope(times[inside], steps[inside]),
          "sgd_steps_per_second": slope(learner["time"][lin], learner["learner_steps"][lin])}


def probe(task: str, head: str, seconds: float, out: str) -> dict:
  run_dir = os.path.join(out, f"{task.replace(':', '_')}-{head}")
  if os.path.exists(os.path.join(run_dir, "cost.json")):
    with open(os.path.join(run_dir, "cost.json")) as f:
      return json.load(f)
  if os.path.exists(run_dir):
    raise SystemExit(f"{run_dir} holds an unfinished probe: move it away to rerun it")
  config = os.path.join(ROOT, "configs", task.replace(":", "_") + ".toml")
  command = [sys.executable, os.path.join(ROOT, "launch", "run_distributed.py"), "--config",
             config, "--head", head, "--num_actors", "2", "--num_env_steps", "100000000",
             "--eval_every", "100000000", "--run_dir", run_dir]
  os.makedirs(out, exist_ok=True)
  with open(run_dir + ".log", "w") as log:
    process = subprocess.Popen(command, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
    first = None
    deadline = time.time() + 600
    while time.time() < deadline and process.poll() is None:
      time.sleep(2)
      learner = _rows(run_dir, "learner") if os.path.exists(run_dir) else {}
      if first is None and learner and np.nanmax(learner["learner_steps"]) > 0:
        first = time.time()
      if first is not None and time.time() - first >= seconds + 10:
        break
    process.send_signal(signal.SIGINT)
    process.wait(timeout=120)
  if first is None:
    raise SystemExit(f"{task} {head}: the learner never stepped; see {run_dir}.log")
  result = {"task": task, "head": head, "window_seconds": seconds,
            **rates(run_dir, first + 10, first + 10 + seconds)}
  with open(os.path.join(run_dir, "cost.json"), "w") as f:
    json.dump(result, f)
  return result


def main(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                   formatter_class=HelpFormatter)
  parser.add_argument("--tasks", nargs="+", default=DEFAULT_TASKS, help="domain:task names")
  parser.add_argument("--heads", nargs="+", default=("gaussian", "bang_bang"), help="policy heads")
  parser.add_argument("--seconds", type=float, default=60.0,
                      help="measurement window after the learner's first 10 s")
  parser.add_argument("--out", default=os.path.join(ROOT, "bench", "out", "task-cost"),
                      help="probe run directories (a finished probe is read back, not rerun)")
  args = parser.parse_args(argv)
  plan = protocol.load()
  print("| task | head | env steps/s | SGD steps/s | protocol budget | hours per run |")
  print("| --- | --- | --- | --- | --- | --- |")
  for task in args.tasks:
    for head in args.heads:
      r = probe(task, head, args.seconds, args.out)
      budget = plan.tasks[task].num_env_steps if task in plan.tasks else None
      hours = budget / r["env_steps_per_second"] / 3600 if budget else float("nan")
      print(f"| {task} | {head} | {r['env_steps_per_second']:.0f} | "
            f"{r['sgd_steps_per_second']:.1f} | {budget or '-'} | {hours:.2f} |", flush=True)


if __name__ == "__main__":
  main()
