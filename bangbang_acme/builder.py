"""The builder: the one place that turns an `ExperimentConfig` into objects.

Environments, networks, replay tables, adder, dataset iterator, learner, actor and evaluator are
made here for the single-process runner and (later) for the Launchpad program alike.
"""
from __future__ import annotations

import os

import numpy as np

from bangbang_acme import acting, checkpoint, learning, networks as networks_lib
from bangbang_acme.environments import make_environment
from bangbang_acme.experiment import ExperimentConfig

# The evaluator's environment seeds differ from every actor's.
EVALUATION_SEED_OFFSET = 1_000_003


def make_env(config: ExperimentConfig, seed_offset: int = 0):
  return make_environment(config.task, seed=config.seed + seed_offset,
                          options=config.environment)


def make_networks(config: ExperimentConfig, environment) -> networks_lib.MPONetworks:
  spec = environment.action_spec()
  return networks_lib.make_networks(
      np.broadcast_to(spec.minimum, spec.shape), np.broadcast_to(spec.maximum, spec.shape),
      environment.observation_spec().shape[0], config.head,
      policy_layer_sizes=config.network.policy_layer_sizes,
      critic_layer_sizes=config.network.critic_layer_sizes,
      init_scale=config.network.init_scale, min_scale=config.network.min_scale,
      clip_critic_actions=config.network.clip_critic_actions)


def make_tables(config: ExperimentConfig, environment):
  from bangbang_acme import replay
  return replay.make_tables(replay.environment_spec(environment), config.replay,
                            config.mpo.sequence_length, config.mpo.batch_size)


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


def make_adder(config: ExperimentConfig, client):
  from bangbang_acme import replay
  return replay.make_adder(client, config.mpo.sequence_length, config.replay)


def make_iterator(config: ExperimentConfig, server_address: str):
  from bangbang_acme import replay
  return replay.BatchIterator(server_address, config.mpo.batch_size, config.replay.prefetch_size,
                              config.mpo.steps_per_update)


def make_learner(config: ExperimentConfig, networks, iterator, logger=None, counter=None):
  return learning.Learner(networks, config.mpo, iterator, seed=config.seed, logger=logger,
                          counter=counter, log_seconds=config.learner_log_seconds)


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
