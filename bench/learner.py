"""Learner throughput: SGD steps/s of `Learner.step()` beside a minimal jitted step, per head.

The minimal step is `jax.jit(sgd_step)` on a device-resident batch in a bare loop (no iterator,
no host transfer, no metrics fetch, no logging); the Learner pulls a host (numpy) batch from an
iterator, runs the same compiled step and fetches its metrics each call. The fused variant runs
`steps_per_update` SGD steps under one `lax.scan` per `Learner.step()`. For a categorical head
with at most N joint actions (`mpo.enumerate_actions`, e.g. `--action_size 1`), the `sampled`
column is the minimal step with N sampled actions instead (`mpo.enumerate_actions=false`, the
paper's). All measured in this run, in alternating blocks of `--steps` SGD steps (`--repeats`
rounds): this machine's speed drifts within minutes, so a ratio pairs the blocks of one round.

Defaults are the experiment's (batch, sequence length, critic sizes); `--paper` takes the
paper's (batch 256, critic 512-512-256).

  .venv/bin/python bench/learner.py [--paper] [--batch_size 64] [--sequence_length 4] [--steps 40]
      [--repeats 5] [--observation_size 5 --action_size 1]
"""
import argparse
import dataclasses
import functools
import itertools
import time

import jax
import numpy as np

from bangbang_acme.cli import HelpFormatter
from bangbang_acme.agents.base import SequenceBatch
from bangbang_acme.agents.mpo import learning
from bangbang_acme.cli import split_list
from bangbang_acme.agents.mpo.config import MPOConfig
from bangbang_acme.experiment import NetworkConfig
from bangbang_acme.heads import PolicyHead
from bangbang_acme.networks import make_networks


def make_batch(head, batch_size, t, obs_size, act_size, rng, leading=()):
  shape = leading + (batch_size, t)
  if head.kind == "gaussian":
    action = rng.uniform(-1, 1, shape + (act_size,))
  else:
    action = rng.choice(np.linspace(-1, 1, head.num_atoms), shape + (act_size,))
  f32 = lambda x: np.asarray(x, np.float32)
  return SequenceBatch(f32(rng.normal(size=shape + (obs_size,))), f32(action),
                                f32(rng.normal(size=shape)), f32(np.ones(shape)),
                                f32(np.full(shape, -1.0)), f32(np.ones(shape)))


def alternating_rates(runs: dict, steps: int, repeats: int) -> dict:
  """runs: name -> (fn, SGD steps per call, state getter). Times `steps` SGD steps of each in
  turn, `repeats` rounds, waiting for the device at each block's end (a Learner dispatches
  without waiting). Returns name -> [SGD/s per round], so a ratio can pair the blocks of one
  round: this machine's speed drifts within a run."""
  for fn, _, state in runs.values():  # compile and warm up
    fn()
    fn()
    jax.block_until_ready(state())
  rates = {name: [] for name in runs}
  for _ in range(repeats):
    for name, (fn, per_call, state) in runs.items():
      calls = max(2, steps // per_call)
      start = time.perf_counter()
      for _ in range(calls):
        fn()
      jax.block_until_ready(state())
      rates[name].append(calls * per_call / (time.perf_counter() - start))
  return rates


def median_ratio(a, b):
  return float(np.median(np.asarray(a) / np.asarray(b)))


def main():
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                   formatter_class=HelpFormatter)
  parser.add_argument("--heads", nargs="+", default=["gaussian", "bang_bang", "bang_off_bang",
                                                     "categorical:5"], help="policy heads")
  parser.add_argument("--batch_size", type=int, default=MPOConfig.batch_size,
                      help="sequences per SGD step")
  parser.add_argument("--sequence_length", type=int, default=MPOConfig.sequence_length,
                      help="steps per sequence")
  parser.add_argument("--critic_layer_sizes", default=",".join(
      map(str, NetworkConfig.critic_layer_sizes)), help="comma-separated layer widths")
  parser.add_argument("--paper", action="store_true",
                      help="the paper's batch 256 and critic 512,512,256")
  parser.add_argument("--observation_size", type=int, default=24, help="walker walk's 24")
  parser.add_argument("--action_size", type=int, default=6, help="walker walk's 6")
  parser.add_argument("--fused", type=int, default=8, help="steps per lax.scan in the fused run")
  parser.add_argument("--steps", type=int, default=40, help="SGD steps per timed block")
  parser.add_argument("--repeats", type=int, default=5,
                      help="rounds of alternating blocks; rates are medians over rounds and "
                      "ratios medians of the rounds' ratios")
  args = parser.parse_args()
  if args.paper:
    args.batch_size, args.critic_layer_sizes = 256, "512,512,256"
  critic_sizes = tuple(int(n) for n in args.critic_layer_sizes.split(","))
  rng = np.random.default_rng(0)
  print(f"jax {jax.__version__} on {jax.devices()[0].platform}; batch {args.batch_size} x "
        f"T={args.sequence_length} ({args.batch_size * args.sequence_length} states x 20 samples), "
        f"obs {args.observation_size}, actions {args.action_size}, critic {critic_sizes}")
  print(f"{'head':>14} {'minimal':>9} {'Learner':>9} {'ratio':>6} {'fused/step':>11} {'ratio':>6} "
        f"{'sampled':>9} {'minimal/sampled':>16}")
  for spec in split_list(args.heads):
    head = PolicyHead.parse(spec)
    networks = make_networks(-np.ones(args.action_size), np.ones(args.action_size),
                             args.observation_size, head, critic_layer_sizes=critic_sizes)
    config = MPOConfig(batch_size=args.batch_size, sequence_length=args.sequence_length)
    batch = make_batch(head, args.batch_size, args.sequence_length, args.observation_size,
                       args.action_size, rng)

    device_batch = jax.device_put(batch)

    def minimal_run(config):
      optimizers = learning.make_optimizers(config)
      state = [learning.init_training_state(networks, config, optimizers, jax.random.PRNGKey(0))]
      step = jax.jit(functools.partial(learning.sgd_step, networks, config, optimizers))

      def minimal():
        state[0], _ = step(state[0], device_batch)
        jax.block_until_ready(state[0].policy_params)
      return minimal, 1, lambda: state[0].policy_params

    runs = {"minimal": minimal_run(config)}
    learner = learning.make_learner(networks, config, itertools.repeat(batch))
    runs["learner"] = (learner.step, 1, lambda: learner.state.policy_params)
    fused_config = MPOConfig(batch_size=args.batch_size, sequence_length=args.sequence_length,
                             steps_per_update=args.fused)
    stacked = make_batch(head, args.batch_size, args.sequence_length, args.observation_size,
                         args.action_size, rng, leading=(args.fused,))
    fused = learning.make_learner(networks, fused_config, itertools.repeat(stacked))
    runs["fused"] = (fused.step, args.fused, lambda: fused.state.policy_params)
    enumerates = learning.joint_atom_indices(networks, config) is not None
    if enumerates:
      runs["sampled"] = minimal_run(dataclasses.replace(config, enumerate_actions=False))
    rates = alternating_rates(runs, args.steps, args.repeats)
    median = {name: float(np.median(r)) for name, r in rates.items()}
    sampled = (f"{median['sampled']:9.2f} {median_ratio(rates['minimal'], rates['sampled']):16.2f}"
               if enumerates else "-")
    print(f"{head.name:>14} {median['minimal']:9.2f} {median['learner']:9.2f} "
          f"{median_ratio(rates['learner'], rates['minimal']):6.2f} {median['fused']:11.2f} "
          f"{median_ratio(rates['fused'], rates['minimal']):6.2f} {sampled}")
  print(f"columns: SGD steps/s, medians over {args.repeats} rounds of alternating {args.steps}-step "
        "blocks; ratio = Learner / minimal in the same round (goal >= 0.9)")


if __name__ == "__main__":
  main()
