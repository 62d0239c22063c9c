"""Critic targets on sequences: Retrace (Munos et al. 2016) and uncorrected n-step TD.

Shape key: T sequence length (as written by the adder), B batch.

A sequence holds steps t = 0..T-1 of (o_t, a_t, r_t, d_t, log μ(a_t|o_t), m_t), where r_t and d_t
follow a_t, and m_t is 1 for a real transition and 0 for the adder's dummy step at the final
observation and its zero padding. Targets exist for t = 0..T-2:

  G_t = r_t + γ d_t [V(o_{t+1}) + c_{t+1} (G_{t+1} − Q(o_{t+1}, a_{t+1}))],   c_{T-1} ≡ 0,

with V(o) = E_{a~π} Q_target(o, a). Retrace: c_t = λ min(1, π(a_t|o_t)/μ(a_t|o_t)) m_t. n-step TD:
c_t = m_t and Q replaced by V, i.e. G_t = r_t + γ d_t G_{t+1}, bootstrapped with V at the end.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from bangbang_acme import shapes


def off_policy_returns(r_t, discount_t, q_t, v_t, c_t):
  """[T] -> [T-1] targets G_0..G_{T-2} by the recursion in the module docstring.

  r_t, discount_t: [T] reward and γ·d after each action; q_t, v_t, c_t: [T] at each observation.
  """
  shapes.check("critic.off_policy_returns", r_t=(r_t, "T"), discount_t=(discount_t, "T"),
               q_t=(q_t, "T"), v_t=(v_t, "T"), c_t=(c_t, "T"))

  def backward(carry, x):
    r, discount, q, v, c = x
    g = r + discount * carry
    return v + c * (g - q), g

  xs = (r_t[:-1], discount_t[:-1], q_t[:-1], v_t[:-1], c_t[:-1])
  _, g = jax.lax.scan(backward, v_t[-1], xs, reverse=True)
  return g


def retrace_weights(log_pi_t, log_mu_t, mask_t, lambda_: float):
  """[T] truncated importance weights λ·min(1, π/μ), zero where the step is not real."""
  shapes.check("critic.retrace_weights", log_pi_t=(log_pi_t, "T"), log_mu_t=(log_mu_t, "T"),
               mask_t=(mask_t, "T"))
  return lambda_ * jnp.minimum(1.0, jnp.exp(log_pi_t - log_mu_t)) * mask_t


def retrace_targets(r_t, discount_t, q_t, v_t, log_pi_t, log_mu_t, mask_t, lambda_: float):
  """[T] -> [T-1] Retrace targets (Q and V from the target critic, π the target policy)."""
  c_t = retrace_weights(log_pi_t, log_mu_t, mask_t, lambda_)
  return off_policy_returns(r_t, discount_t, q_t, v_t, c_t)


def n_step_targets(r_t, discount_t, v_t, mask_t):
  """[T] -> [T-1] uncorrected n-step returns to the end of the sequence (n = T-1 at t = 0)."""
  return off_policy_returns(r_t, discount_t, v_t, v_t, mask_t.astype(v_t.dtype))
