"""The learner on fixed batches: finite losses, moving parameters, duals that move the right way,
skipped non-finite steps, periodic target updates, and bit-identical save/restore."""
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bangbang_acme.agents.mpo import learning, losses as mpo
from bangbang_acme.agents.mpo.config import MPOConfig
from bangbang_acme.heads import PolicyHead
from bangbang_acme.networks import make_networks

HEADS = ["gaussian", "bang_bang", "bang_off_bang", "categorical:5"]
B, T, O, D = 8, 4, 3, 2


def make(head, **config):
  networks = make_networks(-np.ones(D), np.ones(D), O, PolicyHead.parse(head),
                           policy_layer_sizes=(32, 32), critic_layer_sizes=(32, 32))
  config = {"batch_size": B, "sequence_length": T, "num_samples": 8, "num_bootstrap_samples": 8,
            **config}
  return networks, MPOConfig(**config)


def fixed_batch(head, seed=0):
  rng = np.random.default_rng(seed)
  if head == "gaussian":
    action = rng.uniform(-1, 1, (B, T, D))
  else:
    k = PolicyHead.parse(head).num_atoms
    action = rng.choice(np.linspace(-1, 1, k), (B, T, D))
  mask = np.ones((B, T))
  mask[0, -1] = 0.0  # one dummy step at an episode end
  return learning.SequenceBatch(
      observation=rng.normal(size=(B, T, O)).astype(np.float32),
      action=action.astype(np.float32),
      reward=rng.normal(size=(B, T)).astype(np.float32),
      discount=np.ones((B, T), np.float32),
      log_prob=np.full((B, T), -1.0, np.float32),
      mask=mask.astype(np.float32))


def tree_equal(a, b):
  return all(np.array_equal(x, y) for x, y in
             zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)))


@pytest.mark.parametrize("head", HEADS)
def test_losses_finite_and_parameters_change(head):
  networks, config = make(head)
  learner = learning.make_learner(networks, config, itertools.repeat(fixed_batch(head)))
  before = learner.save()
  for _ in range(3):
    metrics = learner.step()
  for name in ("loss/critic", "loss/policy", "dual/temperature", "q/mean", "policy/entropy",
               "policy/saturation"):
    assert np.isfinite(metrics[name]), name
  assert metrics["learner/skipped_steps"] == 0
  after = learner.save()
  assert not tree_equal(before.policy_params, after.policy_params)
  assert not tree_equal(before.critic_params, after.critic_params)
  assert not tree_equal(before.dual_params, after.dual_params)
  kl_names = ["kl/mean", "kl/stddev"] if head == "gaussian" else ["kl/categorical"]
  assert all(name in metrics for name in kl_names)
  if head == "bang_bang":
    assert metrics["policy/saturation"] == pytest.approx(1.0)


@pytest.mark.parametrize("head", ["gaussian", "bang_bang"])
def test_duals_move_towards_their_constraints(head):
  networks, config = make(head)
  optimizers = learning.make_optimizers(config)
  state = learning.init_training_state(networks, config, optimizers, jax.random.PRNGKey(0))
  step = jax.jit(lambda s, b: learning.sgd_step(networks, config, optimizers, s, b))
  batch = fixed_batch(head)
  names = ["alpha_mean", "alpha_stddev"] if head == "gaussian" else ["alpha"]

  # Online == target: every KL is 0 < ε, and a hot temperature gives uniform weights (KL ~ 0):
  # all duals decrease.
  new, _ = step(state, batch)
  for name in ["temperature"] + names:
    assert np.all(new.dual_params[name] < state.dual_params[name]), name

  # A cold temperature (weights near one-hot, KL > ε) increases.
  cold = state._replace(dual_params=dict(state.dual_params, temperature=mpo.raw_for(1e-4)))
  new, metrics = step(cold, batch)
  assert metrics["kl/nonparametric"] > config.epsilon
  assert float(new.dual_params["temperature"]) > float(cold.dual_params["temperature"])

  # A target far from the online policy (KL > ε): the α increase.
  noisy = jax.tree_util.tree_map(
      lambda x: x + 3.0 * jax.random.normal(jax.random.PRNGKey(1), x.shape), state.policy_params)
  far = state._replace(target_policy_params=noisy)
  new, metrics = step(far, batch)
  for name in names:
    kl = metrics[f"kl/{name.replace('alpha_', '') if head == 'gaussian' else 'categorical'}"]
    epsilon = {"alpha_mean": config.epsilon_mean, "alpha_stddev": config.epsilon_stddev,
               "alpha": config.epsilon_categorical}[name]
    assert kl > epsilon, name
    assert np.all(new.dual_params[name] > far.dual_params[name]), name


def test_non_finite_batch_is_skipped_and_parameters_stay_finite():
  networks, config = make("gaussian")
  good = fixed_batch("gaussian")
  bad = good._replace(reward=good.reward.copy())
  bad.reward[0, 0] = np.nan
  learner = learning.make_learner(networks, config, iter([good, bad, good]))
  learner.step()
  before = learner.save()
  metrics = learner.step()
  after = learner.save()
  assert metrics["learner/skipped_steps"] == 1
  assert tree_equal(before.policy_params, after.policy_params)
  assert tree_equal(before.critic_params, after.critic_params)
  assert int(after.steps) == int(before.steps) + 1
  metrics = learner.step()
  assert metrics["learner/skipped_steps"] == 1
  assert all(np.all(np.isfinite(x)) for x in jax.tree_util.tree_leaves(learner.save()))


def test_non_atom_action_for_a_categorical_head_is_skipped():
  networks, config = make("bang_bang")
  batch = fixed_batch("bang_bang")
  batch.action[0, 1, 0] = 0.3  # not an atom of {-1, 1}
  learner = learning.make_learner(networks, config, itertools.repeat(batch))
  assert learner.step()["learner/skipped_steps"] == 1


def test_target_networks_update_every_period():
  networks, config = make("bang_bang", target_update_period=3)
  learner = learning.make_learner(networks, config, itertools.repeat(fixed_batch("bang_bang")))
  initial = learner.save().policy_params
  for _ in range(2):
    learner.step()
  assert tree_equal(learner.save().target_policy_params, initial)
  learner.step()
  state = learner.save()
  assert tree_equal(state.target_policy_params, state.policy_params)
  assert tree_equal(state.target_critic_params, state.critic_params)


def test_save_restore_is_bit_identical_and_continues_identically():
  networks, config = make("gaussian")
  batch = fixed_batch("gaussian")
  a = learning.make_learner(networks, config, itertools.repeat(batch), seed=1)
  for _ in range(4):
    a.step()
  saved = jax.device_get(a.save())
  b = learning.make_learner(networks, config, itertools.repeat(batch), seed=2)
  b.restore(saved)
  assert tree_equal(b.save(), saved)  # parameters, targets, duals, optimiser states, key, steps
  a.step()
  b.step()
  assert tree_equal(a.save(), b.save())


def test_fused_scan_steps_match_single_steps():
  networks, config = make("bang_bang")
  fused_config = MPOConfig(**{**config.__dict__, "steps_per_update": 3})
  batch = fixed_batch("bang_bang")
  single = learning.make_learner(networks, config, itertools.repeat(batch))
  stacked = jax.tree_util.tree_map(lambda x: np.stack([x] * 3), batch)
  fused = learning.make_learner(networks, fused_config, itertools.repeat(stacked))
  for _ in range(3):
    single.step()
  fused.step()
  for x, y in zip(jax.tree_util.tree_leaves(single.save()), jax.tree_util.tree_leaves(fused.save())):
    np.testing.assert_allclose(x, y, rtol=2e-5, atol=1e-6)
  assert int(fused.save().steps) == 3


def test_get_variables():
  networks, config = make("bang_bang")
  learner = learning.make_learner(networks, config, iter([]))
  policy, = learner.get_variables(["policy"])
  assert tree_equal(policy, learner.save().policy_params)
  with pytest.raises(KeyError, match="unknown variables"):
    learner.get_variables(["value"])


class Counter:
  def __init__(self):
    self.counts = {}

  def increment(self, **counts):
    for k, v in counts.items():
      self.counts[k] = self.counts.get(k, 0) + v
    return dict(self.counts)


class Rows:
  def __init__(self):
    self.rows = []

  def write(self, row):
    self.rows.append(row)


def test_time_filtered_logs_and_counts_lose_no_step():
  networks, config = make("bang_bang")
  counter, logger = Counter(), Rows()
  learner = learning.make_learner(networks, config, itertools.repeat(fixed_batch("bang_bang")),
                             logger=logger, counter=counter, log_seconds=3600.0)
  assert learner.step() is not None  # the first step always logs
  assert all(learner.step() is None for _ in range(4))  # within the filter: no row, no count
  assert [r["learner_steps"] for r in logger.rows] == [1] and counter.counts["learner_steps"] == 1
  metrics = learner.flush()
  assert metrics["learner_steps"] == 5 and counter.counts["learner_steps"] == 5
  assert logger.rows[-1]["learner/sgd_steps_per_second"] > 0
  assert learner.flush() is None  # nothing new to count


def test_published_policy_is_the_previous_steps_host_copy():
  networks, config = make("gaussian")
  learner = learning.make_learner(networks, config, itertools.repeat(fixed_batch("gaussian")))
  learner.step()
  before = jax.device_get(learner.save().policy_params)
  learner.step()
  policy, = learner.get_variables(["policy"])
  assert all(isinstance(x, np.ndarray) for x in jax.tree_util.tree_leaves(policy))
  assert tree_equal(policy, before)  # one step stale: copying it never waits for the device
  assert not tree_equal(policy, learner.save().policy_params)


@pytest.mark.parametrize("clip", [False, True])
def test_critic_clips_actions_to_the_bounds_only_when_asked(clip):
  networks = make_networks(-np.ones(2), np.ones(2), 3, PolicyHead.parse("gaussian"), (8,), (8,),
                           clip_critic_actions=clip)
  _, params = networks.init(jax.random.PRNGKey(0))
  obs = jnp.ones((3, 3))
  inside = jnp.array([[1.0, -1.0], [0.3, 1.0], [-0.5, 0.2]])
  outside = jnp.array([[3.0, -1.7], [0.3, 1.2], [-0.5, 0.2]])  # the first two rows clip to inside
  q_in = networks.critic.apply(params, obs, inside)
  q_out = networks.critic.apply(params, obs, outside)
  np.testing.assert_allclose(q_in[2], q_out[2])
  if clip:
    np.testing.assert_allclose(q_in, q_out)
  else:
    assert np.all(np.abs(q_in[:2] - q_out[:2]) > 1e-6)


@pytest.mark.parametrize("head,num_dims,num_samples,joint", [
    ("bang_bang", 2, 8, 4), ("bang_bang", 3, 8, 8), ("bang_bang", 4, 8, None),
    ("bang_off_bang", 2, 8, None), ("bang_off_bang", 2, 9, 9), ("categorical:5", 1, 20, 5),
    ("gaussian", 1, 20, None)])
def test_all_joint_actions_are_scored_only_when_there_are_few(head, num_dims, num_samples, joint):
  networks = make_networks(-np.ones(num_dims), np.ones(num_dims), O, PolicyHead.parse(head),
                           policy_layer_sizes=(8,), critic_layer_sizes=(8,))
  config = MPOConfig(num_samples=num_samples, num_bootstrap_samples=num_samples)
  indices = learning.joint_atom_indices(networks, config)
  if joint is None:
    assert indices is None
    return
  k = PolicyHead.parse(head).num_atoms
  assert indices.shape == (joint, num_dims) and len({tuple(r) for r in indices}) == joint
  assert indices.min() == 0 and indices.max() == k - 1
  off = MPOConfig(num_samples=num_samples, num_bootstrap_samples=num_samples,
                  enumerate_actions=False)
  assert learning.joint_atom_indices(networks, off) is None


def test_all_joint_actions_carry_the_target_policys_probabilities():
  networks, config = make("bang_off_bang", num_samples=9, num_bootstrap_samples=9)
  params, _ = networks.init(jax.random.PRNGKey(0))
  obs = jax.random.normal(jax.random.PRNGKey(1), (5, O)) * 3.0
  policy = networks.policy.apply(params, obs)
  indices = learning.joint_atom_indices(networks, config)
  actions, log_prior = learning._all_actions(policy, indices, 5)
  assert actions.shape == (9, 5, D) and log_prior.shape == (9, 5)
  probs = np.asarray(policy.probs())                                 # [S, D, K]
  for j, (i0, i1) in enumerate(indices):
    np.testing.assert_allclose(actions[j, 0], networks.atoms[[0, 1], [i0, i1]])
    np.testing.assert_allclose(np.exp(log_prior[j]), probs[:, 0, i0] * probs[:, 1, i1],
                               rtol=1e-5)
  np.testing.assert_allclose(np.exp(log_prior).sum(0), 1.0, rtol=1e-5)
  np.testing.assert_allclose(log_prior, policy.log_prob(actions), rtol=1e-5)


def test_scoring_all_joint_actions_agrees_with_many_samples():
  # One SGD step from the same state and batch: the exact E-step and bootstrap value (4 joint
  # actions of bang-bang in 2 dimensions) against 4000 samples of the target policy.
  batch = fixed_batch("bang_bang")
  metrics = {}
  for exact in (True, False):
    networks, config = make("bang_bang", num_samples=4000, num_bootstrap_samples=4000,
                            enumerate_actions=exact)
    assert (learning.joint_atom_indices(networks, config) is not None) == exact
    optimizers = learning.make_optimizers(config)
    state = learning.init_training_state(networks, config, optimizers, jax.random.PRNGKey(0))
    # A target policy far from uniform (p(+1) = 0.12 and 0.88 in the two dimensions), a critic
    # whose values differ between actions, and a temperature that makes the E-step's weights
    # far from the target policy's.
    policy = dict(state.target_policy_params)
    policy["logits"] = dict(policy["logits"], w=0.0 * policy["logits"]["w"],
                            b=jnp.array([1.0, -1.0, -1.0, 1.0]))
    critic = dict(state.target_critic_params)
    critic["q"] = dict(critic["q"], w=10.0 * critic["q"]["w"])
    state = state._replace(target_policy_params=policy, target_critic_params=critic,
                           dual_params=dict(state.dual_params, temperature=mpo.raw_for(0.3)))
    _, metrics[exact] = learning.sgd_step(networks, config, optimizers, state, batch)
  for name, rtol in (("q/target_mean", 0.02), ("kl/nonparametric", 0.05), ("loss/nll", 0.02)):
    np.testing.assert_allclose(metrics[True][name], metrics[False][name], rtol=rtol,
                               err_msg=name)
  assert float(metrics[True]["kl/nonparametric"]) > 0.05  # the weights moved off the prior


def _reference_networks(head):
  """The networks as they were before the step was made faster: the critic's first layer an
  hk.Linear of concat([obs, action]) on obs copied N times, and jax.nn.elu (expm1)."""
  import dataclasses
  import haiku as hk
  networks, _ = make(head)

  def mlp(sizes, x):
    init = hk.initializers.VarianceScaling(1.0, "fan_avg", "uniform")
    x = jnp.tanh(hk.LayerNorm(axis=-1, create_scale=True, create_offset=True)(
        hk.Linear(sizes[0], w_init=init)(x)))
    return hk.nets.MLP(sizes[1:], activation=jax.nn.elu, activate_final=True, w_init=init)(x)

  def critic_fn(obs, action):
    action = jnp.clip(action, -1.0, 1.0)  # `make`'s networks clip, as NetworkConfig's default
    obs = jnp.broadcast_to(obs, action.shape[:-1] + obs.shape[-1:])
    x = mlp((32, 32), jnp.concatenate([obs, action], axis=-1))
    return hk.Linear(1, name="q")(x)[..., 0]

  return dataclasses.replace(networks, critic=hk.without_apply_rng(hk.transform(critic_fn)))


@pytest.mark.parametrize("head", ["gaussian", pytest.param("bang_bang", marks=pytest.mark.slow)])
def test_faster_step_computes_what_the_reference_step_computes(head):
  """The split first layer (obs broadcast, not copied) and exp(x) - 1 for ELU: the critic and
  one whole SGD step agree with the reference formulation to float32 rounding, on the same
  parameters (the parameter names are the same, so checkpoints load either way)."""
  networks, config = make(head, enumerate_actions=False)
  reference = _reference_networks(head)
  optimizers = learning.make_optimizers(config)
  state = learning.init_training_state(networks, config, optimizers, jax.random.PRNGKey(3))
  assert jax.tree_util.tree_structure(state.critic_params) == jax.tree_util.tree_structure(
      reference.critic.init(jax.random.PRNGKey(0), jnp.zeros((1, O)), jnp.zeros((1, D))))
  obs = jax.random.normal(jax.random.PRNGKey(1), (B * T, O))
  actions = jax.random.uniform(jax.random.PRNGKey(2), (8, B * T, D), minval=-1, maxval=1)
  fast = learning._critic_on_samples(networks, state.critic_params, obs, actions)
  slow = reference.critic.apply(state.critic_params, obs, actions)
  np.testing.assert_allclose(fast, slow, rtol=1e-5, atol=1e-6)
  batch = fixed_batch(head)
  new, new_metrics = jax.jit(lambda s, b: learning.sgd_step(networks, config, optimizers, s, b))(
      state, batch)
  old, old_metrics = jax.jit(lambda s, b: learning.sgd_step(reference, config, optimizers, s, b))(
      state, batch)
  for name in ("loss/critic", "loss/policy", "q/mean", "q/target_mean", "kl/nonparametric"):
    np.testing.assert_allclose(new_metrics[name], old_metrics[name], rtol=1e-4, atol=1e-6,
                               err_msg=name)
  # Adam normalises each update, so a parameter moves by at most ~lr per step: the states agree
  # to a small fraction of one step's move.
  for a, b in zip(jax.tree_util.tree_leaves(new), jax.tree_util.tree_leaves(old)):
    np.testing.assert_allclose(a, b, atol=0.05 * config.critic_learning_rate)


def test_elu_is_jax_elu_to_float32_rounding():
  from bangbang_acme.networks import elu
  x = jnp.concatenate([jnp.linspace(-30, 30, 10001), jnp.array([-1e-30, -1e-8, 0.0, 1e-8])])
  np.testing.assert_allclose(elu(x), jax.nn.elu(x), rtol=0, atol=2e-7)
  np.testing.assert_allclose(jax.vmap(jax.grad(elu))(x), jax.vmap(jax.grad(jax.nn.elu))(x),
                             rtol=1e-6, atol=1e-7)


def test_network_and_dual_defaults_live_in_the_configs_alone():
  """make_networks' defaults are NetworkConfig's (they were a 512-512-256 critic on unclipped
  actions while the config said 256³, clipped); init_duals has no initial values of its own."""
  import dataclasses
  import inspect
  from bangbang_acme.config import NetworkConfig
  parameters = inspect.signature(make_networks).parameters
  for field in dataclasses.fields(NetworkConfig):
    assert parameters[field.name].default == getattr(NetworkConfig(), field.name), field.name
  duals = inspect.signature(mpo.init_duals).parameters
  for name in ("temperature", "alpha_mean", "alpha_stddev", "alpha_categorical"):
    assert duals[name].default is inspect.Parameter.empty, name
