"""Small composable `dm_env` wrappers; each one does one thing and is tested against its definition.

Reward transforms (sparse, quadratic penalty) act at the physics control rate, inside action
repeat, so returns keep the scale of the original task. Observation disturbances and the
action-difference penalty act at the agent's control rate, outside action repeat.
"""
from __future__ import annotations

import abc
import collections
import math
from typing import Optional

import dm_env
import numpy as np
from dm_env import specs


class NonFiniteError(RuntimeError):
  """The physics produced a NaN/inf observation or reward (the simulation diverged)."""


class Wrapper(dm_env.Environment):
  """Forwards everything to the wrapped environment; subclasses override what they change."""

  def __init__(self, environment: dm_env.Environment):
    self._environment = environment

  def reset(self) -> dm_env.TimeStep:
    return self._environment.reset()

  def step(self, action) -> dm_env.TimeStep:
    return self._environment.step(action)

  def observation_spec(self):
    return self._environment.observation_spec()

  def action_spec(self):
    return self._environment.action_spec()

  def reward_spec(self):
    return self._environment.reward_spec()

  def discount_spec(self):
    return self._environment.discount_spec()

  def close(self):
    self._environment.close()

  def __getattr__(self, name):
    if name.startswith("__"):
      raise AttributeError(name)
    return getattr(self._environment, name)


class FlatObservation(Wrapper):
  """Concatenates a dict of observations (in the task's key order) into one float32 vector."""

  def __init__(self, environment):
    super().__init__(environment)
    spec = environment.observation_spec()
    self._keys = list(spec.keys())
    size = sum(int(np.prod(spec[k].shape)) for k in self._keys)
    self._spec = specs.Array((size,), np.float32, name="observation")

  def _flatten(self, timestep):
    obs = np.concatenate(
        [np.asarray(timestep.observation[k], np.float32).reshape(-1) for k in self._keys])
    return timestep._replace(observation=obs)

  def reset(self):
    return self._flatten(self._environment.reset())

  def step(self, action):
    return self._flatten(self._environment.step(action))

  def observation_spec(self):
    return self._spec


class CanonicalActions(Wrapper):
  """Exposes actions in [-1, 1] per dimension and maps them affinely onto the task's bounds."""

  def __init__(self, environment):
    super().__init__(environment)
    spec = environment.action_spec()
    self._low = np.asarray(np.broadcast_to(spec.minimum, spec.shape), np.float64)
    self._high = np.asarray(np.broadcast_to(spec.maximum, spec.shape), np.float64)
    # Most dm_control tasks' bounds are [-1, 1] already: clipping is all there is to do.
    self._identity = bool(np.all(self._low == -1.0) and np.all(self._high == 1.0))
    self._dtype = spec.dtype
    self._spec = specs.BoundedArray(spec.shape, np.float32, -1.0, 1.0, name="action")

  def step(self, action):
    # np.minimum / np.maximum: np.clip's Python wrapper costs more than the clipping here.
    action = np.maximum(np.minimum(np.asarray(action, np.float64), 1.0), -1.0)
    if not self._identity:
      action = self._low + (action + 1.0) * 0.5 * (self._high - self._low)
    return self._environment.step(action.astype(self._dtype, copy=False))

  def action_spec(self):
    return self._spec


class FiniteGuard(Wrapper):
  """Raises `NonFiniteError` instead of letting NaN/inf observations or rewards reach replay."""

  def __init__(self, environment, task: str):
    super().__init__(environment)
    self._task = task
    self._steps = 0

  def _check(self, timestep):
    # Fast path, one reduction per observation: a finite sum means every value is finite. A
    # non-finite sum (a NaN or inf, or an overflow of finite values) gets the exact check.
    reward = timestep.reward
    if reward is None or math.isfinite(reward):
      for value in timestep.observation.values():
        if not math.isfinite(np.add.reduce(value, axis=None)):
          break
      else:
        return timestep
    bad = [k for k, v in timestep.observation.items() if not np.all(np.isfinite(v))]
    if timestep.reward is not None and not np.isfinite(timestep.reward):
      bad.append("reward")
    if bad:
      raise NonFiniteError(
          f"{self._task}: non-finite {', '.join(bad)} at step {self._steps} of the episode; the "
          "physics diverged. The episode cannot continue: reset the environment (actors drop "
          "the episode and go on).")
    return timestep

  def reset(self):
    self._steps = 0
    return self._check(self._environment.reset())

  def step(self, action):
    self._steps += 1
    return self._check(self._environment.step(action))


class ActionRepeat(Wrapper):
  """Repeats each action `repeat` times: rewards summed, discounts multiplied.

  The task's time limit is in seconds, so episodes keep their duration and have 1/repeat as
  many agent steps (the paper's control-frequency downsampling).
  """

  def __init__(self, environment, repeat: int):
    super().__init__(environment)
    if repeat < 1:
      raise ValueError(f"action_repeat must be an integer >= 1, got {repeat}")
    self._repeat = repeat

  def step(self, action):
    reward, discount = 0.0, 1.0
    for _ in range(self._repeat):
      timestep = self._environment.step(action)
      reward += timestep.reward * discount
      discount *= timestep.discount
      if timestep.last():
        break
    return timestep._replace(reward=reward, discount=discount)


class SparseReward(Wrapper):
  """r_sparse = clip(r - threshold, 0, 1 - threshold) / (1 - threshold)  (paper, appendix)."""

  def __init__(self, environment, threshold: float = 0.5):
    super().__init__(environment)
    if not 0.0 <= threshold < 1.0:
      raise ValueError(f"sparse threshold must be in [0, 1), got {threshold}")
    self._threshold = threshold

  def step(self, action):
    timestep = self._environment.step(action)
    t = self._threshold
    return timestep._replace(reward=float(np.clip(timestep.reward - t, 0.0, 1.0 - t) / (1.0 - t)))


class QuadraticActionPenalty(Wrapper):
  """r - scale * sum(|a|**power) / |A| on canonical actions in [-1, 1]: power 2 is the paper's
  minimum-energy (ME) cost (scale 0.5), power 1 its minimum-fuel (MF) cost."""

  def __init__(self, environment, scale: float = 0.5, power: int = 2):
    super().__init__(environment)
    if power not in (1, 2):
      raise ValueError(f"action penalty power must be 1 (|a|) or 2 (a^2), got {power!r}")
    self._scale = scale
    self._power = power

  def step(self, action):
    timestep = self._environment.step(action)
    a = np.abs(np.clip(np.asarray(action, np.float64), -1.0, 1.0)) ** self._power
    return timestep._replace(reward=timestep.reward - self._scale * float(np.mean(a)))


class ActionDifferencePenalty(Wrapper):
  """r - scale * sum((a_t - a_{t-1})**2) / |A|, with a_{t-1} appended to the observation.

  The previous action is zero at the start of an episode. Expects a flat observation.
  """

  def __init__(self, environment, scale: float = 0.5):
    super().__init__(environment)
    self._scale = scale
    self._num_actions = int(np.prod(environment.action_spec().shape))
    self._previous = np.zeros(self._num_actions, np.float32)
    base = environment.observation_spec()
    self._spec = specs.Array((base.shape[0] + self._num_actions,), np.float32, name="observation")

  def _augment(self, timestep):
    return timestep._replace(
        observation=np.concatenate([timestep.observation, self._previous]).astype(np.float32))

  def reset(self):
    self._previous = np.zeros(self._num_actions, np.float32)
    return self._augment(self._environment.reset())

  def step(self, action):
    a = np.clip(np.asarray(action, np.float32).reshape(-1), -1.0, 1.0)
    timestep = self._environment.step(action)
    penalty = self._scale * float(np.mean((a - self._previous) ** 2))
    self._previous = a
    return self._augment(timestep._replace(reward=timestep.reward - penalty))

  def observation_spec(self):
    return self._spec


class _ObservationDisturbance(Wrapper):
  """Base for disturbances of a flat observation; the reset observation passes through."""

  def __init__(self, environment, seed: Optional[int]):
    super().__init__(environment)
    self._rng = np.random.default_rng(seed)

  def _start(self, observation: np.ndarray) -> np.ndarray:
    return observation

  @abc.abstractmethod
  def _disturb(self, observation: np.ndarray) -> np.ndarray:
    """The observation the agent sees at this step."""

  def reset(self):
    timestep = self._environment.reset()
    return timestep._replace(observation=self._start(timestep.observation.copy()))

  def step(self, action):
    timestep = self._environment.step(action)
    return timestep._replace(observation=self._disturb(timestep.observation.copy()))


class ObservationNoise(_ObservationDisturbance):
  """Additive white Gaussian noise with standard deviation `stddev` (paper: 0.3)."""

  def __init__(self, environment, stddev: float, seed=None):
    super().__init__(environment, seed)
    self._stddev = stddev

  def _add(self, observation):
    noise = self._rng.normal(0.0, self._stddev, observation.shape)
    return (observation + noise).astype(np.float32)

  _start = _add
  _disturb = _add


class ObservationDelay(_ObservationDisturbance):
  """The observation at step t is the undelayed one at t - delay (the reset one before that)."""

  def __init__(self, environment, delay: int, seed=None):
    super().__init__(environment, seed)
    if delay < 1:
      raise ValueError(f"observation delay must be >= 1 step, got {delay}")
    self._buffer = collections.deque(maxlen=delay + 1)

  def _start(self, observation):
    self._buffer.clear()
    self._buffer.extend([observation] * self._buffer.maxlen)
    return observation

  def _disturb(self, observation):
    self._buffer.append(observation)
    return self._buffer[0]


class _IntermittentSensors(_ObservationDisturbance):
  """Each healthy sensor fails with `probability` per step and stays failed for `duration` steps."""

  def __init__(self, environment, probability: float, duration: int, seed=None):
    super().__init__(environment, seed)
    if not 0.0 <= probability <= 1.0 or duration < 1:
      raise ValueError(
          f"need 0 <= probability <= 1 and duration >= 1, got {probability}, {duration}")
    self._probability = probability
    self._duration = duration

  def _start(self, observation):
    self._remaining = np.zeros(observation.shape, np.int64)
    self._last = observation.copy()  # what each sensor reported on the previous step
    return observation

  @abc.abstractmethod
  def _failed_value(self, held: np.ndarray) -> np.ndarray:
    """What a failed sensor reads, given what it reported last."""

  def _disturb(self, observation):
    healthy = self._remaining == 0
    onset = healthy & (self._rng.random(observation.shape) < self._probability)
    self._remaining[onset] = self._duration
    failed = self._remaining > 0
    out = np.where(failed, self._failed_value(self._last), observation).astype(np.float32)
    self._remaining[failed] -= 1
    self._last = np.where(failed, self._last, out)
    return out


class StuckSensors(_IntermittentSensors):
  """A failed sensor stops updating: it repeats its last reading (paper: p 0.05, 5 steps)."""

  def _failed_value(self, held):
    return held


class DroppedSensors(_IntermittentSensors):
  """A failed sensor reads zero (paper: p 0.05, 5 steps)."""

  def _failed_value(self, held):
    return np.zeros_like(held)
