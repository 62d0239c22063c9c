"""SAC's losses and temperature update against hand-computed values, the straight-through
gradient against its definition, the squashed Gaussian's density, and a learning check that
could fail: a one-step bandit per head kind."""
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bangbang_acme import heads
from bangbang_acme.agents import sac
from bangbang_acme.agents.sac import learning, losses
from bangbang_acme.agents.sac.config import SACConfig
from bangbang_acme.distributions import FactorisedCategorical, TanhGaussian
from bangbang_acme.experiment import load_config
from bangbang_acme.agents.base import SequenceBatch
from bangbang_acme.heads import PolicyHead


def test_losses_on_hand_computed_numbers():
  # y = r + γ d (min(Q1', Q2') + α H'): 1 + 0.9·1·(min(2, 3) + 0.5·0.4) = 2.98; d = 0: y = r.
  target = losses.soft_target(jnp.array([1.0, 1.0]), jnp.array([1.0, 0.0]), jnp.array([2.0, 5.]),
                              jnp.array([3.0, 4.0]), jnp.array([0.4, 0.4]), 0.5, 0.9)
  np.testing.assert_allclose(target, [2.98, 1.0], rtol=1e-6)
  # 0.5·((1-2)² + (3-2)²) = 1 and 0.5·((0-1)² + (0-1)²) = 1, the mask leaves out the third.
  loss = losses.critic_loss(jnp.array([1.0, 0.0, 9.0]), jnp.array([3.0, 0.0, 9.0]),
                            jnp.array([2.0, 1.0, 0.0]), jnp.array([1.0, 1.0, 0.0]))
  assert float(loss) == pytest.approx(1.0)
  # -min(Q1, Q2) - α H: -(1) - 0.5·2 = -2 and -(-1) - 0.5·0 = 1 -> mean -0.5.
  loss = losses.actor_loss(jnp.array([1.0, -1.0]), jnp.array([4.0, 2.0]), jnp.array([2.0, 0.0]),
                           0.5)
  assert float(loss) == pytest.approx(-0.5)
  # Temperature: d/d log α of log α·(H - target) is H - target, so α rises below the target.
  grad = jax.grad(losses.temperature_loss)(jnp.log(0.1), jnp.array([-3.0, -1.0]), -1.0)
  assert float(grad) == pytest.approx(-1.0)  # mean H = -2 < -1: descent increases log α
  assert losses.target_entropy(heads.parse("gaussian"), 6) == -6.0
  assert losses.target_entropy(heads.parse("bang_bang"), 6) == pytest.approx(0.5 * 6 * np.log(2))
  assert losses.target_entropy(heads.parse("bang_off_bang"), 2, categorical_fraction=0.2) == pytest.approx(
      0.2 * 2 * np.log(3))


def test_straight_through_value_is_the_sample_and_gradient_its_definition():
  logits = jnp.array([[[0.3, -0.2], [1.0, 0.5]], [[-0.7, 0.1], [0.0, 2.0]]])  # [B=2, D=2, K=2]
  atoms = jnp.array([[-1.0, 1.0], [-2.0, 2.0]])
  key = jax.random.PRNGKey(4)
  head = heads.parse("bang_bang")
  st = lambda l: head.reparameterised_sample(FactorisedCategorical(l, atoms), key)
  sample = st(logits)
  index = jax.random.categorical(key, logits, axis=-1)
  np.testing.assert_array_equal(sample.action, jnp.take_along_axis(
      jnp.broadcast_to(atoms, logits.shape), index[..., None], -1)[..., 0])
  probs = jax.nn.softmax(logits, -1)
  np.testing.assert_allclose(sample.entropy, -jnp.sum(probs * jnp.log(probs), (-2, -1)),
                             rtol=1e-6)
  # The definition: d action_d / d probs_dk = atom_dk (the one-hot's gradient is the identity).
  weights = jnp.array([[0.5, -1.5], [2.0, 1.0]])
  f = lambda l: jnp.sum(weights * st(l).action)
  by_definition = jax.grad(lambda l: jnp.sum(weights * jnp.sum(jax.nn.softmax(l, -1) * atoms,
                                                                 -1)))(logits)
  np.testing.assert_allclose(jax.grad(f)(logits), by_definition, rtol=1e-6, atol=1e-7)


def test_squashed_gaussian_log_density_is_the_change_of_variables():
  mean, log_std = jnp.array([[0.3, -1.2]]), jnp.array([[-0.5, 0.2]])
  key = jax.random.PRNGKey(2)
  minimum, maximum = jnp.array([-1.0, 0.0]), jnp.array([1.0, 4.0])
  squashed = TanhGaussian(mean, jnp.exp(log_std), minimum, maximum)
  sample = heads.parse("gaussian").reparameterised_sample(squashed, key)
  u = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
  scale, shift = (maximum - minimum) / 2, (maximum + minimum) / 2
  np.testing.assert_allclose(sample.action, scale * jnp.tanh(u) + shift, rtol=1e-6)
  log_normal = jax.scipy.stats.norm.logpdf(u, mean, jnp.exp(log_std))
  log_prob = jnp.sum(log_normal - jnp.log(scale * (1 - jnp.tanh(u) ** 2)))
  np.testing.assert_allclose(-sample.entropy, log_prob, rtol=1e-5)
  assert bool(jnp.all((sample.action >= minimum) & (sample.action <= maximum)))
  # log_prob of the action inverts the squashing: the same density.
  np.testing.assert_allclose(squashed.log_prob(sample.action), log_prob, rtol=1e-4)
  np.testing.assert_allclose(squashed.mode(), scale * jnp.tanh(mean) + shift, rtol=1e-6)


def _bandit_batch(head, reward_fn, key, batch_size=64, obs_size=3, dims=2):
  """One-step episodes at one state: T = 2 (the transition, then the adder's dummy step)."""
  if head.kind == "gaussian":
    action = jax.random.uniform(key, (batch_size, dims), minval=-1, maxval=1)
  else:
    atoms = jnp.linspace(-1, 1, head.num_atoms)
    action = atoms[jax.random.randint(key, (batch_size, dims), 0, head.num_atoms)]
  zeros = jnp.zeros((batch_size, 2))
  return SequenceBatch(
      observation=jnp.ones((batch_size, 2, obs_size)),
      action=jnp.stack([action, jnp.zeros_like(action)], 1),
      reward=zeros.at[:, 0].set(reward_fn(action)), discount=zeros,
      log_prob=zeros, mask=zeros.at[:, 0].set(1.0))


@pytest.mark.slow  # ~15 s for both; make test-all runs it
@pytest.mark.parametrize("head_name, best", [("gaussian", [0.5, -0.3]), ("bang_bang", [1., -1.])])
def test_sac_learns_a_one_step_bandit(head_name, best):
  """Gaussian: reward -Σ(a - a*)² peaks inside the bounds at a* = (0.5, -0.3); bang-bang:
  reward a·(1, -1) is best at the atoms (1, -1). The greedy action must get there."""
  head = PolicyHead.parse(head_name)
  best = jnp.asarray(best)
  if head.kind == "gaussian":
    reward_fn = lambda a: -jnp.sum((a - best) ** 2, -1)
  else:
    reward_fn = lambda a: jnp.sum(a * best, -1)
  networks = sac.AGENT.make_networks(
      load_config(None, ["network.policy_layer_sizes=[32,32]", "network.critic_layer_sizes=[32,32]"],
                  agent="sac", policy=head_name), -np.ones(2), np.ones(2), 3)
  config = SACConfig(policy_learning_rate=1e-3, critic_learning_rate=1e-3,
                              temperature_learning_rate=1e-3, init_temperature=0.05)
  optimizers = learning.make_optimizers(config)
  state = learning.init_training_state(networks, config, optimizers, jax.random.PRNGKey(0))
  step = jax.jit(functools.partial(learning.sgd_step, networks, config, optimizers))
  key = jax.random.PRNGKey(1)
  for _ in range(1200):
    key, batch_key = jax.random.split(key)
    state, metrics = step(state, _bandit_batch(head, reward_fn, batch_key))
  out = networks.policy.apply(state.policy_params, jnp.ones((1, 3)))
  greedy = out.mode()[0]
  assert np.all(np.isfinite(jax.tree_util.tree_leaves(metrics)))
  np.testing.assert_allclose(greedy, best, atol=0.15)
  if head.kind != "gaussian":  # and it is sure of it, not a near-uniform policy's argmax
    probs = jax.nn.softmax(out.logits[0], -1)
    assert float(jnp.min(jnp.max(probs, -1))) > 0.8, probs
