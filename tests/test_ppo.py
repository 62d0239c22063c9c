"""PPO's GAE and losses against hand-computed values."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bangbang_acme.agents.ppo import losses


def test_gae_by_hand():
  # γ = 0.9, λ = 0.5; V = (1, 2, 3, 4); r = (1, 0, 2) then the last step only bootstraps.
  # δ_2 = 2 + 0.9·4 − 3 = 2.6; δ_1 = 0 + 0.9·3 − 2 = 0.7; δ_0 = 1 + 0.9·2 − 1 = 1.8
  # A_2 = 2.6; A_1 = 0.7 + 0.45·2.6 = 1.87; A_0 = 1.8 + 0.45·1.87 = 2.6415
  value = jnp.array([1.0, 2.0, 3.0, 4.0])
  reward = jnp.array([1.0, 0.0, 2.0, 0.0])
  ones = jnp.ones(4)
  advantages, targets = losses.gae(reward, ones, value, ones, 0.9, 0.5)
  np.testing.assert_allclose(advantages, [2.6415, 1.87, 2.6], rtol=1e-6)
  np.testing.assert_allclose(targets, [3.6415, 3.87, 5.6], rtol=1e-6)
  # λ = 1 and γ = 1: the Monte-Carlo return to the end plus the bootstrap, minus V.
  advantages, _ = losses.gae(reward, ones, value, ones, 1.0, 1.0)
  np.testing.assert_allclose(advantages, [1 + 0 + 2 + 4 - 1, 0 + 2 + 4 - 2, 2 + 4 - 3], rtol=1e-6)


def test_gae_stops_at_the_end_of_an_episode_and_at_padding():
  # The episode ends after step 1 (d_1 = 0); step 2 is the adder's dummy step (m = 0), step 3
  # padding. A_1 = r_1 − V_1 (no bootstrap), A_0 = δ_0 + γλ A_1, nothing from steps 2 and 3.
  value = jnp.array([1.0, 2.0, 30.0, 40.0])
  reward = jnp.array([1.0, 5.0, 0.0, 0.0])
  discount = jnp.array([1.0, 0.0, 0.0, 0.0])
  mask = jnp.array([1.0, 1.0, 0.0, 0.0])
  advantages, _ = losses.gae(reward, discount, value, mask, 0.9, 0.5)
  a1 = 5.0 - 2.0
  np.testing.assert_allclose(advantages, [1 + 0.9 * 2 - 1 + 0.45 * a1, a1, 0.0], rtol=1e-6)


def test_clipped_surrogate_by_hand():
  # ρ = (2, 0.5, 1.1), A = (1, 1, −1), ε = 0.2:
  #   min(2·1, 1.2·1) = 1.2; min(0.5, 0.8) = 0.5; min(−1.1, −1.1) = −1.1 → loss −(0.6)/3 = −0.2
  old = jnp.zeros(3)
  new = jnp.log(jnp.array([2.0, 0.5, 1.1]))
  loss, clip_fraction, kl = losses.clipped_surrogate(new, old, jnp.array([1.0, 1.0, -1.0]),
                                                     jnp.ones(3), 0.2)
  assert float(loss) == pytest.approx(-(1.2 + 0.5 - 1.1) / 3, rel=1e-6)
  assert float(clip_fraction) == pytest.approx(2 / 3)
  expected_kl = np.mean([(r - 1) - np.log(r) for r in (2.0, 0.5, 1.1)])
  assert float(kl) == pytest.approx(expected_kl, rel=1e-5)
  # The clipped side carries no gradient: d loss / d log π is 0 for the first step
  # (ρ A clipped above) and −ρ A / 3 for the others.
  grad = jax.grad(lambda lp: losses.clipped_surrogate(lp, old, jnp.array([1.0, 1.0, -1.0]),
                                                      jnp.ones(3), 0.2)[0])(new)
  np.testing.assert_allclose(grad, [0.0, -0.5 / 3, 1.1 / 3], rtol=1e-5)
  # Masked steps count for nothing.
  masked, _, _ = losses.clipped_surrogate(new, old, jnp.array([1.0, 1.0, -1.0]),
                                          jnp.array([1.0, 0.0, 0.0]), 0.2)
  assert float(masked) == pytest.approx(-1.2)


def test_value_loss_by_hand():
  value, target = jnp.array([1.0, 3.0]), jnp.array([2.0, 0.0])
  assert float(losses.value_loss(value, target, jnp.ones(2))) == pytest.approx(0.5 * (1 + 9) / 2)
  # Clipped around old values (0.5, 2.5) with ε = 0.2: V_clip = (0.7, 2.7), losses
  # max(1, 1.69) = 1.69 and max(9, 7.29) = 9.
  clipped = losses.value_loss(value, target, jnp.ones(2), jnp.array([0.5, 2.5]), 0.2)
  assert float(clipped) == pytest.approx(0.5 * (1.69 + 9) / 2, rel=1e-6)


def _on_policy_batch(networks, params, reward_fn, key, batch_size=64, obs_size=3):
  """One-step episodes at one state, actions from the current policy (T = 2: the transition,
  then the adder's dummy step), with their behaviour log-probabilities."""
  from bangbang_acme.agents.base import SequenceBatch
  obs = jnp.ones((batch_size, obs_size))
  policy = networks.policy.apply(params, obs)
  action = policy.sample(key)
  zeros = jnp.zeros((batch_size, 2))
  return SequenceBatch(
      observation=jnp.stack([obs, obs], 1), action=jnp.stack([action, jnp.zeros_like(action)], 1),
      reward=zeros.at[:, 0].set(reward_fn(jnp.clip(action, -1, 1))), discount=zeros,
      log_prob=zeros.at[:, 0].set(policy.log_prob(action)), mask=zeros.at[:, 0].set(1.0))


@pytest.mark.slow  # ~20 s for both; make test-all runs it
@pytest.mark.parametrize("head_name, best", [("gaussian", [0.5, -0.3]), ("bang_bang", [1., -1.])])
def test_ppo_learns_a_one_step_bandit(head_name, best):
  """Gaussian: reward -Σ(a - a*)² peaks inside the bounds; bang-bang: a·(1, -1) is best at the
  atoms (1, -1). Batches come from the current policy (on-policy); the greedy action must get
  to a*, and a categorical policy must be sure of it."""
  import functools
  from bangbang_acme.agents import ppo
  from bangbang_acme.agents.ppo import learning
  from bangbang_acme.agents.ppo.config import PPOConfig
  from bangbang_acme.experiment import load_config
  best = jnp.asarray(best)
  if head_name == "gaussian":
    reward_fn = lambda a: -jnp.sum((a - best) ** 2, -1)
  else:
    reward_fn = lambda a: jnp.sum(a * best, -1)
  networks = ppo.AGENT.make_networks(
      load_config(None, ["network.policy_layer_sizes=[32,32]",
                         "network.critic_layer_sizes=[32,32]"], agent="ppo", policy=head_name),
      -np.ones(2), np.ones(2), 3)
  config = PPOConfig(sequence_length=2, batch_size=64, num_minibatches=4, num_epochs=4,
                     learning_rate=3e-3)
  optimizer = learning.make_optimizers(config)
  state = learning.init_training_state(networks, config, optimizer, jax.random.PRNGKey(0))
  step = jax.jit(functools.partial(learning.sgd_step, networks, config, optimizer))
  key = jax.random.PRNGKey(1)
  for _ in range(150):
    key, batch_key = jax.random.split(key)
    state, metrics = step(state, _on_policy_batch(networks, state.policy_params, reward_fn,
                                                  batch_key))
  policy = networks.policy.apply(state.policy_params, jnp.ones((1, 3)))
  assert np.all(np.isfinite(jax.tree_util.tree_leaves(metrics)))
  np.testing.assert_allclose(policy.mode()[0], best, atol=0.15)
  if head_name != "gaussian":
    assert float(jnp.min(jnp.max(policy.probs()[0], -1))) > 0.8


def test_the_ppo_learner_publishes_the_policy_of_the_step_just_taken():
  """On-policy: the actors' next batch must come from the current policy. (Off-policy agents
  publish the step before's, which never waits: tests/test_learner.py.)"""
  import itertools
  from bangbang_acme.agents import ppo
  from bangbang_acme.agents.ppo.config import PPOConfig
  from bangbang_acme.experiment import load_config
  networks = ppo.AGENT.make_networks(
      load_config(None, ["network.policy_layer_sizes=[16]", "network.critic_layer_sizes=[16]"],
                  agent="ppo", policy="bang_bang"), -np.ones(2), np.ones(2), 3)
  config = PPOConfig(sequence_length=2, batch_size=8, num_minibatches=2, num_epochs=2)
  state = ppo.AGENT.init_state(networks, config, jax.random.PRNGKey(0))
  batch = _on_policy_batch(networks, state.policy_params, lambda a: jnp.sum(a, -1),
                           jax.random.PRNGKey(1), batch_size=8)
  learner = ppo.AGENT.make_learner(networks, config, itertools.repeat(batch))
  for _ in range(2):
    learner.step()
    policy, = learner.get_variables(["policy"])
    latest = jax.device_get(learner.state.policy_params)
    for a, b in zip(jax.tree_util.tree_leaves(policy), jax.tree_util.tree_leaves(latest)):
      np.testing.assert_array_equal(a, b)
  assert int(learner.state.steps) == 2


def test_kl_early_stopping_freezes_the_policy_and_not_the_value_function():
  """With a KL threshold that the first step passes, the policy takes exactly that one step on
  the batch, its Adam moments stay as that step left them, and the value function trains
  through every epoch exactly as with no early stopping (no gradient-norm clip couples them)."""
  import functools
  from bangbang_acme.agents import ppo
  from bangbang_acme.agents.ppo import learning
  from bangbang_acme.agents.ppo.config import PPOConfig
  from bangbang_acme.experiment import load_config
  networks = ppo.AGENT.make_networks(
      load_config(None, ["network.policy_layer_sizes=[16]", "network.critic_layer_sizes=[16]"],
                  agent="ppo", policy="gaussian"), -np.ones(2), np.ones(2), 3)

  def run(kl_threshold, num_epochs=3):
    config = PPOConfig(sequence_length=2, batch_size=16, num_minibatches=2,
                       num_epochs=num_epochs, learning_rate=1e-2, max_gradient_norm=1e9,
                       kl_threshold=kl_threshold)
    optimizer = learning.make_optimizers(config)
    state = learning.init_training_state(networks, config, optimizer, jax.random.PRNGKey(0))
    batch = _on_policy_batch(networks, state.policy_params, lambda a: jnp.sum(a, -1),
                             jax.random.PRNGKey(1), batch_size=16)
    step = functools.partial(learning.sgd_step, networks, config, optimizer)
    return state, batch, step(state, batch)

  initial, _, (stopped, metrics) = run(1e-7)
  _, _, (free, free_metrics) = run(0.0)
  assert float(metrics["policy/updated"]) == pytest.approx(1 / 6)
  assert float(free_metrics["policy/updated"]) == 1.0
  leaves = jax.tree_util.tree_leaves
  for a, b in zip(leaves(stopped.critic_params), leaves(free.critic_params)):
    np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)
  # The policy moved, and less far than without early stopping.
  assert any(np.any(a != b) for a, b in zip(leaves(stopped.policy_params),
                                            leaves(initial.policy_params)))
  assert any(np.any(a != b) for a, b in zip(leaves(stopped.policy_params),
                                            leaves(free.policy_params)))
  adam_stopped = stopped.opt_state[1][0]
  adam_initial = initial.opt_state[1][0]
  # Moments after exactly one policy step: mu = (1 - b1) g, nu = (1 - b2) g^2, so mu^2 / nu
  # is (1 - b1)^2 / (1 - b2) = 10 wherever g != 0.
  for mu, nu, mu0 in zip(leaves(adam_stopped.mu["policy"]), leaves(adam_stopped.nu["policy"]),
                         leaves(adam_initial.mu["policy"])):
    assert np.all(mu0 == 0)
    nonzero = np.abs(np.asarray(nu)) > 1e-20
    np.testing.assert_allclose(np.asarray(mu)[nonzero] ** 2 / np.asarray(nu)[nonzero], 10.0,
                               rtol=1e-3)
  with pytest.raises(ValueError, match="kl_threshold"):
    PPOConfig(kl_threshold=-1.0)


def test_the_observation_normaliser_takes_in_each_batch_after_its_epochs():
  """With `ppo.normalize_observations`, the policy's and the value function's statistics after
  two batches are the mean and mean square of every real (unpadded) observation of both,
  each counted once; a batch trains with the statistics it was collected under (the loss of
  the first epoch is as without a normaliser, which starts as the identity); no gradient
  reaches them (their Adam moments stay 0)."""
  import functools
  from bangbang_acme.agents import ppo
  from bangbang_acme.agents.base import SequenceBatch
  from bangbang_acme.agents.ppo import learning
  from bangbang_acme.agents.ppo.config import PPOConfig
  from bangbang_acme.experiment import load_config
  from bangbang_acme.networks import NORMALIZER, normalizer_std

  def make(normalize):
    return ppo.AGENT.make_networks(
        load_config(None, ["network.policy_layer_sizes=[16]", "network.critic_layer_sizes=[16]",
                           f"ppo.normalize_observations={str(normalize).lower()}"],
                    agent="ppo", policy="gaussian"), -np.ones(2), np.ones(2), 3)

  rng = np.random.default_rng(0)
  def batch(mask):  # 4 items of 3 transitions and the bootstrap step; mask [4, 4]
    mask = jnp.asarray(mask, jnp.float32)
    obs = jnp.asarray(rng.normal([5.0, -2.0, 0.0], [3.0, 0.5, 1.0], (4, 4, 3)), jnp.float32)
    return SequenceBatch(observation=obs, action=jnp.asarray(rng.uniform(-1, 1, (4, 4, 2))),
                         reward=jnp.ones((4, 4)), discount=jnp.ones((4, 4)) * mask,
                         log_prob=jnp.zeros((4, 4)), mask=mask)
  first = batch(np.ones((4, 4)))
  second = batch([[1, 1, 1, 1], [1, 1, 0, 0], [1, 0, 0, 0], [1, 1, 1, 1]])
  config = PPOConfig(sequence_length=4, batch_size=4, num_minibatches=2, num_epochs=2)
  results = {}
  for normalize in (False, True):
    networks = make(normalize)
    optimizer = learning.make_optimizers(config)
    state = learning.init_training_state(networks, config, optimizer, jax.random.PRNGKey(0))
    step = jax.jit(functools.partial(learning.sgd_step, networks, config, optimizer))
    state, metrics = step(state, first)
    results[normalize] = metrics
    state, _ = step(state, second)
  np.testing.assert_allclose(results[True]["loss/critic"], results[False]["loss/critic"],
                             rtol=1e-5)
  # The observations trained on: each item's first T-1 steps where the mask is 1.
  seen = np.concatenate([np.asarray(b.observation[:, :-1])[np.asarray(b.mask[:, :-1]) > 0]
                         for b in (first, second)])
  assert len(seen) == 12 + 3 + 2 + 1 + 3
  for params in (state.policy_params, state.critic_params):
    stats = jax.device_get(params[NORMALIZER])
    assert float(stats["count"]) == len(seen)
    np.testing.assert_allclose(stats["mean"], seen.mean(0), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(stats["mean_square"], np.square(seen).mean(0), rtol=1e-5)
    np.testing.assert_allclose(normalizer_std(stats["mean"], stats["mean_square"]),
                               seen.std(0), rtol=1e-3)
  adam = state.opt_state[1][0]
  for moments in (adam.mu, adam.nu):
    for part in ("policy", "critic"):
      assert all(np.all(np.asarray(x) == 0)
                 for x in jax.tree_util.tree_leaves(moments[part][NORMALIZER]))
