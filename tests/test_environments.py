"""Each environment wrapper against its definition, on real dm_control physics with fixed seeds.

Twin environments (same task, same seed, no wrapper) give the reference values; the sensor-failure
wrappers are checked on a fake environment whose readings are a step counter, so every reading is
distinct and a held or dropped value is unambiguous.
"""
import dm_env
import numpy as np
import pytest
from dm_control.utils import rewards
from dm_env import specs

from bangbang_acme.environments import (EnvironmentOptions, NonFiniteError, make_environment,
                                        wrappers)

TASK = "cartpole:swingup"


def rollout(env, actions):
  """Observations and rewards after reset for a fixed action sequence (stops at episode end)."""
  ts = env.reset()
  observations, rewards = [ts.observation], []
  for a in actions:
    ts = env.step(a)
    observations.append(ts.observation)
    rewards.append(ts.reward)
    if ts.last():
      break
  return np.array(observations), np.array(rewards)


def random_actions(n, dims=1, seed=0):
  return np.random.default_rng(seed).uniform(-1, 1, (n, dims)).astype(np.float32)


def test_specs_and_episode_length():
  env = make_environment(TASK, seed=0)
  assert env.observation_spec().dtype == np.float32
  assert env.observation_spec().shape == (5,)
  spec = env.action_spec()
  assert (spec.minimum, spec.maximum) == (-1.0, 1.0)
  ts, steps = env.reset(), 0
  assert ts.observation.dtype == np.float32
  while not ts.last():
    ts = env.step(np.zeros(1))
    steps += 1
  assert steps == 1000


def test_same_seed_same_episode_and_different_seed_differs():
  a = rollout(make_environment(TASK, seed=3), random_actions(50))[0]
  b = rollout(make_environment(TASK, seed=3), random_actions(50))[0]
  c = rollout(make_environment(TASK, seed=4), random_actions(50))[0]
  np.testing.assert_array_equal(a, b)
  assert not np.array_equal(a, c)


@pytest.mark.parametrize("repeat", [2, 10])
def test_action_repeat_sums_rewards_and_keeps_duration(repeat):
  actions = random_actions(2000 // repeat)
  obs, rewards = rollout(make_environment(TASK, seed=1, action_repeat=repeat), actions)
  twin_obs, twin_rewards = rollout(make_environment(TASK, seed=1), np.repeat(actions, repeat, 0))
  assert len(rewards) == 1000 // repeat
  np.testing.assert_allclose(rewards, twin_rewards.reshape(-1, repeat).sum(1), rtol=1e-6)
  np.testing.assert_array_equal(obs[1:], twin_obs[repeat::repeat])


@pytest.mark.parametrize("threshold", [0.5, 0.1])
def test_sparse_reward_is_the_formula_of_the_dense_reward(threshold):
  actions = random_actions(300, 6)
  env = make_environment("walker:walk", seed=2, sparse_reward=True, sparse_threshold=threshold)
  _, sparse = rollout(env, actions)
  _, dense = rollout(make_environment("walker:walk", seed=2), actions)
  t = threshold
  np.testing.assert_allclose(sparse, np.clip(dense - t, 0, 1 - t) / (1 - t), rtol=1e-6)
  if t == 0.1:  # random walker rewards straddle 0.1, so both branches of the clip are checked
    assert 0.0 < (dense > t).mean() < 1.0


def test_quadratic_action_penalty():
  actions = random_actions(100, 6)
  _, penalised = rollout(make_environment("walker:walk", seed=0, action_penalty=0.5), actions)
  _, plain = rollout(make_environment("walker:walk", seed=0), actions)
  np.testing.assert_allclose(penalised, plain - 0.5 * (actions ** 2).sum(1) / 6, rtol=1e-5)
  # Power 1: the absolute-value (minimum-fuel) cost, on the clipped action.
  _, absolute = rollout(make_environment("walker:walk", seed=0, action_penalty=0.2,
                                         action_penalty_power=1), actions)
  np.testing.assert_allclose(absolute, plain - 0.2 * np.abs(np.clip(actions, -1, 1)).sum(1) / 6,
                             rtol=1e-5, atol=1e-6)
  with pytest.raises(ValueError, match="action_penalty_power"):
    make_environment("walker:walk", seed=0, action_penalty_power=3)


def test_action_difference_penalty_appends_previous_action():
  actions = random_actions(100, 6)
  env = make_environment("walker:walk", seed=0, action_difference_penalty=0.5)
  assert env.observation_spec().shape == (24 + 6,)
  obs, penalised = rollout(env, actions)
  twin_obs, plain = rollout(make_environment("walker:walk", seed=0), actions)
  previous = np.concatenate([np.zeros((1, 6), np.float32), actions])
  np.testing.assert_array_equal(obs[:, 24:], previous)
  np.testing.assert_array_equal(obs[:, :24], twin_obs)
  expected = plain - 0.5 * ((actions - previous[:-1]) ** 2).sum(1) / 6
  np.testing.assert_allclose(penalised, expected, rtol=1e-5)


def test_observation_noise_has_the_configured_stddev():
  actions = random_actions(1000)
  noisy, _ = rollout(make_environment(TASK, seed=0, observation_noise=0.3), actions)
  clean, _ = rollout(make_environment(TASK, seed=0), actions)
  residual = noisy - clean
  assert abs(residual.std() - 0.3) < 0.01
  assert abs(residual.mean()) < 0.02


@pytest.mark.parametrize("delay", [1, 6])
def test_observation_delay(delay):
  actions = random_actions(100)
  delayed, _ = rollout(make_environment(TASK, seed=0, observation_delay=delay), actions)
  clean, _ = rollout(make_environment(TASK, seed=0), actions)
  np.testing.assert_array_equal(delayed[delay:], clean[:-delay])
  np.testing.assert_array_equal(delayed[:delay], np.repeat(clean[:1], delay, 0))


class CounterEnvironment(dm_env.Environment):
  """Fake: 3 sensors reading step + 1000 * sensor index, so every reading is distinct."""

  def __init__(self, values=None):
    self._t = 0
    self._values = values

  def _obs(self):
    if self._values is not None:
      return self._values[self._t]
    return (self._t + 1000.0 * np.arange(3)).astype(np.float32)

  def reset(self):
    self._t = 0
    return dm_env.restart(self._obs())

  def step(self, action):
    self._t += 1
    return dm_env.transition(0.0, self._obs())

  def observation_spec(self):
    return specs.Array((3,), np.float32)

  def action_spec(self):
    return specs.BoundedArray((1,), np.float32, 0.0, 2.0)


def failure_runs(out, truth):
  """(sensor, start, length, reading before, readings) for each maximal run of readings != truth.

  A run still going at the last step is left out (its length is not known).
  """
  runs = []
  for d in range(out.shape[1]):
    bad = out[:, d] != truth[:, d]
    t = 0
    while t < len(bad):
      if bad[t]:
        start = t
        while t < len(bad) and bad[t]:
          t += 1
        if t < len(bad):
          runs.append((d, start, t - start, out[start - 1, d], out[start:t, d]))
      t += 1
  return runs


@pytest.mark.parametrize("kind", ["stuck", "dropped"])
def test_failed_sensors_hold_or_zero_for_exactly_the_duration(kind):
  cls = wrappers.StuckSensors if kind == "stuck" else wrappers.DroppedSensors
  steps, p, n = 20000, 0.05, 5
  env = cls(CounterEnvironment(), probability=p, duration=n, seed=0)
  out, _ = rollout(env, np.zeros((steps, 1)))
  truth, _ = rollout(CounterEnvironment(), np.zeros((steps, 1)))
  runs = failure_runs(out, truth)
  assert runs, "no sensor failed in 20000 steps at p = 0.05"
  for _, start, length, before, values in runs:
    assert length % n == 0, "a failure lasts exactly n steps (back-to-back failures chain)"
    expected = before if kind == "stuck" else 0.0
    np.testing.assert_array_equal(values, expected)
  # Onsets happen at rate p per healthy step.
  onsets = sum(length // n for _, _, length, _, _ in runs)
  healthy_steps = 3 * steps - onsets * n
  assert abs(onsets / healthy_steps - p) < 0.006


def test_canonical_actions_map_onto_task_bounds():
  received = []

  class Recorder(CounterEnvironment):
    def step(self, action):
      received.append(np.array(action))
      return super().step(action)

  env = wrappers.CanonicalActions(Recorder())
  env.reset()
  for a in (-1.0, 0.0, 1.0, 3.0):
    env.step(np.array([a], np.float32))
  np.testing.assert_allclose(np.concatenate(received), [0.0, 1.0, 2.0, 2.0])


def _guarded(values):
  """FiniteGuard over a fake task whose dict observation {'position': values[t]}."""
  fake = CounterEnvironment(values)
  fake.observation_spec = lambda: {"position": specs.Array(values.shape[1:], values.dtype)}
  as_dict = type("Dict", (wrappers.Wrapper,), {
      "reset": lambda self: self._wrap(self._environment.reset()),
      "step": lambda self, a: self._wrap(self._environment.step(a)),
      "_wrap": lambda self, ts: ts._replace(observation={"position": ts.observation}),
  })(fake)
  return wrappers.FiniteGuard(as_dict, "fake:task")


@pytest.mark.parametrize("bad", [[np.nan, 0.0], [np.inf, 0.0], [np.inf, -np.inf]])
def test_non_finite_observation_raises_a_clear_error(bad):
  values = np.zeros((10, 3), np.float64)
  values[4, :2] = bad
  env = _guarded(values)
  env.reset()
  for _ in range(3):
    env.step(np.zeros(1))
  with pytest.raises(NonFiniteError, match="non-finite position at step 4"):
    env.step(np.zeros(1))


def test_finite_observations_whose_sum_overflows_pass_the_guard():
  values = np.full((10, 3), 1e308)  # each finite; their sum is inf
  env = _guarded(values)
  env.reset()
  for _ in range(5):
    assert np.array_equal(env.step(np.zeros(1)).observation["position"], values[0])


def test_unknown_task_and_option_list_the_valid_ones():
  with pytest.raises(ValueError, match="Valid tasks: .*walker:walk"):
    make_environment("walker:jog", seed=0)
  with pytest.raises(ValueError, match="valid options: .*action_repeat"):
    make_environment(TASK, seed=0, action_repaet=2)
  with pytest.raises(ValueError, match="action_repeat"):
    EnvironmentOptions(action_repeat=0)


@pytest.mark.parametrize("task", ["pendulum:swingup", "cartpole:swingup_sparse", "cheetah:run",
                                  "finger:spin", "quadruped:run", "humanoid:walk", "dog:walk"])
def test_paper_tasks_load_and_step(task):
  env = make_environment(task, seed=0)
  ts = env.reset()
  ts = env.step(np.ones(env.action_spec().shape, np.float32))
  assert ts.observation.shape == env.observation_spec().shape
  assert np.isfinite(ts.reward)


@pytest.mark.parametrize("domain,task", [("cartpole", "swingup"), ("walker", "walk"),
                                         ("quadruped", "run")])
def test_each_physics_perturbation_changes_the_compiled_model(domain, task):
  from bangbang_acme.environments import perturbations
  expected = {"pole_mass": "body_mass", "pole_length": "geom_size",
              "slider_damping": "dof_damping", "torso_mass": "body_mass",
              "thigh_length": "geom_size", "joint_damping": "dof_damping",
              "friction": "geom_friction", "toe_friction": "geom_friction"}
  for setting in perturbations.settings(domain):
    nominal, perturbed = perturbations.nominal_and_perturbed(domain, task, setting)
    assert expected[setting] in perturbations.differing_fields(nominal, perturbed), setting
    # Through make_environment, the same push from the same state moves differently.
    states = []
    for options in ({}, {"physics": setting}):
      env = make_environment(f"{domain}:{task}", seed=0, **options)
      env.reset()
      for _ in range(30):
        ts = env.step(np.full(env.action_spec().shape, 0.7, np.float32))
      states.append(ts.observation)
    assert not np.allclose(*states), setting
  with pytest.raises(ValueError, match="unknown physics perturbation"):
    make_environment(f"{domain}:{task}", seed=0, physics="no_such_setting")


def test_pointmass_explore_resets_to_the_centre_and_records_visits():
  from bangbang_acme.environments import pointmass
  env = make_environment("pointmass:explore", seed=0)
  rng = np.random.default_rng(0)
  for _ in range(2):
    ts = env.reset()
    np.testing.assert_array_equal(ts.observation, np.zeros(4, np.float32))
    while not ts.last():
      ts = env.step(rng.choice([-1.0, 1.0], 2).astype(np.float32))
      assert ts.reward == 0.0
  visits = env.task.visits
  assert visits.counts.sum() == visits.steps >= 2000
  assert 0 < visits.coverage() < 1
  entered = visits.first >= 0
  np.testing.assert_array_equal(entered, visits.counts > 0)
  assert visits.first[visits.cell((0.0, 0.0))] == 0  # the centre's cell, at the start
  assert len(visits.trail) == -(-visits.steps // pointmass.TRAIL_EVERY)


def test_pointmass_circles_continue_and_pay_inside_circles():
  from bangbang_acme.environments import pointmass
  env = make_environment("pointmass:circles", seed=0)
  ts = env.reset()
  while not ts.last():
    ts = env.step(np.array([1.0, -1.0], np.float32))
  last = ts.observation
  assert last[0] > 0.1 and last[1] < -0.1  # it went towards (+, -)
  np.testing.assert_allclose(env.reset().observation, last)  # no reset of the state
  physics = env.physics
  for x, y, r, value in pointmass.CIRCLES:
    physics.data.qpos[:] = (x + 0.5 * r, y)
    physics.forward()
    assert env.task.get_reward(physics) == value
  physics.data.qpos[:] = (0.0, -0.25)
  physics.forward()
  assert env.task.get_reward(physics) == 0.0


def test_pointmass_visits_survive_a_restart(tmp_path):
  """The task's observer writes its visits after each finished episode of the loop, and one
  made for a resumed run continues them; other tasks ask for no observer."""
  from bangbang_acme import loops
  from bangbang_acme.environments import episode_observers, pointmass

  class Full:
    def select_action(self, observation):
      return np.array([1.0, 1.0], np.float32)

  run_dir = str(tmp_path)
  env = make_environment("pointmass:explore", seed=0, action_repeat=10)
  observers = episode_observers(env, run_dir, "actor_0", resume=True)
  assert episode_observers(make_environment(TASK, seed=0), run_dir, "actor_1", True) == []
  stopped = loops.run_episode(env, Full(), observers=observers, should_stop=lambda: True)
  assert not stopped.finished and pointmass.read_visits(run_dir) == {}
  assert loops.run_episode(env, Full(), observers=observers).finished
  saved = pointmass.read_visits(run_dir)
  assert list(saved) == ["actor_0"]
  np.testing.assert_array_equal(saved["actor_0"].counts, env.task.visits.counts)
  fresh = make_environment("pointmass:explore", seed=0)
  episode_observers(fresh, run_dir, "actor_0", resume=False)
  assert fresh.task.visits.steps == 0  # a fresh run starts its own
  episode_observers(fresh, run_dir, "actor_0", resume=True)
  np.testing.assert_array_equal(fresh.task.visits.counts, env.task.visits.counts)
  np.testing.assert_array_equal(fresh.task.visits.first, env.task.visits.first)
  assert fresh.task.visits.steps == env.task.visits.steps and fresh.task.visits.trail


def test_cartpole_dense_is_swingup_without_its_control_and_velocity_terms():
  """The paper's dense cartpole: dm_control's swing-up reward with small_control and
  small_velocity left out, so a full-force action costs nothing."""
  from bangbang_acme.environments import make_environment
  dense = make_environment("cartpole:swingup_dense", seed=4)
  swingup = make_environment("cartpole:swingup", seed=4)
  dense.reset(), swingup.reset()
  ratios = []
  for _ in range(50):
    a, b = dense.step(np.ones(1)), swingup.step(np.ones(1))
    np.testing.assert_array_equal(a.observation, b.observation)  # same physics
    physics = dense.physics
    upright = (physics.pole_angle_cosine() + 1) / 2
    centered = (1 + rewards.tolerance(physics.cart_position(), margin=2)) / 2
    assert a.reward == pytest.approx(float(upright.mean() * centered))
    ratios.append(b.reward / a.reward)
  # Swing-up's reward is the dense one times small_control (0.8 at |u| = 1) x small_velocity.
  assert max(ratios) <= 0.8 + 1e-6 and min(ratios) >= 0.4
