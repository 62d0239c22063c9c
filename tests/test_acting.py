"""The actor against a fake variable source: atoms only for categorical heads, deterministic
evaluation, parameters pulled every `variable_update_period` steps, extras for Retrace."""
import jax
import numpy as np
import pytest

from bangbang_acme import acting
from bangbang_acme.environments import make_environment
from bangbang_acme.heads import PolicyHead
from bangbang_acme.networks import make_networks
from bangbang_acme.numpy_policy import NumpyPolicy


class FakeVariableSource:
  def __init__(self, params):
    self.params = params
    self.calls = 0

  def get_variables(self, names):
    assert list(names) == ["policy"]
    self.calls += 1
    return [self.params]


class RecordingAdder:
  def __init__(self):
    self.first, self.steps = None, []

  def add_first(self, timestep):
    self.first = timestep

  def add(self, action, next_timestep, extras):
    self.steps.append((action, next_timestep, extras))


BACKENDS = pytest.mark.parametrize("backend", acting.BACKENDS)


def setup(head, **kwargs):
  networks = make_networks(-np.ones(1), np.ones(1), 5, PolicyHead.parse(head), (16,), (16,))
  params, _ = networks.init(jax.random.PRNGKey(0))
  source = FakeVariableSource(params)
  return networks, source, acting.Actor(networks, source, seed=0, **kwargs)


@BACKENDS
@pytest.mark.parametrize("head,atoms", [("bang_bang", [-1, 1]), ("bang_off_bang", [-1, 0, 1])])
def test_categorical_actions_are_atoms(head, atoms, backend):
  _, _, actor = setup(head, backend=backend)
  actions = {float(actor.select_action(np.random.randn(5))[0]) for _ in range(200)}
  assert actions == set(atoms)


@BACKENDS
def test_evaluation_is_deterministic_and_acting_is_not(backend):
  _, _, evaluator = setup("gaussian", evaluation=True, backend=backend)
  obs = np.ones(5, np.float32)
  assert len({float(evaluator.select_action(obs)[0]) for _ in range(20)}) == 1
  _, _, actor = setup("gaussian", backend=backend)
  assert len({float(actor.select_action(obs)[0]) for _ in range(20)}) == 20


def test_variables_pulled_every_period():
  _, source, actor = setup("bang_bang", variable_update_period=5)
  assert source.calls == 1  # at construction
  for _ in range(10):
    actor.update()
  assert source.calls == 3


@BACKENDS
@pytest.mark.parametrize("head", ["bang_bang", "gaussian"])
def test_observe_writes_behaviour_log_prob(head, backend):
  networks, source, _ = setup(head)
  adder = RecordingAdder()
  actor = acting.Actor(networks, source, seed=1, adder=adder, backend=backend)
  env = make_environment("cartpole:swingup", seed=0)
  ts = env.reset()
  actor.observe_first(ts)
  for _ in range(3):
    a = actor.select_action(ts.observation)
    ts = env.step(a)
    actor.observe(a, ts)
  assert adder.first is not None and len(adder.steps) == 3
  policy = networks.policy.apply(source.params, adder.first.observation[None])
  np.testing.assert_allclose(adder.steps[0][2]["log_prob"],
                             policy.log_prob(adder.steps[0][0][None])[0], rtol=1e-5)
  assert adder.steps[0][2]["mask"] == 1.0


@pytest.mark.parametrize("head,squash", [("gaussian", False), ("gaussian", True),
                                         ("gaussian", "free_stddev"), ("gaussian", "tonic"),
                                         ("bang_bang", False), ("bang_bang", "tonic"),
                                         ("bang_off_bang", False), ("categorical:5", False)])
def test_numpy_policy_matches_the_haiku_network(head, squash):
  """Same parameters (trained-looking: perturbed away from the near-zero head init), same
  distribution, at the real layer sizes and a 6-dimensional action; `squash`: SAC's
  tanh-squashed Gaussian, into bounds that differ per dimension; 'free_stddev': PPO's Gaussian,
  one learned stddev per dimension; 'tonic': PPO as Tonic's, with an observation normaliser
  (statistics away from the identity) and, for the Gaussian, a mean tanh-bounded into bounds
  that differ per dimension."""
  tonic = squash == "tonic"
  free = squash in ("free_stddev", "tonic")
  squash = squash is True
  low, high = -np.ones(6), np.ones(6)
  if squash or tonic:
    low, high = low - np.arange(6), high + 0.5 * np.arange(6)
  networks = make_networks(low, high, 24, PolicyHead.parse(head), squash=squash,
                           free_stddev=free, observation_normalizer=tonic, bounded_mean=tonic)
  params, _ = networks.init(jax.random.PRNGKey(3))
  leaves, tree = jax.tree_util.tree_flatten(params)
  keys = jax.random.split(jax.random.PRNGKey(4), len(leaves))
  params = jax.tree_util.tree_unflatten(tree, [
      x + 0.1 * jax.random.normal(k, x.shape) for x, k in zip(leaves, keys)])
  if tonic:
    rng = np.random.default_rng(5)
    mean, std = rng.normal(size=24) * 3, rng.uniform(0.5, 3.0, 24)
    params["observation_normalizer"] = {"count": np.float32(100), "mean": mean.astype(np.float32),
                                        "mean_square": (mean ** 2 + std ** 2).astype(np.float32)}
    if head == "gaussian":  # the mean reaches the tanh's saturation at some dimensions
      params["mean"] = jax.tree_util.tree_map(lambda x: 5 * x, params["mean"])
  policy = NumpyPolicy(networks)
  policy.set_params(params)
  obs = np.random.default_rng(0).normal(size=(32, 24)).astype(np.float32)
  if tonic:  # observations of the normaliser's scale
    obs = obs * 2 + params["observation_normalizer"]["mean"]
  reference = networks.policy.apply(params, obs)
  if tonic and head == "gaussian":
    assert np.all((reference.mean >= low) & (reference.mean <= high))
    assert np.abs(reference.mean - (low + high) / 2).max() > 0.9 * ((high - low) / 2).min()
  if head == "gaussian":
    mean, stddev = policy.outputs(obs)
    np.testing.assert_allclose(mean, reference.mean, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(stddev, reference.stddev, rtol=1e-4, atol=1e-6)
  else:
    np.testing.assert_allclose(policy.outputs(obs), reference.logits, rtol=1e-4, atol=1e-4)
  rng = np.random.default_rng(1)
  for evaluation in (False, True):
    action, log_prob = policy.act(obs[0], rng, evaluation)
    expected = networks.policy.apply(params, obs[:1]).log_prob(action[None])[0]
    np.testing.assert_allclose(log_prob, expected, rtol=1e-3, atol=1e-3)
  mode, _ = policy.act(obs[0], rng, evaluation=True)
  np.testing.assert_allclose(mode, reference.mode()[0], atol=1e-5)
  if squash:
    samples = np.stack([policy.act(obs[0], rng, False)[0] for _ in range(200)])
    assert np.all((samples >= low) & (samples <= high)) and np.ptp(samples, 0).min() > 0


@pytest.mark.parametrize("head", ["bang_off_bang", "gaussian"])
def test_numpy_samples_follow_the_distribution(head):
  networks = make_networks(-np.ones(2), np.ones(2), 3, PolicyHead.parse(head), (8,))
  params, _ = networks.init(jax.random.PRNGKey(0))
  params = jax.tree_util.tree_map(lambda x: x + 0.5, params)  # away from uniform / zero mean
  policy = NumpyPolicy(networks)
  policy.set_params(params)
  obs = np.array([0.3, -1.0, 2.0], np.float32)
  rng = np.random.default_rng(0)
  samples = np.stack([policy.act(obs, rng, False)[0] for _ in range(20000)])
  reference = networks.policy.apply(params, obs[None])
  if head == "gaussian":
    np.testing.assert_allclose(samples.mean(0), reference.mean[0], atol=0.03)
    np.testing.assert_allclose(samples.std(0), reference.stddev[0], rtol=0.03)
  else:
    frequencies = (samples[..., None] == networks.atoms).mean(0)        # [D, K]
    np.testing.assert_allclose(frequencies, reference.probs()[0], atol=0.015)



class ChangingSource(FakeVariableSource):
  """Each fetch answers another network's parameters (as a learner that moved on)."""

  def __init__(self, networks):
    super().__init__(None)
    self.networks, self.trees = networks, []

  def get_variables(self, names):
    self.calls += 1
    self.trees.append(self.networks.init(jax.random.PRNGKey(self.calls))[0])
    return [self.trees[-1]]


@pytest.mark.parametrize("sampled_episodes", [0, 2])
def test_sampled_evaluator_acts_with_the_greedy_ones_parameters(sampled_episodes):
  from bangbang_acme import builder, loops
  from bangbang_acme.experiment import ExperimentConfig
  config = ExperimentConfig(policy="gaussian", eval_episodes=1,
                            eval_sampled_episodes=sampled_episodes)
  environment = builder.make_env(config)
  networks = builder.make_networks(config, environment)
  source = ChangingSource(networks)
  evaluators = builder.make_evaluators(config, networks, source)
  row = loops.evaluation_row(environment, evaluators)
  assert source.calls == 2  # one fetch at construction, one per evaluation, both actors' own
  if not sampled_episodes:
    assert sorted(row) == ["return_mean", "return_std"]
    return
  assert sorted(row) == ["return_mean", "return_std", "sampled_return_mean",
                         "sampled_return_std"]
  (greedy, _), (sampled, episodes) = evaluators[""], evaluators["sampled_"]
  assert episodes == 2
  obs = np.random.default_rng(0).standard_normal(5).astype(np.float32)
  reference = NumpyPolicy(networks)
  means = []
  for tree in source.trees:
    reference.set_params(tree)
    means.append(reference.outputs(obs)[0])
  assert not np.allclose(means[0], means[1])  # the two fetches differ
  np.testing.assert_allclose(greedy.select_action(obs), means[1], rtol=1e-5)
  np.testing.assert_allclose(sampled._numpy.outputs(obs)[0], means[1], rtol=1e-5)
  assert len({float(sampled.select_action(obs)[0]) for _ in range(5)}) == 5  # it samples
