"""The episode loop: one for the single-process runner, the distributed actors, the evaluator and
the run API's rollouts.

`run_episode(environment, actor)` acts until the episode ends (or `should_stop()`); a learning
actor also records each step into replay (`observe`) and refreshes its parameters (`update`).
`on_step` runs after every step (the single-process runner steps its learner there);
`record(timestep, action, next_timestep)` sees every transition (rollouts keep them);
`observers` (Acme's EnvironmentLoop observers, here only what the runs need: each one's
`on_episode_end(episode)` after an episode that reached its last step) carry side effects of
episodes that a task asks for (`environments.episode_observers`), so no runner special-cases a
task.
"""
from __future__ import annotations

import dataclasses
from typing import Callable, Optional, Protocol, Sequence

import numpy as np


@dataclasses.dataclass
class Episode:
  steps: int
  episode_return: float
  finished: bool  # reached the environment's last step (not stopped early)


class Observer(Protocol):
  def on_episode_end(self, episode: Episode) -> None: ...


def run_episode(environment, actor, *, learning: bool = False,
                should_stop: Callable[[], bool] = lambda: False,
                on_step: Optional[Callable[[], None]] = None,
                record: Optional[Callable] = None,
                observers: Sequence[Observer] = ()) -> Episode:
  timestep = environment.reset()
  if learning:
    actor.observe_first(timestep)
  steps, episode_return = 0, 0.0
  while not timestep.last() and not should_stop():
    action = actor.select_action(timestep.observation)
    next_timestep = environment.step(action)
    if record is not None:
      record(timestep, action, next_timestep)
    if learning:
      actor.observe(action, next_timestep)
      actor.update()
    timestep = next_timestep
    steps += 1
    episode_return += timestep.reward
    if on_step is not None:
      on_step()
  episode = Episode(steps, float(episode_return), bool(timestep.last()))
  if episode.finished:
    for observer in observers:
      observer.on_episode_end(episode)
  return episode


def evaluate(environment, actor, episodes: int) -> tuple[float, float]:
  """Mean and std of the return over `episodes` episodes of `actor` (not learning)."""
  returns = [run_episode(environment, actor).episode_return for _ in range(episodes)]
  return float(np.mean(returns)), float(np.std(returns))


def evaluation_row(environment, evaluators: dict) -> dict:
  """{prefix + 'return_mean', prefix + 'return_std'} for each {prefix: (actor, episodes)}, in
  order, each actor updated first (`builder.make_evaluators`: the later ones act with the
  parameters the first one fetched)."""
  row = {}
  for prefix, (actor, episodes) in evaluators.items():
    actor.update(wait=True)
    row[prefix + "return_mean"], row[prefix + "return_std"] = evaluate(
        environment, actor, episodes)
  return row
