"""Behavioural cloning from a trained Gaussian teacher (paper: section "behavioural cloning").

DAgger-style: each iteration the student acts in the environment (sampling its policy), the
teacher labels every visited state with its greedy action, and the student maximises the
log-likelihood of the labels over everything gathered so far. A Gaussian student fits the
teacher's action (clipped to the bounds); a Bernoulli (or any categorical) student fits the
teacher's action discretised to the nearest atom per dimension.
"""
from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class CloningConfig:
  iterations: int = 20
  episodes_per_iteration: int = 1
  sgd_steps: int = 200           # per iteration, on the aggregate data
  batch_size: int = 256
  learning_rate: float = 1e-3
  eval_episodes: int = 2


def labels(teacher_actions: np.ndarray, networks) -> np.ndarray:
  """What the student is fit to: the clipped action (Gaussian) or the nearest atom."""
  a = np.clip(np.asarray(teacher_actions, np.float32), -1.0, 1.0)
  if networks.atoms is None:
    return a
  atoms = np.asarray(networks.atoms, np.float32)                      # [D, K]
  nearest = np.argmin(np.abs(a[..., None] - atoms), axis=-1)          # [N, D]
  return np.take_along_axis(atoms[None].repeat(len(a), 0), nearest[..., None], -1)[..., 0]


def clone(teacher, student_networks, make_environment, config: CloningConfig = CloningConfig(),
          seed: int = 0, log=None) -> list:
  """Trains a student policy on `student_networks`; returns rows (iteration, labelled steps,
  student greedy return mean and std) after each iteration. `teacher` has `select_action`;
  `make_environment(seed_offset)` makes the task."""
  import jax
  import jax.numpy as jnp
  import optax
  from bangbang_acme import acting, loops

  networks = student_networks
  key = jax.random.PRNGKey(seed)
  params = networks.policy.init(key, jnp.zeros((1, networks.observation_size), jnp.float32))
  optimiser = optax.adam(config.learning_rate)
  opt_state = optimiser.init(params)

  @jax.jit
  def update(params, opt_state, observations, targets):
    def loss(p):
      return -jnp.mean(networks.policy.apply(p, observations).log_prob(targets))
    value, grads = jax.value_and_grad(loss)(params)
    updates, opt_state = optimiser.update(grads, opt_state)
    return optax.apply_updates(params, updates), opt_state, value

  class Source:
    def get_variables(self, names):
      return [params for _ in names]

  environment = make_environment(0)
  evaluation = make_environment(1_000_003)
  rng = np.random.default_rng(seed)
  observations, targets, rows = [], [], []
  for iteration in range(1, config.iterations + 1):
    actor = acting.Actor(networks, Source(), seed=seed * 1009 + iteration, evaluation=False)
    for _ in range(config.episodes_per_iteration):
      seen = []
      loops.run_episode(environment, actor,
                        record=lambda ts, a, nxt: seen.append(np.asarray(ts.observation)))
      seen = np.asarray(seen, np.float32)
      observations.append(seen)
      targets.append(labels(np.stack([teacher.select_action(o) for o in seen]), networks))
    data_x, data_y = np.concatenate(observations), np.concatenate(targets)
    for _ in range(config.sgd_steps):
      index = rng.integers(0, len(data_x), config.batch_size)
      params, opt_state, value = update(params, opt_state, data_x[index], data_y[index])
    greedy = acting.Actor(networks, Source(), seed=0, evaluation=True)
    mean, std = loops.evaluate(evaluation, greedy, config.eval_episodes)
    rows.append({"iteration": iteration, "labelled_steps": int(len(data_x)),
                 "return_mean": mean, "return_std": std, "loss": float(value)})
    if log is not None:
      log(f"    iteration {iteration}: {len(data_x)} labels, loss {float(value):.3f}, "
          f"return {mean:.1f}")
  return rows
