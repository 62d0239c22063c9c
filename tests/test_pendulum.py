"""The pendulum's equations against MuJoCo, and value iteration's policies under each cost."""
import numpy as np
import pytest
from dm_control import suite

from bangbang_acme import pendulum, runs
from bangbang_acme.environments import make_environment
from bangbang_acme.studies import optimal_control


@pytest.fixture(scope="module")
def physics():
  return suite.load("pendulum", "swingup", task_kwargs={"random": 0}).physics


def test_equations_match_mujoco_steps(physics):
  env = suite.load("pendulum", "swingup", task_kwargs={"random": 0})
  dynamics = pendulum.Dynamics.from_physics(env.physics)
  assert dynamics.inertia == pytest.approx(0.251) and dynamics.gravity == pytest.approx(4.905)
  rng = np.random.default_rng(0)
  for _ in range(300):
    theta, omega, u = rng.uniform(-np.pi, np.pi), rng.uniform(-9, 9), rng.uniform(-1.5, 1.5)
    with env.physics.reset_context():
      env.physics.data.qpos[0], env.physics.data.qvel[0] = theta, omega
    env.physics.set_control([np.clip(u, -1, 1)])
    env.physics.step()
    theta_next, omega_next = dynamics.step(theta, omega, u)
    assert abs(pendulum.wrap(env.physics.data.qpos[0] - theta_next)) < 1e-9
    assert abs(env.physics.data.qvel[0] - omega_next) < 1e-9
    assert env.task.get_reward(env.physics) == pendulum.reward(theta_next, u)


def test_dense_task_pays_the_uprightness_that_value_iteration_solves():
  env = make_environment("pendulum:swingup_dense", seed=0)
  dense = env
  while hasattr(dense, "_environment"):
    dense = dense._environment
  rng = np.random.default_rng(1)
  for _ in range(50):
    theta = rng.uniform(-np.pi, np.pi)
    with dense.physics.reset_context():
      dense.physics.data.qpos[0] = theta
    assert dense.task.get_reward(dense.physics) == pytest.approx(
        pendulum.reward(theta, 0.0, dense=True), abs=1e-12)
  assert pendulum.reward(0.0, 0.0, dense=True) == 1.0
  assert pendulum.reward(np.pi, 0.0, dense=True) == pytest.approx(0.0)
  assert make_environment("pendulum:swingup_dense", seed=0).observation_spec().shape == (3,)


@pytest.fixture(scope="module")
def solutions(physics):
  dynamics = pendulum.Dynamics.from_physics(physics)
  grid = pendulum.Grid.make(41, 41, 10.0, 11)
  return {cost: pendulum.value_iteration(dynamics, grid, cost, scale=optimal_control.COST_SCALE,
                                         tolerance=1e-3, dense=True) for cost in pendulum.COSTS}


def test_value_iteration_converges_to_the_expected_kind_of_policy(solutions):
  for solution in solutions.values():
    assert solution.residual < 1e-3 and solution.iterations < 5000
  ms, mf, me = (optimal_control.shares(solutions[c].policy) for c in ("MS", "MF", "ME"))
  assert ms["extreme"] > 0.95                                  # minimum state: bang-bang
  assert mf["zero"] > 0.15 and mf["interior"] < 0.05           # minimum fuel: bang-off-bang
  assert me["interior"] > 0.2                                  # minimum energy: smooth


def test_value_iteration_policy_swings_up_in_the_task(solutions, physics):
  """Its return is counted in dm_control's sparse reward: upright within 8 degrees."""
  env = make_environment("pendulum:swingup", seed=1)
  actor = optimal_control.GridPolicy(solutions["MS"], optimal_control.orientation_sign(physics))
  trajectory, = runs.rollout(env, actor, 1)
  assert trajectory.episode_return > 700  # upright for most of the 1000 steps


def test_value_iteration_with_action_repeat_swings_up(physics):
  """A decision holds u for 4 physics steps (the pendulum study's action repeat): the solution
  still swings up and balances in the task run at that repeat."""
  dynamics = pendulum.Dynamics.from_physics(physics)
  solution = pendulum.value_iteration(dynamics, pendulum.Grid.make(61, 61, 10.0, 11), "MS",
                                      tolerance=1e-3, repeat=optimal_control.REPEAT)
  assert solution.residual < 1e-3
  env = make_environment("pendulum:swingup", seed=1, action_repeat=optimal_control.REPEAT)
  actor = optimal_control.GridPolicy(solution, optimal_control.orientation_sign(physics))
  trajectory, = runs.rollout(env, actor, 1)
  assert len(trajectory.actions) == 1000 // optimal_control.REPEAT
  assert trajectory.episode_return > 700
