"""Reverb replay for sequences: the table, the adder and the dataset that yields `SequenceBatch`.

The only module besides `distributed` and the builder that imports Reverb, TensorFlow or Acme.
"""
from __future__ import annotations

import numpy as np
import reverb
from acme import specs as acme_specs
from acme.adders import reverb as adders
from acme.datasets import reverb as acme_datasets
from dm_env import specs

from bangbang_acme.config import ReplayConfig
from bangbang_acme.learning import SequenceBatch

TABLE = "mpo_sequences"
EXTRAS_SPEC = {"log_prob": specs.Array((), np.float32), "mask": specs.Array((), np.float32)}


def environment_spec(environment) -> acme_specs.EnvironmentSpec:
  return acme_specs.make_environment_spec(environment)


def make_tables(env_spec: acme_specs.EnvironmentSpec, config: ReplayConfig,
                sequence_length: int, batch_size: int, limiter=None) -> list:
  """The sequence table; `limiter` replaces the `SampleToInsertRatio` one (benchmarks relax it)."""
  limiter = limiter or reverb.rate_limiters.SampleToInsertRatio(
      samples_per_insert=config.samples_per_insert, min_size_to_sample=config.min_replay_size,
      error_buffer=config.rate_limiter_buffer(batch_size))
  signature = adders.SequenceAdder.signature(env_spec, EXTRAS_SPEC,
                                             sequence_length=sequence_length)
  return [reverb.Table(name=TABLE, sampler=reverb.selectors.Uniform(),
                       remover=reverb.selectors.Fifo(), max_size=config.max_replay_size,
                       rate_limiter=limiter, signature=signature)]


def make_adder(client: reverb.Client, sequence_length: int, config: ReplayConfig):
  return adders.SequenceAdder(client=client, sequence_length=sequence_length,
                              period=config.period(sequence_length),
                              priority_fns={TABLE: None},
                              max_in_flight_items=config.max_in_flight_items)


def close_adder(adder, timeout_ms: int = 10_000):
  """Flushes and closes the adder's trajectory writer now, as Acme's adder does when it is
  garbage-collected. A Reverb server stopped while a writer's stream is open waits ~2.5 s for
  it; stopped after this, it stops at once."""
  writer = adder._ReverbAdder__writer  # Acme keeps it private; None until the first add
  if writer is not None:
    try:
      writer.flush(0, timeout_ms=timeout_ms)
    finally:
      writer.close()
      adder._ReverbAdder__writer = None


def _to_batch(sample) -> SequenceBatch:
  step = sample.data
  return SequenceBatch(observation=step.observation, action=step.action, reward=step.reward,
                       discount=step.discount, log_prob=step.extras["log_prob"],
                       mask=step.extras["mask"])


class BatchIterator:
  """Yields `SequenceBatch`es (numpy) from a Reverb dataset that samples ahead in TensorFlow.

  A dataset that ends (Reverb's sampler timed out, or the server went away) is an error that
  says so, never a silent `StopIteration` that would end a learner's loop.
  """

  def __init__(self, server_address: str, batch_size: int, prefetch_size: int,
               steps_per_update: int = 1):
    dataset = acme_datasets.make_reverb_dataset(
        server_address=server_address, batch_size=batch_size, table=TABLE,
        prefetch_size=prefetch_size, num_parallel_calls=1,
        max_in_flight_samples_per_worker=batch_size)
    self._numpy = dataset.as_numpy_iterator()
    self._stack = steps_per_update

  def __iter__(self):
    return self

  def _next_one(self) -> SequenceBatch:
    try:
      return _to_batch(next(self._numpy))
    except StopIteration:
      raise RuntimeError(
          f"the replay dataset ended: table {TABLE!r} gave no samples before Reverb's timeout, "
          "or the replay server stopped. Check that actors are inserting.") from None

  def close(self):
    """Drops the dataset, cancelling its sampling streams: a server stopped after this shuts
    down at once instead of waiting out gRPC's grace period for them."""
    self._numpy = None

  def __next__(self) -> SequenceBatch:
    if self._stack == 1:
      return self._next_one()
    batches = [self._next_one() for _ in range(self._stack)]
    return SequenceBatch(*[np.stack(x) for x in zip(*batches)])
