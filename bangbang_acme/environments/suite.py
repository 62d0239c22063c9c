"""`make_environment`: dm_control tasks as flat-float32, [-1, 1]-action `dm_env` environments."""
from __future__ import annotations

import dataclasses
from typing import Optional

import dm_env
import numpy as np

from bangbang_acme import _quiet  # noqa: F401
from bangbang_acme.environments import wrappers

# The paper's disturbances (appendix, table "Disturbances"): medium settings of the Real-World RL
# challenge. Control-frequency downsampling factors are per domain.
PAPER_DISTURBANCES = {
    "noise": {"observation_noise": 0.3},
    "delay": {"observation_delay": 6},
    "stuck": {"stuck_probability": 0.05, "stuck_duration": 5},
    "dropped": {"dropped_probability": 0.05, "dropped_duration": 5},
}
PAPER_ACTION_REPEAT = {"cartpole": 10, "walker": 5, "quadruped": 4}


@dataclasses.dataclass(frozen=True)
class EnvironmentOptions:
  """How a task is modified. The defaults leave the task as dm_control defines it."""
  # Repeat each action this many control steps; episodes keep their duration (1000/k steps).
  action_repeat: int = 1
  # Threshold the reward: clip(r - threshold, 0, 1 - threshold) / (1 - threshold).
  sparse_reward: bool = False
  sparse_threshold: float = 0.5
  # Action cost r - c * sum(|a|^p) / |A| with p = action_penalty_power: 2 is the paper's
  # quadratic (ME) cost (c = 0.5), 1 the absolute-value (MF) one; c = 0 disables it.
  action_penalty: float = 0.0
  action_penalty_power: int = 2
  # Action-difference cost r - c * sum((a - a_prev)^2) / |A|; > 0 also appends a_prev to the
  # observation.
  action_difference_penalty: float = 0.0
  # Observation disturbances (see PAPER_DISTURBANCES); zero disables each one.
  observation_noise: float = 0.0
  observation_delay: int = 0
  stuck_probability: float = 0.0
  stuck_duration: int = 5
  dropped_probability: float = 0.0
  dropped_duration: int = 5
  # A perturbed physics model (environments/perturbations.py), e.g. 'pole_length'; '' = nominal.
  physics: str = ""

  def __post_init__(self):
    if int(self.action_repeat) != self.action_repeat or self.action_repeat < 1:
      raise ValueError(f"action_repeat must be an integer >= 1, got {self.action_repeat!r}")
    if self.action_penalty_power not in (1, 2):
      raise ValueError(f"action_penalty_power must be 1 (|a|) or 2 (a^2), got "
                       f"{self.action_penalty_power!r}")
    for name in ("action_penalty", "action_difference_penalty", "observation_noise",
                 "observation_delay"):
      if getattr(self, name) < 0:
        raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")

  @classmethod
  def create(cls, **options) -> "EnvironmentOptions":
    """Like the constructor, but an unknown option is a ValueError that lists the valid ones."""
    valid = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(options) - set(valid))
    if unknown:
      raise ValueError(f"unknown environment option(s) {unknown}; valid options: {valid}")
    return cls(**options)


def available_tasks() -> list[str]:
  """Every dm_control suite task and this project's point-mass tasks, as 'domain:task'."""
  from dm_control import suite
  from bangbang_acme.environments import cartpole_dense, pendulum_dense, pointmass
  return ([f"{d}:{t}" for d, t in suite.ALL_TASKS] + [f"pointmass:{t}" for t in pointmass.TASKS]
          + [f"cartpole:{t}" for t in cartpole_dense.TASKS]
          + [f"pendulum:{t}" for t in pendulum_dense.TASKS])


def parse_task(task: str) -> tuple[str, str]:
  """'walker:walk' -> ('walker', 'walk'); an unknown task is a ValueError listing the valid ones."""
  valid = available_tasks()
  if task not in valid:
    raise ValueError(
        f"unknown task {task!r}: tasks are named 'domain:task'. Valid tasks: {', '.join(valid)}")
  domain, name = task.split(":")
  return domain, name


def make_environment(task: str, *, seed: int,
                     options: Optional[EnvironmentOptions] = None,
                     **overrides) -> dm_env.Environment:
  """A dm_control task with flat float32 observations and actions in [-1, 1].

  Args:
    task: 'domain:task', e.g. 'cartpole:swingup', 'walker:walk', 'pendulum:swingup', or one of
      this project's `pointmass:explore` and `pointmass:circles` (environments/pointmass.py)
      `cartpole:swingup_dense` (environments/cartpole_dense.py) and `pendulum:swingup_dense`
      (environments/pendulum_dense.py).
    seed: seeds the physics' initial states and every random disturbance.
    options: an `EnvironmentOptions`; keyword `overrides` replace its fields.

  Non-finite observations or rewards raise `wrappers.NonFiniteError` (never reach replay); a
  physics divergence that MuJoCo detects raises dm_control's `PhysicsError`.
  """
  from dm_control import suite

  domain, name = parse_task(task)
  options = options or EnvironmentOptions()
  if overrides:
    options = EnvironmentOptions.create(**{**dataclasses.asdict(options), **overrides})
  physics_seed, *disturbance_seeds = np.random.SeedSequence(seed).generate_state(5)

  if domain == "pointmass":
    from bangbang_acme.environments import pointmass
    env = pointmass.load(name, random=int(physics_seed))
  elif task == "cartpole:swingup_dense":
    from bangbang_acme.environments import cartpole_dense
    env = cartpole_dense.load(name, random=int(physics_seed))
  elif task == "pendulum:swingup_dense":
    from bangbang_acme.environments import pendulum_dense
    env = pendulum_dense.load(name, random=int(physics_seed))
  else:
    env = suite.load(domain, name, task_kwargs={"random": int(physics_seed)})
  if options.physics:
    from bangbang_acme.environments import perturbations
    perturbations.apply(env, domain, options.physics, name)
  env = wrappers.FiniteGuard(env, task)
  env = wrappers.CanonicalActions(env)
  env = wrappers.FlatObservation(env)
  # Reward transforms at the physics control rate, inside action repeat.
  if options.sparse_reward:
    env = wrappers.SparseReward(env, options.sparse_threshold)
  if options.action_penalty > 0:
    env = wrappers.QuadraticActionPenalty(env, options.action_penalty,
                                          int(options.action_penalty_power))
  if options.action_repeat > 1:
    env = wrappers.ActionRepeat(env, int(options.action_repeat))
  # Disturbances at the agent's rate.
  if options.observation_noise > 0:
    env = wrappers.ObservationNoise(env, options.observation_noise, seed=disturbance_seeds[0])
  if options.observation_delay > 0:
    env = wrappers.ObservationDelay(env, int(options.observation_delay))
  if options.stuck_probability > 0:
    env = wrappers.StuckSensors(env, options.stuck_probability, options.stuck_duration,
                                seed=disturbance_seeds[1])
  if options.dropped_probability > 0:
    env = wrappers.DroppedSensors(env, options.dropped_probability, options.dropped_duration,
                                  seed=disturbance_seeds[2])
  # Last, so that disturbances never corrupt the agent's own previous action.
  if options.action_difference_penalty > 0:
    env = wrappers.ActionDifferencePenalty(env, options.action_difference_penalty)
  return env
