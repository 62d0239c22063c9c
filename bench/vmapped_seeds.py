"""Several seeds in one learner step: `jax.vmap(sgd_step)` over N seeds' states and batches
against N separate jitted steps, at walker sizes, in alternating rounds (medians and per-round
ratios; this machine's speed drifts within seconds). Above 1x, one program training N seeds
with a vmapped learner would beat N programs per SGD step of each seed.

  .venv/bin/python bench/vmapped_seeds.py [--heads gaussian bang_bang] [--seeds 2 3 4]
"""
from __future__ import annotations

import argparse
import functools
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "bench"))
from learner import make_batch  # noqa: E402  (bench/learner.py)

from bangbang_acme.cli import HelpFormatter
from bangbang_acme.agents.mpo import learning  # noqa: E402
from bangbang_acme.cli import split_list  # noqa: E402
from bangbang_acme.agents.mpo.config import MPOConfig  # noqa: E402
from bangbang_acme.experiment import NetworkConfig  # noqa: E402
from bangbang_acme.heads import PolicyHead  # noqa: E402
from bangbang_acme.networks import make_networks  # noqa: E402


def measure(head_name: str, num_seeds: int, rounds: int, calls: int):
  head = PolicyHead.parse(head_name)
  observation_size, action_size = 24, 6  # walker:walk
  config, network = MPOConfig(), NetworkConfig()
  networks = make_networks(-np.ones(action_size), np.ones(action_size), observation_size, head,
                           network.policy_layer_sizes, network.critic_layer_sizes,
                           clip_critic_actions=True)
  optimizers = learning.make_optimizers(config)
  step = functools.partial(learning.sgd_step, networks, config, optimizers)
  states = [learning.init_training_state(networks, config, optimizers, jax.random.PRNGKey(i))
            for i in range(num_seeds)]
  batches = [jax.device_put(make_batch(head, config.batch_size, config.sequence_length,
                                       observation_size, action_size,
                                       np.random.default_rng(i))) for i in range(num_seeds)]
  stack = lambda trees: jax.tree_util.tree_map(lambda *x: jnp.stack(x), *trees)
  stacked = {"state": stack(states), "batch": stack(batches)}
  single, vmapped = jax.jit(step), jax.jit(jax.vmap(step))

  def separate():
    for i, batch in enumerate(batches):
      states[i] = single(states[i], batch)[0]
    return states

  def together():
    stacked["state"] = vmapped(stacked["state"], stacked["batch"])[0]
    return stacked["state"]

  times = {"separate": [], "vmapped": []}
  for fn in (separate, together):
    jax.block_until_ready(fn())
  for _ in range(rounds):
    for name, fn in (("separate", separate), ("vmapped", together)):
      start = time.perf_counter()
      for _ in range(calls):
        out = fn()
      jax.block_until_ready(out)
      times[name].append((time.perf_counter() - start) / calls)
  ratios = np.asarray(times["separate"]) / np.asarray(times["vmapped"])
  print(f"| {head_name} | {num_seeds} | {1e3 * np.median(times['separate']):.1f} | "
        f"{1e3 * np.median(times['vmapped']):.1f} | {np.median(ratios):.2f} "
        f"({ratios.min():.2f}–{ratios.max():.2f}) |", flush=True)


def main(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                   formatter_class=HelpFormatter)
  parser.add_argument("--heads", nargs="+", default=["gaussian", "bang_bang"], help="policy heads")
  parser.add_argument("--seeds", nargs="+", default=["2", "3", "4"],
                      help="numbers of seeds per vmapped step")
  parser.add_argument("--rounds", type=int, default=5, help="alternating rounds")
  parser.add_argument("--calls", type=int, default=10, help="calls per timed block")
  args = parser.parse_args(argv)
  print("| head | seeds | separate steps, ms | one vmapped step, ms | speed-up (rounds) |")
  print("| --- | --- | --- | --- | --- |")
  for head in split_list(args.heads):
    for n in split_list(args.seeds):
      measure(head, int(n), args.rounds, args.calls)


if __name__ == "__main__":
  main()
