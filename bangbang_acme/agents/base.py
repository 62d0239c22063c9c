"""What a runner needs from an agent (Acme's builder role): one `Agent` object per algorithm.

The runners (single-process and Launchpad), the nodes, the run API, checkpoints and studies
only call these methods, so an algorithm is one package under `bangbang_acme/agents/<name>/`
whose `AGENT` implements them:

- `config_class`: the agent's section of the experiment config (`[<name>]` in TOML);
- `sequence_length`, `batch_size`, `steps_per_update`: what replay and the learner loop need;
  `on_policy` (and `queue_size`): a queue instead of a replay table; `table`: the table's name (each item is a sequence of `SequenceBatch` steps, the
  extras the adder writes being the behaviour log-probability and the real-step mask);
- `make_networks`: the policy (the actors' forward pass, numpy twin included) and critics;
- `init_state` and `update_step`: the training state (a pytree with `policy_params`,
  `critic_params` and `steps`, which checkpoints hold) and one pure update
  (state, batch) -> (state, metrics), by default from the agent's `learning_module`;
  `bangbang_acme.agents.learner.Learner` runs them;
- `smoke_overrides`: config overrides that make a run tiny, for smoke tests and studies.
"""
from __future__ import annotations

import abc
import functools
import importlib
from typing import Callable, NamedTuple


class SequenceBatch(NamedTuple):
  """Replay sequences; `mask` is 1 on real transitions (0 on the zero steps that pad an
  episode's end). B sequences of T steps, O observation and D action sizes."""
  observation: object  # [B, T, O]
  action: object       # [B, T, D]
  reward: object       # [B, T]
  discount: object     # [B, T]  environment discount d_t (the agent applies γ)
  log_prob: object     # [B, T]  behaviour log μ(a_t|o_t), stored by the actor
  mask: object         # [B, T]


class Agent(abc.ABC):
  name: str = ""
  config_class: type = type(None)
  table: str = ""
  learning_module: str = ""  # e.g. "bangbang_acme.agents.mpo.learning"
  smoke_overrides: tuple = ()
  # On-policy agents' table is a queue: each item sampled once, in the order written, and
  # actors wait while it holds `queue_size` items. Off-policy ones replay uniformly under the
  # samples-per-insert rate limiter of the `replay` section.
  on_policy: bool = False

  def queue_size(self, section) -> int:
    raise NotImplementedError(f"{self.name} is off-policy: it has no queue")

  def section(self, config):
    """This agent's section of an `ExperimentConfig`."""
    return getattr(config, self.name)

  def sequence_length(self, section) -> int:
    return section.sequence_length

  def batch_size(self, section) -> int:
    return section.batch_size

  def steps_per_update(self, section) -> int:
    return getattr(section, "steps_per_update", 1)

  @abc.abstractmethod
  def make_networks(self, config, action_minimum, action_maximum, observation_size: int):
    """`networks.Networks` for the experiment config's head and network section."""

  def _learning(self):
    """The agent's learning module (`learning_module`): `make_optimizers(section)`,
    `init_training_state(networks, section, optimizers, key)` and
    `sgd_step(networks, section, optimizers, state, batch)`."""
    return importlib.import_module(self.learning_module)

  def init_state(self, networks, section, key):
    """The initial training state (a NamedTuple of arrays)."""
    learning = self._learning()
    return learning.init_training_state(networks, section, learning.make_optimizers(section),
                                        key)

  def update_step(self, networks, section) -> Callable:
    """A pure (state, SequenceBatch) -> (state, metrics), to be jitted; with
    `steps_per_update` K > 1 the learner runs K of them under one scan (`learner.fused`)."""
    learning = self._learning()
    return functools.partial(learning.sgd_step, networks, section,
                             learning.make_optimizers(section))

  def make_learner(self, networks, section, iterator, *, seed: int = 0, logger=None,
                   counter=None, log_seconds: float = 0.0):
    from bangbang_acme.agents import learner
    import jax
    return learner.Learner(self.init_state(networks, section, jax.random.PRNGKey(seed)),
                           self.update_step(networks, section), iterator,
                           steps_per_update=self.steps_per_update(section), logger=logger,
                           counter=counter, log_seconds=log_seconds,
                           publish_latest=self.on_policy)
