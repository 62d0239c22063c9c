"""PPO's pieces (Schulman et al. 2017) as pure functions, on the project's replay sequences.

Shape key: T steps per trajectory as the adder writes them (step t holds o_t, a_t, r_t, d_t,
log μ(a_t|o_t) and the real-step mask m_t; the adder's dummy step at an episode's final
observation has m = 0), B trajectories; M transitions of a flat minibatch (the loss's).

- `gae`: generalised advantage estimation, A_t = Σ_k (γλ)^k δ_{t+k} with
  δ_t = r_t + γ d_t V(o_{t+1}) − V(o_t), cut where the episode ends (d_t = 0) and at steps that
  are not real; advantages and value targets (A_t + V(o_t)) for t = 0..T-2, the last step's
  value bootstrapping the rest.
- `clipped_surrogate`: −mean min(ρ A, clip(ρ, 1 ± ε) A) with ρ = π(a|o) / μ(a|o).
- `value_loss`: 0.5·mean (V − target)² (optionally clipped around the old values, as in the
  PPO2 baselines).
The heads give exact log-probabilities and entropies (the categorical ones too), so PPO needs no
straight-through estimator.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from bangbang_acme import shapes


def masked_mean(x, mask):
  return jnp.sum(x * mask) / jnp.maximum(jnp.sum(mask), 1.0)


def gae(reward, discount, value, mask, gamma: float, lambda_: float):
  """[T] each -> (advantages [T-1], value targets [T-1]) for one trajectory.

  reward, discount: r_t and the environment's d_t after a_t; value: V(o_t) at every step
  (the last bootstraps); mask: 1 on real steps. A step that is not real has advantage 0 and
  passes nothing back to the steps before it.
  """
  shapes.check("ppo.gae", reward=(reward, "T"), discount=(discount, "T"), value=(value, "T"),
               mask=(mask, "T"))

  def backward(carry, x):
    r, d, v, v_next, m = x
    delta = r + gamma * d * v_next - v
    advantage = m * (delta + gamma * lambda_ * d * carry)
    return advantage, advantage

  xs = (reward[:-1], discount[:-1], value[:-1], value[1:], mask[:-1])
  _, advantages = jax.lax.scan(backward, jnp.zeros((), value.dtype), xs, reverse=True)
  return advantages, advantages + value[:-1]


def clipped_surrogate(log_prob, old_log_prob, advantage, mask, epsilon: float):
  """[M] each -> (loss, clip fraction, approximate KL(μ || π)) over the real steps."""
  shapes.check("ppo.clipped_surrogate", log_prob=(log_prob, "M"),
               old_log_prob=(old_log_prob, "M"), advantage=(advantage, "M"), mask=(mask, "M"))
  log_ratio = log_prob - old_log_prob
  ratio = jnp.exp(log_ratio)
  unclipped = ratio * advantage
  clipped = jnp.clip(ratio, 1.0 - epsilon, 1.0 + epsilon) * advantage
  loss = -masked_mean(jnp.minimum(unclipped, clipped), mask)
  clip_fraction = masked_mean((jnp.abs(ratio - 1.0) > epsilon).astype(ratio.dtype), mask)
  # The low-variance estimator E_μ[(ρ - 1) - log ρ] >= 0.
  approx_kl = masked_mean((ratio - 1.0) - log_ratio, mask)
  return loss, clip_fraction, approx_kl


def value_loss(value, target, mask, old_value=None, epsilon=None):
  """0.5·mean (V − target)²; with `old_value` and `epsilon`, the larger of that and the loss of
  V clipped to old_value ± epsilon. All [M]."""
  shapes.check("ppo.value_loss", value=(value, "M"), target=(target, "M"), mask=(mask, "M"),
               old_value=(old_value, "M"))
  loss = jnp.square(value - target)
  if old_value is not None and epsilon is not None:
    clipped = old_value + jnp.clip(value - old_value, -epsilon, epsilon)
    loss = jnp.maximum(loss, jnp.square(clipped - target))
  return 0.5 * masked_mean(loss, mask)
