"""Throughput of the distributed program, measured side by side in one run.

(a) env steps/s of the program (launcher, local_mp) with 1 and with 2 actors, the rate limiter
    relaxed (a huge error buffer: actors never wait for the learner), beside 1 and 2 raw
    dm_control processes stepping the same task with random actions. This 2-core box gives only
    ~1.1-1.5x for two processes; the ratios to compare are program/raw at equal process counts.
(b) rate-limited (the config's samples_per_insert): env steps/s divided by what the learner's
    speed allows, learner SGD steps/s x batch / samples_per_insert x period (items are sequences
    that start every `period` env steps). Near 1: the learner is the only bottleneck.
(c) Courier parameter-fetch latency, p50/p99 of the actors' per-episode percentiles.

Each program runs for --seconds after its first completed episode, then gets SIGINT.

  .venv/bin/python bench/throughput.py [--seconds 60] [--task cartpole:swingup]
"""
import argparse
import csv
import glob
import multiprocessing
import os
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

from bangbang_acme.cli import HelpFormatter
from bangbang_acme.launcher import read_counts


def raw_worker(task, seconds, queue):
  from bangbang_acme import _quiet  # noqa: F401
  from dm_control import suite
  domain, name = task.split(":")
  env = suite.load(domain, name, task_kwargs={"random": os.getpid()})
  spec = env.action_spec()
  rng = np.random.default_rng(0)
  env.reset()
  steps, start = 0, time.perf_counter()
  while time.perf_counter() - start < seconds:
    if env.step(rng.choice([-1.0, 1.0], spec.shape)).last():
      env.reset()
    steps += 1
  queue.put(steps / (time.perf_counter() - start))


def raw_steps_per_second(task, processes, seconds):
  """Summed env steps/s of `processes` raw dm_control processes running at once."""
  queue = multiprocessing.Queue()
  workers = [multiprocessing.Process(target=raw_worker, args=(task, seconds, queue))
             for _ in range(processes)]
  for w in workers:
    w.start()
  rates = [queue.get() for _ in workers]
  for w in workers:
    w.join()
  return sum(rates)


def stop_program(process):
  """Ctrl-C to a program started in its own session; SIGKILL to the session after 60 s."""
  process.send_signal(signal.SIGINT)
  try:
    process.wait(60)
  except subprocess.TimeoutExpired:
    os.killpg(process.pid, signal.SIGKILL)


def run_program(args, num_actors, overrides):
  """(env steps/s, learner steps/s, actor log rows) over `args.seconds` of a running program."""
  run_dir = os.path.join(tempfile.mkdtemp(), "run")
  command = [sys.executable, "launch/run_distributed.py", "--task", args.task,
             "--head", args.head, "--num_actors", str(num_actors), "--run_dir", run_dir,
             "--num_env_steps", "100000000", "--eval_episodes", "0"]
  for override in overrides:
    command += ["--set", override]
  process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             start_new_session=True)
  try:
    deadline = time.time() + 600
    while read_counts(run_dir).get("env_steps", 0) == 0 or "learner_steps" not in read_counts(run_dir):
      if time.time() > deadline or process.poll() is not None:
        raise RuntimeError(f"the program did not start; see {run_dir}/nodes")
      time.sleep(1)
    first, start = read_counts(run_dir), time.time()
    time.sleep(args.seconds)
    last, elapsed = read_counts(run_dir), time.time() - start
  finally:
    stop_program(process)
  rows = []
  for path in glob.glob(os.path.join(run_dir, "logs", "actor_*.csv")):
    with open(path, newline="") as f:
      rows += list(csv.DictReader(f))
  env_rate = (last["env_steps"] - first["env_steps"]) / elapsed
  learner_rate = (last["learner_steps"] - first["learner_steps"]) / elapsed
  return env_rate, learner_rate, rows


def main():
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                   formatter_class=HelpFormatter)
  parser.add_argument("--task", default="cartpole:swingup", help="domain:task")
  parser.add_argument("--head", default="bang_bang", help="policy head")
  parser.add_argument("--seconds", type=float, default=60.0, help="window per program")
  args = parser.parse_args()
  from bangbang_acme.experiment import load_config
  config = load_config(None, [], task=args.task, policy=args.head)
  relaxed = ["replay.error_buffer=1e12"]

  print(f"{args.task}, {args.head}, {args.seconds:.0f} s windows")
  print("(a) rate limiter relaxed")
  fetches = []
  for n in (1, 2):
    raw = raw_steps_per_second(args.task, n, args.seconds)
    env_rate, _, rows = run_program(args, n, relaxed)
    fetches += rows
    print(f"  {n} actor(s): program {env_rate:7.0f} env steps/s | {n} raw process(es) "
          f"{raw:7.0f} | ratio {env_rate / raw:.2f}", flush=True)
  print(f"(b) rate-limited, samples_per_insert {config.replay.samples_per_insert}, 2 actors")
  env_rate, learner_rate, rows = run_program(args, 2, [])
  fetches += rows
  period = config.replay.period(config.mpo.sequence_length)
  allowed = learner_rate * config.mpo.batch_size / config.replay.samples_per_insert * period
  print(f"  env steps/s {env_rate:.0f}, learner steps/s {learner_rate:.2f}, allowed by the "
        f"learner {allowed:.0f} env steps/s | ratio {env_rate / max(allowed, 1e-9):.2f}")
  p50 = [float(r["fetch_ms_p50"]) for r in fetches if r.get("fetch_ms_p50") not in ("", "nan")]
  p99 = [float(r["fetch_ms_p99"]) for r in fetches if r.get("fetch_ms_p99") not in ("", "nan")]
  print(f"(c) parameter fetch over Courier: p50 {np.median(p50):.2f} ms, p99 "
        f"{np.percentile(p99, 99):.2f} ms ({len(p50)} episodes)")


if __name__ == "__main__":
  main()
