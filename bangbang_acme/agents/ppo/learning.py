"""The PPO learner's state and one pure update, `sgd_step(state, batch)`: GAE on a batch of
trajectories (`agents.base.SequenceBatch`, each item T steps of one actor's episode), then
`num_epochs` passes of shuffled minibatches of the clipped surrogate, value and entropy losses,
the policy's part stopped early once a minibatch's approximate KL passes `kl_threshold`.
The behaviour log-probabilities the actors stored are the old policy's (each actor acts with
parameters at most `variable_update_period` steps old; the ratio corrects for the rest).
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from bangbang_acme.agents.ppo import losses
from bangbang_acme.agents.ppo.config import PPOConfig
from bangbang_acme.networks import Networks, update_normalizer


class TrainingState(NamedTuple):
  policy_params: dict
  critic_params: dict
  opt_state: optax.OptState
  key: jax.Array
  steps: jax.Array  # [] int32, learner steps (batches)


def make_optimizers(config: PPOConfig) -> optax.GradientTransformation:
  """One Adam over policy and value parameters, their joint gradient clipped to a norm."""
  return optax.chain(optax.clip_by_global_norm(config.max_gradient_norm),
                     optax.adam(config.learning_rate))


def init_training_state(networks: Networks, config: PPOConfig, optimizer, key) -> TrainingState:
  key, init_key = jax.random.split(key)
  policy_params, critic_params = networks.init(init_key)
  opt_state = optimizer.init({"policy": policy_params, "critic": critic_params})
  return TrainingState(policy_params, critic_params, opt_state, key, jnp.zeros((), jnp.int32))


def minibatch_loss(params, networks: Networks, config: PPOConfig, data: dict):
  """The PPO loss on a minibatch of flat transitions (`data` from `sgd_step`)."""
  policy = networks.policy.apply(params["policy"], data["observation"])
  mask = data["mask"]
  # Padding steps hold zero actions, which need not be atoms: their NaN log-prob stays out.
  log_prob = jnp.where(mask > 0, policy.log_prob(data["action"]), 0.0)
  advantage = data["advantage"]
  if config.normalize_advantages:
    mean = losses.masked_mean(advantage, mask)
    std = jnp.sqrt(losses.masked_mean(jnp.square(advantage - mean), mask))
    advantage = (advantage - mean) / (std + 1e-8)
  surrogate, clip_fraction, approx_kl = losses.clipped_surrogate(
      log_prob, data["log_prob"], advantage, mask, config.clip_epsilon)
  value = networks.critic.apply(params["critic"], data["observation"])
  value_loss = losses.value_loss(value, data["target"], mask, data["value"],
                                 config.value_clip_epsilon or None)
  entropy = losses.masked_mean(policy.entropy(), mask)
  loss = (surrogate + config.value_coefficient * value_loss
          - config.entropy_coefficient * entropy)
  return loss, {"loss/policy": surrogate, "loss/critic": value_loss, "policy/entropy": entropy,
                "policy/clip_fraction": clip_fraction, "policy/approx_kl": approx_kl}


def sgd_step(networks: Networks, config: PPOConfig, optimizer, state: TrainingState, batch):
  """One PPO iteration on a batch of B trajectories of T steps: (state, metrics)."""
  key, shuffle_key = jax.random.split(state.key)
  values = networks.critic.apply(state.critic_params, batch.observation)         # [B, T]
  advantages, targets = jax.vmap(
      lambda r, d, v, m: losses.gae(r, d, v, m, config.discount, config.gae_lambda))(
          batch.reward, batch.discount, values, batch.mask)                       # [B, T-1]
  flat = lambda x: x[:, :-1].reshape((-1,) + x.shape[2:])
  data = {"observation": flat(batch.observation), "action": flat(batch.action),
          "log_prob": flat(batch.log_prob), "mask": flat(batch.mask),
          "value": flat(values), "advantage": advantages.reshape(-1),
          "target": targets.reshape(-1)}
  data = jax.tree_util.tree_map(jax.lax.stop_gradient, data)
  n = data["mask"].shape[0]
  size = n // config.num_minibatches
  grad_fn = jax.value_and_grad(minibatch_loss, has_aux=True)

  def minibatch(carry, indices):
    params, opt_state, train_policy = carry
    (_, metrics), grads = grad_fn(params, networks, config,
                                  jax.tree_util.tree_map(lambda x: x[indices], data))
    if config.kl_threshold > 0:  # measured before this step: no step starts beyond it
      train_policy = train_policy & (metrics["policy/approx_kl"] <= config.kl_threshold)
    # A stopped policy has no gradient (the norm clip sees the critic's alone), takes no step
    # and keeps its optimiser moments; only Adam's shared step count moves on.
    grads["policy"] = jax.tree_util.tree_map(lambda g: g * train_policy, grads["policy"])
    updates, new_opt_state = optimizer.update(grads, opt_state)
    updates["policy"] = jax.tree_util.tree_map(lambda u: u * train_policy, updates["policy"])
    opt_state = _keep_policy_moments(new_opt_state, opt_state, train_policy)
    metrics["grad_norm"] = optax.global_norm(grads)
    metrics["policy/updated"] = train_policy.astype(jnp.float32)
    return (optax.apply_updates(params, updates), opt_state, train_policy), metrics

  def epoch(carry, key):
    order = jax.random.permutation(key, n).reshape(config.num_minibatches, size)
    return jax.lax.scan(minibatch, carry, order)

  params = {"policy": state.policy_params, "critic": state.critic_params}
  (params, opt_state, _), metrics = jax.lax.scan(
      epoch, (params, state.opt_state, jnp.ones((), bool)),
      jax.random.split(shuffle_key, config.num_epochs))
  updated = metrics["policy/updated"]                     # [epochs, minibatches]
  # The KL the policy ended with: the first minibatch measured after its last step.
  last_kl = metrics["policy/approx_kl"].reshape(-1)[
      jnp.minimum(jnp.sum(updated).astype(jnp.int32), updated.size - 1)]
  metrics = jax.tree_util.tree_map(jnp.mean, metrics)
  metrics["policy/final_approx_kl"] = last_kl
  metrics["q/mean"] = losses.masked_mean(data["value"], data["mask"])
  metrics["q/target_mean"] = losses.masked_mean(data["target"], data["mask"])
  # The observation normaliser (if the networks have one) takes in this batch's observations
  # after its epochs, as Tonic's: the next batch is collected, and trained, with the new one.
  policy_params, critic_params = update_normalizer(
      (params["policy"], params["critic"]), data["observation"], data["mask"])
  return TrainingState(policy_params, critic_params, opt_state, key, state.steps + 1), metrics


def _keep_policy_moments(new, old, train_policy):
  """`new` optimiser state, except that its entries under a "policy" key are `old`'s while the
  policy is stopped."""
  def select(path, a, b):
    if any(getattr(k, "key", None) == "policy" for k in path):
      return jnp.where(train_policy, a, b)
    return a
  return jax.tree_util.tree_map_with_path(select, new, old)


def make_learner(networks: Networks, config: PPOConfig, iterator, *, seed: int = 0,
                 logger=None, counter=None, log_seconds: float = 0.0):
  """A PPO `agents.learner.Learner` on `iterator` (as the runners make it)."""
  from bangbang_acme.agents import ppo as agent
  return agent.AGENT.make_learner(networks, config, iterator, seed=seed, logger=logger,
                                  counter=counter, log_seconds=log_seconds)
