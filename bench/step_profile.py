"""Where the MPO step's time goes: the jitted `sgd_step` alone (SGD steps/s, XLA's FLOP count,
GFLOP/s and its fraction of this machine's matmul peak, measured in the same process) and the
same work cut into its parts, each jitted alone, per head, at walker and cartpole sizes.

XLA's CPU runtime here (jaxlib 0.6, thunks) emits no per-fusion events to `jax.profiler`, so the
parts are timed as separate programs: they sum to about the whole step (the row "sum of parts").
All timings are medians over `--repeats` rounds that alternate between the rows, since this
machine's speed drifts within seconds.

  .venv/bin/python bench/step_profile.py [--heads gaussian,bang_bang] [--sizes walker,cartpole]
      [--repeats 5] [--steps 30]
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

SIZES = {"walker": (24, 6), "cartpole": (5, 1)}  # observation size, action dimensions


def flops(compiled) -> float:
  analysis = compiled.cost_analysis()
  analysis = analysis[0] if isinstance(analysis, (list, tuple)) else analysis
  return float(analysis.get("flops", float("nan")))


def parts(head_name: str, size: str):
  """name -> (jitted fn, args) for the whole step and each of its parts."""
  observation_size, action_size = SIZES[size]
  config = MPOConfig()
  network = NetworkConfig()
  networks = make_networks(-np.ones(action_size), np.ones(action_size), observation_size,
                           PolicyHead.parse(head_name), network.policy_layer_sizes,
                           network.critic_layer_sizes, clip_critic_actions=True)
  optimizers = learning.make_optimizers(config)
  state = learning.init_training_state(networks, config, optimizers, jax.random.PRNGKey(0))
  b, t = config.batch_size, config.sequence_length
  batch = jax.device_put(make_batch(networks.head, b, t, observation_size, action_size,
                                    np.random.default_rng(0)))
  obs = batch.observation.reshape(b * t, -1)
  mask = batch.mask.reshape(b * t)
  target = networks.policy.apply(state.target_policy_params, obs)
  indices = learning.joint_atom_indices(networks, config)
  if indices is None:
    actions, log_prior = learning._sample(target, state.key, config.num_samples), None
  else:
    actions, log_prior = learning._all_actions(target, indices, b * t)
  sampled_q = learning._critic_on_samples(networks, state.target_critic_params, obs, actions)
  v = jnp.mean(sampled_q, 0)
  log_pi = jnp.where(batch.mask > 0, target.log_prob(batch.action.reshape(b * t, -1)).reshape(
      b, t), 0.0)
  targets = learning.critic_targets(networks, config, state, batch, log_pi, v)
  step = functools.partial(learning.sgd_step, networks, config, optimizers)
  return {
      "whole sgd_step": (step, (state, batch)),
      "target policy forward": (lambda p, o: networks.policy.apply(p, o).entropy(),
                                (state.target_policy_params, obs)),
      f"target critic at {actions.shape[0]} actions x {b * t} states": (
          lambda p, o, a: learning._critic_on_samples(networks, p, o, a),
          (state.target_critic_params, obs, actions)),
      "critic targets (Retrace)": (
          lambda s, bt, lp, vv: learning.critic_targets(networks, config, s, bt, lp, vv),
          (state, batch, log_pi, v)),
      "critic loss + gradient": (
          lambda p, bt, tg: jax.value_and_grad(learning.critic_loss, has_aux=True)(
              p, networks, bt, tg), (state.critic_params, batch, targets)),
      "E-step + M-step + gradient": (
          lambda p, d, o, m, a, q: jax.value_and_grad(learning.policy_loss, argnums=(0, 1),
                                                      has_aux=True)(
              p, d, networks, config, o, m, networks.policy.apply(state.target_policy_params,
                                                                  o), a, q, log_prior),
          (state.policy_params, state.dual_params, obs, mask, actions, sampled_q)),
      "Adam (critic + policy)": (
          lambda cp, cs, pp, ps: (optimizers.critic.update(cp, cs), optimizers.policy.update(
              pp, ps)),
          (state.critic_params, state.critic_opt_state, state.policy_params,
           state.policy_opt_state)),
  }


def main(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                   formatter_class=HelpFormatter)
  parser.add_argument("--heads", nargs="+", default=["gaussian", "bang_bang"], help="policy heads")
  parser.add_argument("--sizes", nargs="+", default=["walker", "cartpole"], choices=sorted(SIZES),
                      help="network sizes")
  parser.add_argument("--repeats", type=int, default=5, help="alternating rounds")
  parser.add_argument("--steps", type=int, default=30, help="calls per timed block")
  args = parser.parse_args(argv)
  square = jnp.ones((2048, 2048), jnp.float32)
  matmul = jax.jit(lambda x: x @ x)
  for size in args.sizes:
    for head in split_list(args.heads):
      rows = {name: (jax.jit(fn), a) for name, (fn, a) in parts(head, size).items()}
      rows["2048² matmul (peak)"] = (matmul, (square,))
      times = {name: [] for name in rows}
      for fn, a in rows.values():
        jax.block_until_ready(fn(*a))
      for _ in range(args.repeats):
        for name, (fn, a) in rows.items():
          calls = 3 if name.startswith("2048") else args.steps
          start = time.perf_counter()
          for _ in range(calls):
            out = fn(*a)
          jax.block_until_ready(out)
          times[name].append((time.perf_counter() - start) / calls)
      ms = {name: 1e3 * float(np.median(v)) for name, v in times.items()}
      peak = 2 * 2048 ** 3 / (ms["2048² matmul (peak)"] / 1e3) / 1e9
      step_flops = flops(rows["whole sgd_step"][0].lower(*rows["whole sgd_step"][1]).compile())
      step_ms = ms["whole sgd_step"]
      print(f"\n{size} sizes, {head}: sgd_step {step_ms:.1f} ms = {1e3 / step_ms:.1f} steps/s; "
            f"{step_flops / 1e9:.2f} GFLOP/step -> {step_flops / step_ms / 1e6:.0f} GFLOP/s "
            f"= {step_flops / step_ms / 1e6 / peak:.2f} of the matmul peak ({peak:.0f} GFLOP/s)")
      print("| part (each jitted alone) | ms | share of the step | GFLOP | GFLOP/s |")
      print("| --- | --- | --- | --- | --- |")
      total = 0.0
      for name, (fn, a) in rows.items():
        if name.startswith("2048"):
          continue
        f = flops(fn.lower(*a).compile())
        if name != "whole sgd_step":
          total += ms[name]
        print(f"| {name} | {ms[name]:.2f} | {ms[name] / step_ms:.2f} | {f / 1e9:.3f} | "
              f"{f / ms[name] / 1e6:.0f} |")
      print(f"| sum of parts | {total:.2f} | {total / step_ms:.2f} | | |", flush=True)


if __name__ == "__main__":
  main()
