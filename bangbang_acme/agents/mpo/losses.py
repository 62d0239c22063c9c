"""MPO policy improvement (Abdolmaleki et al. 2018) as pure functions: E-step and decoupled M-step.

Shape key: N action samples per state, B states, D action dimensions.

E-step: sample N actions per state from the target policy, score them with the target critic, and
form the non-parametric policy q(a|s) ∝ π_target(a|s) exp(Q(s, a)/η). On samples its weights are
softmax(Q/η) over N; the temperature η minimises the dual η·ε + η·mean_B(logsumexp_N(Q/η) − log N).
A discrete head with few joint actions can instead score all of them (`log_prior` = log π_target):
the same q and dual, computed exactly.

M-step: fit the online policy to those weighted samples (weighted log-likelihood) under KL
constraints KL(π_target || π_online) < ε_k, enforced by Lagrange multipliers α_k. For the Gaussian
the constraint is decoupled (mean and stddev each against their own ε); for the categorical heads
one KL over the atoms' probabilities with ε = 0.1 (the paper's bound for non-Gaussian parameters).
Each constraint can be per action dimension (α and the KL of shape [D]) or on the sum over D.

Duals are unconstrained raw parameters made positive by `positive` (softplus + floor).
"""
from __future__ import annotations

from typing import NamedTuple, Union

import jax
import jax.numpy as jnp

from bangbang_acme import shapes
from bangbang_acme.distributions import DiagonalGaussian, FactorisedCategorical

Distribution = Union[DiagonalGaussian, FactorisedCategorical]
# The dual of each part a head's KL is split into (`heads.PolicyHead.decoupled_parts`).
DUAL_OF_PART = {"mean": "alpha_mean", "stddev": "alpha_stddev", "categorical": "alpha"}

# Duals never go below this (their raw parameters are clipped at the matching value).
MIN_DUAL = 1e-8
MIN_RAW_DUAL = -18.0


def positive(raw):
  return jax.nn.softplus(raw) + MIN_DUAL


def raw_for(value):
  """The raw parameter whose `positive` is `value` (value > MIN_DUAL)."""
  value = jnp.asarray(value, jnp.float32) - MIN_DUAL
  return jnp.where(value > 20.0, value, jnp.log(jnp.expm1(value)))


def masked_mean(x, mask, axis=-1):
  """Mean of x over `axis` where mask is 1 (mask broadcasts against x)."""
  mask = jnp.broadcast_to(mask, x.shape)
  return jnp.sum(x * mask, axis=axis) / jnp.maximum(jnp.sum(mask, axis=axis), 1.0)


class EStep(NamedTuple):
  weights: jax.Array           # [N, B], no gradient
  temperature_loss: jax.Array  # []
  kl_nonparametric: jax.Array  # [] KL(q || π_target) on samples, ≈ ε at the dual's optimum


def e_step(q_values, temperature, epsilon, mask=None, log_prior=None) -> EStep:
  """q_values [N, B] (no gradient flows into them), temperature [] positive, mask [B] or None.

  log_prior [N, B] or None: None when the N actions are samples of π_target (each then stands
  for 1/N of its mass); log π_target(a|s) when they are all of a discrete policy's actions, so
  that the E-step is exact: weights ∝ π_target(a|s) exp(Q/η) and the dual
  η·ε + η·mean_B(log Σ_N π_target exp(Q/η)).
  """
  shapes.check("mpo.e_step", q_values=(q_values, "N B"), temperature=(temperature, ""),
               mask=(mask, "B"), log_prior=(log_prior, "N B"))
  mask = jnp.ones(q_values.shape[1:]) if mask is None else mask
  tempered = jax.lax.stop_gradient(q_values) / temperature
  if log_prior is None:
    num_samples = q_values.shape[0]
    logsumexp = jax.scipy.special.logsumexp(tempered, axis=0)                    # [B]
    loss = temperature * epsilon + temperature * (logsumexp - jnp.log(num_samples))
    weights = jax.lax.stop_gradient(jax.nn.softmax(tempered, axis=0))
    kl = jnp.sum(weights * jnp.log(num_samples * weights + 1e-30), axis=0)      # [B]
  else:
    log_prior = jax.lax.stop_gradient(log_prior)
    logsumexp = jax.scipy.special.logsumexp(tempered + log_prior, axis=0)        # [B]
    loss = temperature * epsilon + temperature * logsumexp
    weights = jax.lax.stop_gradient(jax.nn.softmax(tempered + log_prior, axis=0))
    # log(q/π_target) = Q/η − logsumexp: finite even where π_target or q is 0.
    kl = jnp.sum(weights * jax.lax.stop_gradient(tempered - logsumexp), axis=0)   # [B]
  return EStep(weights, masked_mean(loss, mask), masked_mean(kl, mask))


class Constraint(NamedTuple):
  """One KL-constrained part of the M-step: `fitted` is the online policy with the parameters
  that this constraint does not cover taken from the target."""
  name: str
  fitted: Distribution
  epsilon: float
  dual: str  # key in the dual parameters


def decoupled_constraints(head, online: Distribution, target: Distribution, *,
                          epsilon_mean: float, epsilon_stddev: float,
                          epsilon_categorical: float) -> list[Constraint]:
  """One constraint per part of the head's KL (`head.decoupled_parts`): the Gaussian's mean and
  stddev each against their own ε, a categorical head's probabilities against ε_categorical."""
  epsilons = {"mean": epsilon_mean, "stddev": epsilon_stddev, "categorical": epsilon_categorical}
  return [Constraint(name, fitted, epsilons[name], DUAL_OF_PART[name])
          for name, fitted in head.decoupled_parts(online, target)]


class MStep(NamedTuple):
  policy_loss: jax.Array  # [] weighted NLL + α·KL (α without gradient)
  dual_loss: jax.Array    # [] Σ α·(ε − KL) (KL without gradient)
  kl: dict                # name -> [D] or [] mean KL(target || fitted)
  nll: jax.Array          # [] weighted negative log-likelihood, summed over the constraints


def m_step(constraints: list[Constraint], target: Distribution, actions, weights, alphas: dict,
           *, per_dim: bool, mask=None) -> MStep:
  """actions [N, B, D] sampled from the target; weights [N, B] summing to one over N (or to the
  number of objectives, e.g. with the out-of-bounds penalty); alphas: name -> positive dual;
  mask [B] or None."""
  shapes.check("mpo.m_step", actions=(actions, "N B D"), weights=(weights, "N B"),
               mask=(mask, "B"))
  mask = jnp.ones(weights.shape[1:]) if mask is None else mask
  policy_loss = dual_loss = nll = 0.0
  kls = {}
  for c in constraints:
    log_prob = c.fitted.log_prob(actions)                                      # [N, B]
    part_nll = -masked_mean(jnp.sum(weights * log_prob, axis=0), mask)
    kl = target.kl_per_dim(c.fitted)                                           # [B, D]
    if per_dim:
      kl = masked_mean(kl, mask[:, None], axis=0)                              # [D]
    else:
      kl = masked_mean(jnp.sum(kl, axis=-1), mask)                             # []
    alpha = alphas[c.dual]
    policy_loss += part_nll + jnp.sum(jax.lax.stop_gradient(alpha) * kl)
    dual_loss += jnp.sum(alpha * (c.epsilon - jax.lax.stop_gradient(kl)))
    nll += part_nll
    kls[c.name] = kl
  return MStep(policy_loss, dual_loss, kls, nll)


def init_duals(head, num_dims: int, *, per_dim: bool, temperature: float, alpha_mean: float,
               alpha_stddev: float, alpha_categorical: float, action_penalty: bool = False,
               penalty_temperature: float = 10.0) -> dict:
  """Raw dual parameters: the temperature, one α per part of the head's KL (per dimension if
  `per_dim`), and for a head whose samples leave the bounds, the action penalty's temperature.
  The initial values are `MPOConfig`'s (`init_*`), given by its caller: no second default."""
  shape = (num_dims,) if per_dim else ()
  full = lambda v: jnp.full(shape, raw_for(v), jnp.float32)
  initial = {"alpha_mean": alpha_mean, "alpha_stddev": alpha_stddev, "alpha": alpha_categorical}
  duals = {"temperature": raw_for(temperature)}
  for part in head.part_names:
    duals[DUAL_OF_PART[part]] = full(initial[DUAL_OF_PART[part]])
  if action_penalty and head.unbounded:
    duals["penalty_temperature"] = raw_for(penalty_temperature)
  return duals


def clip_duals(raw: dict) -> dict:
  return jax.tree_util.tree_map(lambda x: jnp.maximum(x, MIN_RAW_DUAL), raw)
