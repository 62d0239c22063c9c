"""The learner's data path at a config's sizes: Reverb's TensorFlow dataset (what the runners
use, `replay.BatchIterator`) against Reverb's own sampler with the batch stacked in numpy (no
TensorFlow), each alone and each feeding the learner, beside the learner on a fixed batch.

A server of the config's table (no rate limiter) runs in a process of its own, filled by a few
episodes of an untrained actor, as `bench/learner_in_program.py`'s "from replay" does. Rows
alternate in `--repeats` rounds (this machine's speed drifts within minutes), so a ratio pairs
the blocks of one round; CPU is this process's (its TensorFlow, gRPC and XLA threads).

  .venv/bin/python bench/data_path.py [--config configs/walker_walk.toml] [--repeats 5]
      [--batches 100] [--steps 40]
"""
from __future__ import annotations

import argparse
import itertools
import os
import statistics
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "bench"))
from learner_in_program import filled_server  # noqa: E402  (bench/learner_in_program.py)

from bangbang_acme.cli import HelpFormatter  # noqa: E402


def sampler_batches(address: str, table: str, batch_size: int):
  """SequenceBatches from Reverb's pybind sampler (the C++ client's own sampling threads and
  `batch_size` samples in flight), each batch's columns stacked in numpy."""
  import reverb
  import tree
  from bangbang_acme.agents.base import SequenceBatch
  client = reverb.Client(address)
  signature = client.server_info()[table].signature
  sampler = client._client.NewSampler(table, -1, batch_size)  # -1: no limit on samples
  while True:
    items = [sampler.GetNextTrajectory()[4:] for _ in range(batch_size)]  # [4:]: the columns
    step = tree.unflatten_as(signature, [np.stack(c) for c in zip(*items)])
    yield SequenceBatch(observation=step.observation, action=step.action, reward=step.reward,
                        discount=step.discount, log_prob=step.extras["log_prob"],
                        mask=step.extras["mask"])


def timed(rows: dict, count: int, repeats: int, wait=lambda name: None) -> dict:
  """rows: name -> call; `count` calls of each in turn per round. name -> [(calls/s, CPU ms
  per call)] per round."""
  for call in rows.values():  # warm up (compile, fill prefetch buffers)
    for _ in range(3):
      call()
  for name in rows:
    wait(name)
  results = {name: [] for name in rows}
  for _ in range(repeats):
    for name, call in rows.items():
      cpu, start = time.process_time(), time.perf_counter()
      for _ in range(count):
        call()
      wait(name)
      wall = time.perf_counter() - start
      results[name].append((count / wall, 1000 * (time.process_time() - cpu) / count))
  return results


def print_rows(results: dict, unit: str, base: str):
  for name, rounds in results.items():
    ratios = [a / b for (a, _), (b, _) in zip(rounds, results[base])]
    print(f"  {name:34s} {statistics.median(r for r, _ in rounds):7.1f} {unit}/s "
          f"{statistics.median(c for _, c in rounds):6.2f} CPU ms/{unit}  "
          f"ratio to {base} {statistics.median(ratios):.2f} "
          f"({min(ratios):.2f}-{max(ratios):.2f})", flush=True)


def main():
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                   formatter_class=HelpFormatter)
  parser.add_argument("--config", default="configs/walker_walk.toml", help="TOML file")
  parser.add_argument("--repeats", type=int, default=5, help="alternating rounds")
  parser.add_argument("--batches", type=int, default=100, help="batches per block, iterators")
  parser.add_argument("--steps", type=int, default=40, help="SGD steps per block, learners")
  args = parser.parse_args()
  import jax
  from bangbang_acme import builder
  from bangbang_acme.experiment import load_config
  config = load_config(args.config, [])
  table, batch_size = builder.table_name(config), builder.batch_size(config)
  with filled_server(config) as (address, _):
    dataset = builder.make_iterator(config, address)
    sampler = sampler_batches(address, table, batch_size)
    print(f"{args.config}: batches of {batch_size} items from {table!r}, "
          f"{args.repeats} alternating rounds")
    print_rows(timed({"TF dataset (the runners')": lambda: next(dataset),
                      "pybind sampler + numpy stack": lambda: next(sampler)},
                     args.batches, args.repeats), "batch", "TF dataset (the runners')")
    networks = builder.make_networks(config, builder.make_env(config))
    fixed = next(dataset)
    learners = {
        "learner on a fixed batch": builder.make_learner(config, networks,
                                                         itertools.repeat(fixed)),
        "learner from TF dataset": builder.make_learner(config, networks, dataset),
        "learner from pybind sampler": builder.make_learner(config, networks, sampler),
    }
    results = timed({n: l.step for n, l in learners.items()}, args.steps, args.repeats,
                    wait=lambda n: jax.block_until_ready(learners[n].state.policy_params))
    print_rows(results, "step", "learner on a fixed batch")
    dataset.close()


if __name__ == "__main__":
  main()
