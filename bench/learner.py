"""Learner throughput: SGD steps/s of `Learner.step()` beside a minimal jitted step, per head.

The minimal step is `jax.jit(sgd_step)` on a device-resident batch in a bare loop (no iterator,
no host transfer, no metrics fetch, no logging); the Learner pulls a host (numpy) batch from an
iterator, runs the same compiled step and fetches its metrics each call. The fused variant runs
`steps_per_update` SGD steps under one `lax.scan` per `Learner.step()`. For a categorical head
with at most N joint actions (`mpo.enumerate_actions`, e.g. `--action_size 1`), the `sampled`
column is the minimal step with N sampled actions instead (`mpo.enumerate_actions=false`, the
paper's). All measured in this run.

Defaults are the experiment's (batch, sequence length, critic sizes); `--paper` takes the
paper's (batch 256, critic 512-512-256).

  .venv/bin/python bench/learner.py [--paper] [--batch_size 64] [--sequence_length 4] [--steps 20]
"""
import argparse
import dataclasses
import functools
import itertools
import time

import jax
import numpy as np

from bangbang_acme import learning
from bangbang_acme.config import MPOConfig
from bangbang_acme.experiment import NetworkConfig
from bangbang_acme.networks import PolicyHead, make_networks


def make_batch(head, batch_size, t, obs_size, act_size, rng, leading=()):
  shape = leading + (batch_size, t)
  if head.kind == "gaussian":
    action = rng.uniform(-1, 1, shape + (act_size,))
  else:
    action = rng.choice(np.linspace(-1, 1, head.num_atoms), shape + (act_size,))
  f32 = lambda x: np.asarray(x, np.float32)
  return learning.SequenceBatch(f32(rng.normal(size=shape + (obs_size,))), f32(action),
                                f32(rng.normal(size=shape)), f32(np.ones(shape)),
                                f32(np.full(shape, -1.0)), f32(np.ones(shape)))


def timed(fn, steps):
  fn()  # compile and warm up
  fn()
  start = time.perf_counter()
  for _ in range(steps):
    fn()
  return steps / (time.perf_counter() - start)


def main():
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--heads", default="gaussian,bang_bang,bang_off_bang,categorical:5")
  parser.add_argument("--batch_size", type=int, default=MPOConfig.batch_size)
  parser.add_argument("--sequence_length", type=int, default=MPOConfig.sequence_length)
  parser.add_argument("--critic_layer_sizes", default=",".join(
      map(str, NetworkConfig.critic_layer_sizes)))
  parser.add_argument("--paper", action="store_true",
                      help="the paper's batch 256 and critic 512,512,256")
  parser.add_argument("--observation_size", type=int, default=24)  # walker walk
  parser.add_argument("--action_size", type=int, default=6)
  parser.add_argument("--fused", type=int, default=8, help="steps per lax.scan in the fused run")
  parser.add_argument("--steps", type=int, default=20)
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
  for spec in args.heads.split(","):
    head = PolicyHead.parse(spec)
    networks = make_networks(-np.ones(args.action_size), np.ones(args.action_size),
                             args.observation_size, head, critic_layer_sizes=critic_sizes)
    config = MPOConfig(batch_size=args.batch_size, sequence_length=args.sequence_length)
    batch = make_batch(head, args.batch_size, args.sequence_length, args.observation_size,
                       args.action_size, rng)

    device_batch = jax.device_put(batch)

    def minimal_rate_of(config):
      optimizers = learning.make_optimizers(config)
      state = [learning.init_training_state(networks, config, optimizers, jax.random.PRNGKey(0))]
      step = jax.jit(functools.partial(learning.sgd_step, networks, config, optimizers))

      def minimal():
        state[0], _ = step(state[0], device_batch)
        jax.block_until_ready(state[0].policy_params)
      return timed(minimal, args.steps)
    minimal_rate = minimal_rate_of(config)
    sampled = "-"
    if learning.joint_atom_indices(networks, config) is not None:
      sampled_rate = minimal_rate_of(dataclasses.replace(config, enumerate_actions=False))
      sampled = f"{sampled_rate:9.2f} {minimal_rate / sampled_rate:16.2f}"

    learner = learning.Learner(networks, config, itertools.repeat(batch))
    learner_rate = timed(learner.step, args.steps)

    fused_config = MPOConfig(batch_size=args.batch_size, sequence_length=args.sequence_length,
                             steps_per_update=args.fused)
    stacked = make_batch(head, args.batch_size, args.sequence_length, args.observation_size,
                         args.action_size, rng, leading=(args.fused,))
    fused = learning.Learner(networks, fused_config, itertools.repeat(stacked))
    fused_rate = timed(fused.step, max(2, args.steps // args.fused)) * args.fused
    print(f"{head.name:>14} {minimal_rate:9.2f} {learner_rate:9.2f} "
          f"{learner_rate / minimal_rate:6.2f} {fused_rate:11.2f} {fused_rate / minimal_rate:6.2f} {sampled}")
  print("columns: SGD steps/s; ratio = Learner / minimal (goal >= 0.9)")


if __name__ == "__main__":
  main()
