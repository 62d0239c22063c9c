"""The actor against a fake variable source: atoms only for categorical heads, deterministic
evaluation, parameters pulled every `variable_update_period` steps, extras for Retrace."""
import jax
import numpy as np
import pytest

from bangbang_acme import acting
from bangbang_acme.environments import make_environment
from bangbang_acme.networks import PolicyHead, make_networks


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


def setup(head, **kwargs):
  networks = make_networks(-np.ones(1), np.ones(1), 5, PolicyHead.parse(head), (16,), (16,))
  params, _ = networks.init(jax.random.PRNGKey(0))
  source = FakeVariableSource(params)
  return networks, source, acting.Actor(networks, source, seed=0, **kwargs)


@pytest.mark.parametrize("head,atoms", [("bang_bang", [-1, 1]), ("bang_off_bang", [-1, 0, 1])])
def test_categorical_actions_are_atoms(head, atoms):
  _, _, actor = setup(head)
  actions = {float(actor.select_action(np.random.randn(5))[0]) for _ in range(200)}
  assert actions == set(atoms)


def test_evaluation_is_deterministic_and_acting_is_not():
  _, _, evaluator = setup("gaussian", evaluation=True)
  obs = np.ones(5, np.float32)
  assert len({float(evaluator.select_action(obs)[0]) for _ in range(20)}) == 1
  _, _, actor = setup("gaussian")
  assert len({float(actor.select_action(obs)[0]) for _ in range(20)}) == 20


def test_variables_pulled_every_period():
  _, source, actor = setup("bang_bang", variable_update_period=5)
  assert source.calls == 1  # at construction
  for _ in range(10):
    actor.update()
  assert source.calls == 3


def test_observe_writes_behaviour_log_prob():
  networks, source, _ = setup("bang_bang")
  adder = RecordingAdder()
  actor = acting.Actor(networks, source, seed=1, adder=adder)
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
