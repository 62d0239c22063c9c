"""The learner every agent runs: batches from replay into the agent's pure update step.

`Learner` has the interface of Acme's `core.Learner` and `core.VariableSource` (`step`,
`get_variables`, `save`, `restore`) without importing Acme (whose `core` imports Launchpad); the
replay layer registers it with Acme's ABCs.
"""
from __future__ import annotations

import dataclasses
import time
from typing import Callable, Iterator, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import optax

SKIPPED = "learner/skipped_steps"


@dataclasses.dataclass(frozen=True)
class Optimizers:
  """Adam for the policy and the critics (their gradients clipped to a global norm) and for
  the dual variables (MPO's temperature and multipliers, SAC's log temperature)."""
  policy: optax.GradientTransformation
  critic: optax.GradientTransformation
  dual: optax.GradientTransformation


def make_optimizers(max_gradient_norm: float, policy_learning_rate: float,
                    critic_learning_rate: float, dual_learning_rate: float) -> Optimizers:
  clip = optax.clip_by_global_norm(max_gradient_norm)
  return Optimizers(policy=optax.chain(clip, optax.adam(policy_learning_rate)),
                    critic=optax.chain(clip, optax.adam(critic_learning_rate)),
                    dual=optax.adam(dual_learning_rate))


def fused(update: Callable) -> Callable:
  """K updates under one `lax.scan`; batches carry a leading axis K. Metrics are K-step means,
  except a skipped-step count (the latest)."""
  def step(state, batches):
    state, metrics = jax.lax.scan(update, state, batches)
    skipped = metrics.pop(SKIPPED, None)
    metrics = jax.tree_util.tree_map(jnp.mean, metrics)
    if skipped is not None:
      metrics[SKIPPED] = skipped[-1]
    return state, metrics
  return step


class Learner:
  """Pulls batches from an iterator and applies an agent's update step to its state.

  state: the agent's initial training state (a pytree with `policy_params`, `critic_params`
  and `steps`); update: a pure (state, batch) -> (state, metrics), jitted here (with
  `steps_per_update` K > 1 it runs K of them under one `lax.scan`, `fused`).
  iterator: yields `SequenceBatch`es (with a leading axis K when K > 1). logger: anything with `write(dict)`; counter: anything with
  `increment(**counts) -> dict` (Acme's `Counter`).

  Logging and counting go through a time filter (as Acme's learners do): metrics are fetched
  from the device, the counter is incremented and a log row written at most every
  `log_seconds` (and on the first step and at `flush()`); 0 means every step. In between, a
  step dispatches its update and returns without waiting for it. After each step the policy
  parameters of the step before (already computed) are copied to host memory:
  `get_variables(['policy'])` returns that copy, so an actor's fetch never waits for the
  device or contends with the update in flight. With `publish_latest` (on-policy agents,
  whose step is a whole update on a batch of fresh trajectories) the copy is of the step just
  taken: the actors' next batch then comes from the current policy, as PPO's clipping assumes.
  """

  def __init__(self, state, update: Callable, iterator: Iterator, *, steps_per_update: int = 1,
               logger=None, counter=None, log_seconds: float = 0.0,
               publish_latest: bool = False):
    self._iterator = iterator
    self._logger = logger
    self._counter = counter
    self._log_seconds = log_seconds
    self._steps_per_update = steps_per_update
    self._state = state
    self._sgd = jax.jit(fused(update) if steps_per_update > 1 else update)
    self._last_log: Optional[float] = None
    self._steps_since_log = 0
    self._metrics = None
    self._published = jax.device_get(self._state.policy_params)
    self._publish_latest = publish_latest

  def step(self):
    """One update. Returns the metrics when it logged them, else None."""
    batch = next(self._iterator)
    previous = self._state
    self._state, self._metrics = self._sgd(self._state, batch)
    self._steps_since_log += self._steps_per_update
    # The previous step's output is ready (this step's inputs): copying it does not wait. An
    # on-policy learner publishes this step's instead (it waits): its next batch must come from
    # the policy it has now, not the one an update before.
    self._published = jax.device_get(
        self._state.policy_params if self._publish_latest else previous.policy_params)
    now = time.time()
    if self._last_log is None or now - self._last_log >= self._log_seconds:
      return self._write(now)
    return None

  def flush(self):
    """Counts and logs the steps since the last row (call before a checkpoint or at stop)."""
    if self._steps_since_log and self._metrics is not None:
      return self._write(time.time())
    return None

  def _write(self, now: float) -> dict:
    metrics = jax.device_get(self._metrics)
    # Always present (NaN on the first row): a CSV log's columns are fixed by its first row.
    metrics["learner/sgd_steps_per_second"] = (
        float("nan") if self._last_log is None
        else self._steps_since_log / max(now - self._last_log, 1e-9))
    self._last_log = now
    metrics["learner_steps"] = int(self._state.steps)  # the x axis of the learner's logs
    if self._counter is not None:
      metrics.update(self._counter.increment(learner_steps=self._steps_since_log))
    self._steps_since_log = 0
    if self._logger is not None:
      self._logger.write({name: v if isinstance(v, int) else float(np.asarray(v))
                          for name, v in metrics.items()})
    return metrics

  def publish(self):
    """Makes `get_variables` return the current policy (waits for the last step), e.g. before
    an evaluation that should be of exactly the parameters a checkpoint will hold."""
    self._published = jax.device_get(self._state.policy_params)

  def get_variables(self, names: Sequence[str]) -> list:
    """Host (numpy) copies: the policy as of the previous step, the critic as of now."""
    unknown = [n for n in names if n not in ("policy", "critic")]
    if unknown:
      raise KeyError(f"unknown variables {unknown}; this learner has ['critic', 'policy']")
    return [self._published if n == "policy" else jax.device_get(self._state.critic_params)
            for n in names]

  @property
  def state(self):
    return self._state

  def save(self):
    return self._state

  def restore(self, state):
    self._state = jax.tree_util.tree_map(jnp.asarray, state)
    self._published = jax.device_get(self._state.policy_params)
