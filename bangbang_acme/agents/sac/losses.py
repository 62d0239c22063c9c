"""SAC's losses as pure functions. Shape key: B states, D action dimensions, K atoms.

The policy's samples and their entropy terms come from the head (`heads.PolicyHead.
reparameterised_sample`: the tanh-squashed Gaussian's reparameterisation, the categorical heads'
straight-through estimator of the paper's appendix). Here:
- `soft_target`, `critic_loss` (twin Q), `actor_loss`, `temperature_loss` (log α, with a target
  entropy per head kind: `target_entropy`).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from bangbang_acme import shapes


def target_entropy(head, num_dims: int, *, gaussian_per_dim: float = -1.0,
                   categorical_fraction: float = 0.5) -> float:
  """The temperature's target. A head without a largest entropy (the Gaussian):
  `gaussian_per_dim`·D (Haarnoja et al.'s -D). A categorical head: `categorical_fraction` of
  its largest entropy, D·log K: the two live on different scales (the paper's remark), so
  each has its own config value."""
  largest = head.max_entropy(num_dims)
  if largest is None:
    return gaussian_per_dim * num_dims
  return categorical_fraction * largest


def soft_target(reward, discount, next_q1, next_q2, next_entropy, alpha, gamma: float):
  """r + γ·d·(min(Q1', Q2') + α·H'), no gradient: the twin critics' common regression target.
  All [B]."""
  shapes.check("sac.soft_target", reward=(reward, "B"), discount=(discount, "B"),
               next_q1=(next_q1, "B"), next_q2=(next_q2, "B"), next_entropy=(next_entropy, "B"))
  value = jnp.minimum(next_q1, next_q2) + alpha * next_entropy
  return jax.lax.stop_gradient(reward + gamma * discount * value)


def critic_loss(q1, q2, target, mask=None):
  """0.5·mean((Q1 - y)² + (Q2 - y)²) over real transitions. All [B]."""
  shapes.check("sac.critic_loss", q1=(q1, "B"), q2=(q2, "B"), target=(target, "B"),
               mask=(mask, "B"))
  mask = jnp.ones_like(target) if mask is None else mask
  squared = 0.5 * ((q1 - target) ** 2 + (q2 - target) ** 2)
  return jnp.sum(mask * squared) / jnp.maximum(jnp.sum(mask), 1.0)


def actor_loss(q1, q2, entropy, alpha, mask=None):
  """mean(-min(Q1, Q2)(s, a~π) - α·H): maximise the soft value (α without gradient). All [B]."""
  shapes.check("sac.actor_loss", q1=(q1, "B"), q2=(q2, "B"), entropy=(entropy, "B"),
               mask=(mask, "B"))
  mask = jnp.ones_like(entropy) if mask is None else mask
  value = -jnp.minimum(q1, q2) - jax.lax.stop_gradient(alpha) * entropy
  return jnp.sum(mask * value) / jnp.maximum(jnp.sum(mask), 1.0)


def temperature_loss(log_alpha, entropy, target: float, mask=None):
  """log α · (H - target), H without gradient: α grows while the entropy is below its target.
  entropy and mask [B]."""
  shapes.check("sac.temperature_loss", log_alpha=(log_alpha, ""), entropy=(entropy, "B"),
               mask=(mask, "B"))
  mask = jnp.ones_like(entropy) if mask is None else mask
  gap = jax.lax.stop_gradient(entropy) - target
  return log_alpha * jnp.sum(mask * gap) / jnp.maximum(jnp.sum(mask), 1.0)
