"""DeepMind Control Suite tasks for bang-bang RL: `make_environment('walker:walk', seed=0)`."""
from bangbang_acme.environments.suite import (EnvironmentOptions, PAPER_ACTION_REPEAT,
                                              PAPER_DISTURBANCES, available_tasks,
                                              make_environment, parse_task)
from bangbang_acme.environments.wrappers import NonFiniteError
