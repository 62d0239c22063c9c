"""DeepMind Control Suite tasks for bang-bang RL: `make_environment('walker:walk', seed=0)`."""
from bangbang_acme.environments.suite import (EnvironmentOptions, PAPER_ACTION_REPEAT,
                                              PAPER_DISTURBANCES, available_tasks,
                                              make_environment, parse_task)
from bangbang_acme.environments.wrappers import NonFiniteError


def episode_observers(environment, run_dir: str, label: str, resume: bool) -> list:
  """The episode loop's observers that the environment's task asks for (a task with state to
  keep across a run's stops defines `episode_observers(run_dir, label, resume)`; e.g. the
  point-mass visits); none for the others. The runners call this for every task alike."""
  task = getattr(environment, "task", None)
  make = getattr(task, "episode_observers", None)
  return list(make(run_dir, label, resume)) if make is not None else []
