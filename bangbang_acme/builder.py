"""The builder: the one place that turns an `ExperimentConfig` into objects.

Environments, networks, replay tables, adder, dataset iterator, learner, actor and evaluator are
made here for the single-process runner and for the Launchpad program alike. What depends on the
algorithm comes from the config's agent (`config.agent_object`, an `agents.base.Agent`).
"""
from __future__ import annotations

import os

import numpy as np

from bangbang_acme import acting, checkpoint
from bangbang_acme.environments import make_environment
from bangbang_acme.experiment import ExperimentConfig

# The evaluator's environment seeds differ from every actor's.
EVALUATION_SEED_OFFSET = 1_000_003


def make_env(config: ExperimentConfig, seed_offset: int = 0):
  return make_environment(config.task, seed=config.seed + seed_offset,
                          options=config.environment)


def make_networks(config: ExperimentConfig, environment):
  """The agent's `networks.Networks` for the environment's observation and action specs."""
  spec = environment.action_spec()
  return config.agent_object.make_networks(
      config, np.broadcast_to(spec.minimum, spec.shape), np.broadcast_to(spec.maximum, spec.shape),
      environment.observation_spec().shape[0])


def sequence_length(config: ExperimentConfig) -> int:
  """Steps per replay item (the agent's)."""
  return config.agent_object.sequence_length(config.agent_config)


def batch_size(config: ExperimentConfig) -> int:
  return config.agent_object.batch_size(config.agent_config)


def steps_per_update(config: ExperimentConfig) -> int:
  """SGD steps per `Learner.step()`."""
  return config.agent_object.steps_per_update(config.agent_config)


def table_name(config: ExperimentConfig) -> str:
  return config.agent_object.table


def on_policy(config: ExperimentConfig) -> bool:
  return config.agent_object.on_policy


def sampling(config: ExperimentConfig) -> tuple:
  """(items before the first sample, samples per inserted item) the learner keeps to: the
  replay section's, or (0, 1) for an on-policy agent's queue (each item once, at once)."""
  if on_policy(config):
    return 0, 1.0
  return config.replay.min_replay_size, config.replay.samples_per_insert


def make_tables(config: ExperimentConfig, environment, limiter=None):
  from bangbang_acme import replay
  queue = (config.agent_object.queue_size(config.agent_config) if on_policy(config) else None)
  return replay.make_tables(replay.environment_spec(environment), config.replay,
                            sequence_length(config), batch_size(config), limiter=limiter,
                            table=table_name(config), queue_size=queue)


def make_replay_checkpointer(config: ExperimentConfig, run_dir: str):
  """Reverb's checkpointer at a fixed path in the run directory (it loads what is there when the
  server starts, and keeps only the newest complete checkpoint), or None if disabled."""
  if not config.replay.checkpoint:
    return None
  import reverb
  return reverb.checkpointers.DefaultCheckpointer(os.path.join(run_dir, "replay"))


def make_replay_server(config: ExperimentConfig, environment, run_dir: str, port=None):
  """A Reverb server with the experiment's table on `port` (None: a free one), restored from
  the run directory's replay checkpoint if there is one. Both runners make it here."""
  import reverb
  try:
    return reverb.Server(make_tables(config, environment), port=port,
                         checkpointer=make_replay_checkpointer(config, run_dir))
  except Exception as e:  # Reverb raises RuntimeError / ValueError from C++
    raise checkpoint.CheckpointError(
        f"the replay checkpoint in {os.path.join(run_dir, 'replay')} does not load ({e}). "
        "Move that folder away to resume with an empty replay table.") from None


def make_adder(config: ExperimentConfig, client, kind: str = "own", on_wait=None):
  from bangbang_acme import replay
  return replay.make_adder(client, sequence_length(config), config.replay, kind,
                           table=table_name(config), on_wait=on_wait)


def make_iterator(config: ExperimentConfig, server_address: str):
  """The learner's batches: an on-policy agent's queue through `replay.QueueIterator` (each
  item once, none fetched ahead), a replay table through tf.data, sampling ahead."""
  from bangbang_acme import replay
  if on_policy(config):
    return replay.QueueIterator(server_address, batch_size(config), table=table_name(config))
  return replay.BatchIterator(server_address, batch_size(config), config.replay.prefetch_size,
                              steps_per_update(config), table=table_name(config))


def make_learner(config: ExperimentConfig, networks, iterator, logger=None, counter=None):
  return config.agent_object.make_learner(
      networks, config.agent_config, iterator, seed=config.seed, logger=logger, counter=counter,
      log_seconds=config.learner_log_seconds)


def make_actor(config: ExperimentConfig, networks, variable_source, adder, actor_id: int = 0):
  return acting.Actor(networks, variable_source, seed=config.seed * 7919 + actor_id + 1,
                      adder=adder, variable_update_period=config.variable_update_period,
                      backend=config.actor_backend)


def make_evaluator_actor(config: ExperimentConfig, networks, variable_source,
                         greedy: bool = True):
  """The evaluator's actor: the policy's mode if `greedy`, else its samples."""
  return acting.Actor(networks, variable_source,
                      seed=config.seed + EVALUATION_SEED_OFFSET + (0 if greedy else 1),
                      evaluation=greedy, variable_update_period=1,
                      backend=config.actor_backend)


class _KeepsLastFetch:
  """A variable source that passes fetches on and keeps the last answer (`last`), so that a
  second evaluator can act with exactly the parameters the first one fetched."""

  def __init__(self, source):
    self._source = source
    self.last = None

  def get_variables(self, names):
    self.last = dict(zip(names, self._source.get_variables(names)))
    return [self.last[n] for n in names]


class _LastFetchOf:
  def __init__(self, keeper: _KeepsLastFetch):
    self._keeper = keeper

  def get_variables(self, names):
    return [self._keeper.last[n] for n in names]


def make_evaluators(config: ExperimentConfig, networks, variable_source) -> dict:
  """{column prefix: (actor, episodes)} for `loops.evaluation_row`: the greedy policy under
  '' (return_mean), and, if `config.eval_sampled_episodes`, the sampled one under 'sampled_',
  acting with the parameters the greedy one fetched last (so both see the same policy)."""
  keeper = _KeepsLastFetch(variable_source)
  evaluators = {"": (make_evaluator_actor(config, networks, keeper), config.eval_episodes)}
  if config.eval_sampled_episodes:
    evaluators["sampled_"] = (
        make_evaluator_actor(config, networks, _LastFetchOf(keeper), greedy=False),
        config.eval_sampled_episodes)
  return evaluators
