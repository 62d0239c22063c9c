"""Reverb replay for sequences: the table, the adder and the dataset that yields `SequenceBatch`.

The only module besides `distributed` and the builder that imports Reverb, TensorFlow or Acme.
"""
from __future__ import annotations

import collections
import queue
import threading
import time
from typing import Callable, Optional

import numpy as np
import reverb
import tree
from acme import specs as acme_specs
from acme.adders import reverb as adders
from acme.datasets import reverb as acme_datasets
from dm_env import specs

from bangbang_acme.agents.base import SequenceBatch
from bangbang_acme.config import ReplayConfig

# The table's name when none is given (tests, benchmarks); a run's is its agent's (`table`).
TABLE = "sequences"
# With `on_wait`, a writer waits for the server in slices this long, calling it in between;
# after STALL_SECONDS of slices in a row it gives up with an error.
WAIT_SLICE_MS = 100
STALL_SECONDS = 600.0
EXTRAS_SPEC = {"log_prob": specs.Array((), np.float32), "mask": specs.Array((), np.float32)}


def environment_spec(environment) -> acme_specs.EnvironmentSpec:
  return acme_specs.make_environment_spec(environment)


def make_tables(env_spec: acme_specs.EnvironmentSpec, config: ReplayConfig,
                sequence_length: int, batch_size: int, limiter=None, table: str = TABLE,
                queue_size: Optional[int] = None) -> list:
  """The sequence table: uniform replay under the `SampleToInsertRatio` limiter (`limiter`
  replaces it; benchmarks relax it), or with `queue_size`, a queue (on-policy: each item
  sampled once, in order; inserts wait while it is full)."""
  signature = adders.SequenceAdder.signature(env_spec, EXTRAS_SPEC,
                                             sequence_length=sequence_length)
  if queue_size is not None:
    return [reverb.Table.queue(name=table, max_size=queue_size, signature=signature)]
  limiter = limiter or reverb.rate_limiters.SampleToInsertRatio(
      samples_per_insert=config.samples_per_insert, min_size_to_sample=config.min_replay_size,
      error_buffer=config.rate_limiter_buffer(batch_size))
  return [reverb.Table(name=table, sampler=reverb.selectors.Uniform(),
                       remover=reverb.selectors.Fifo(), max_size=config.max_replay_size,
                       rate_limiter=limiter, signature=signature)]


def make_adder(client: reverb.Client, sequence_length: int, config: ReplayConfig,
               kind: str = "own", table: str = TABLE,
               on_wait: Optional[Callable[[], None]] = None):
  """The actors' writer into `table`: `SequenceWriter` ('own') or Acme's `SequenceAdder`
  ('acme'); both write the same items (tests/test_replay.py compares them). `on_wait`: see
  `SequenceWriter` (ours only)."""
  period = config.period(sequence_length)
  if kind == "own":
    return SequenceWriter(client, sequence_length, period, config.max_in_flight_items, table,
                          on_wait=on_wait)
  if kind != "acme":
    raise ValueError(f"adder kind must be 'own' or 'acme', got {kind!r}")
  if on_wait is not None:
    raise ValueError("on_wait needs the 'own' adder (Acme's blocks without a callback)")
  return adders.SequenceAdder(client=client, sequence_length=sequence_length, period=period,
                              priority_fns={table: None},
                              max_in_flight_items=config.max_in_flight_items)


class SequenceWriter:
  """Sequences of `sequence_length` steps every `period` steps into `TABLE`, each step written
  once (Acme's adder appends a step in two halves) and each item made of column slices.

  The items are Acme's `SequenceAdder`'s with its default end of episode (zero padding): step t
  holds (o_t, a_t, r_t, d_t, first?, extras_t); the episode's last observation o_T gets zero
  action, reward, discount and extras; then all-zero steps pad the last item to full length.
  `tests/test_replay.py` checks the items against Acme's, field by field.

  Steps go to the C++ writer of Reverb's `TrajectoryWriter` as flat lists, and this class keeps
  the column references itself: the Python wrapper's per-step structure handling was most of
  the cost of writing (`bench/actor.py`). Reverb is pinned (../shared/stack), and the private
  attribute is checked when the writer is made.

  `on_wait`: a writer whose thread also samples (the single-process runner steps its learner
  from the actor's loop) must not block on the server: an insert that the rate limiter holds
  back until more samples are taken would wait forever for a sample this thread never makes.
  With `on_wait`, every wait for the server (the in-flight limit after an item, the flush at an
  episode's end) runs in slices of `WAIT_SLICE_MS` with `on_wait()` between them, where the
  caller takes the samples that are due. Set it to None to wait plainly (e.g. at a stop).
  """

  def __init__(self, client: reverb.Client, sequence_length: int, period: int,
               max_in_flight_items: int, table: str = TABLE,
               on_wait: Optional[Callable[[], None]] = None):
    self.on_wait = on_wait
    self._client = client
    self._length, self._period = sequence_length, period
    self._max_in_flight = max_in_flight_items
    self._table = table
    self._writer = None
    self._columns = None   # per column, the references of the last `sequence_length` steps
    self._pending = None   # (observation, start_of_episode) of the step not yet written
    self._steps = 0        # steps of this episode written so far
    self.items = 0         # items created (sent or in flight), for a runner that counts them

  def add_first(self, timestep):
    if not timestep.first():
      raise ValueError("add_first needs the episode's first timestep (timestep.first())")
    if self._writer is None:
      self._writer = self._client.trajectory_writer(num_keep_alive_refs=self._length + 1)
      if not hasattr(self._writer, "_writer"):
        raise RuntimeError("this Reverb's TrajectoryWriter has no C++ writer at ._writer; "
                           "use replay.make_adder(..., kind='acme')")
    self._pending, self._steps = (timestep.observation, True), 0

  def add(self, action, next_timestep, extras):
    if self._pending is None:
      raise ValueError("add_first must be called before add")
    observation, first = self._pending
    step = [observation, action, next_timestep.reward, next_timestep.discount, first,
            extras["log_prob"], extras["mask"]]  # the order of `Trajectory` flattened
    self._append(step)
    if self._steps >= self._length and (self._steps - self._length) % self._period == 0:
      self._create_item()
    if not next_timestep.last():
      self._pending = (next_timestep.observation, False)
      return
    zeros = [np.zeros_like(np.asarray(x)) for x in step]
    self._append([next_timestep.observation] + zeros[1:])
    delta = self._length - self._steps
    if delta < 0:
      delta = (self._period + delta) % self._period
    for _ in range(delta):
      self._append(zeros)
    self._create_item()
    self.reset()

  def _append(self, flat_step):
    """One step, columns in the order of `Trajectory` flattened (extras: log_prob, mask)."""
    references = self._writer._writer.Append(flat_step)
    if self._columns is None:
      self._columns = [collections.deque(maxlen=self._length) for _ in references]
    for column, reference in zip(self._columns, references):
      column.append(reference)
    self._steps += 1

  def _create_item(self):
    self._writer._writer.CreateItem(self._table, 1.0, [list(c) for c in self._columns],
                                    [False] * len(self._columns))
    self.items += 1
    self._flush(self._max_in_flight)

  def _flush(self, pending: int):
    """Waits until at most `pending` items are unconfirmed (in slices, with `on_wait`)."""
    if self.on_wait is None:
      self._writer.flush(pending)
      return
    since = time.monotonic()
    while True:
      try:
        self._writer.flush(pending, timeout_ms=WAIT_SLICE_MS)
        return
      except reverb.errors.DeadlineExceededError:
        if time.monotonic() - since > STALL_SECONDS:
          raise RuntimeError(
              f"the replay server has held this writer's items in table {self._table!r} for "
              f"{STALL_SECONDS:.0f} s while samples were due: the learner's schedule and the "
              "table's rate limiter disagree (check replay.samples_per_insert and "
              "replay.error_buffer)") from None
        self.on_wait()

  def reset(self, timeout_ms=None):
    """Ends the episode: a later `add_first` starts a new one (a cut-off episode's steps never
    join it). Waits for the episode's items (as `_flush`, or at most `timeout_ms`: Reverb's
    DeadlineExceededError, the episode ended all the same)."""
    if self._writer is not None:
      if timeout_ms is None:
        self._flush(0)  # so that end_episode, which cannot call on_wait, finds nothing pending
      self._writer.end_episode(clear_buffers=True, timeout_ms=timeout_ms)
    if self._columns is not None:
      for column in self._columns:
        column.clear()
    self._pending, self._steps = None, 0

  def close(self, timeout_ms: int = 10_000):
    if self._writer is not None:
      try:
        self._writer.flush(0, timeout_ms=timeout_ms)
      finally:
        self._writer.close()
        self._writer = None


def close_adder(adder, timeout_ms: int = 10_000):
  """Flushes and closes the adder's trajectory writer now, as Acme's adder does when it is
  garbage-collected. A Reverb server stopped while a writer's stream is open waits ~2.5 s for
  it; stopped after this, it stops at once."""
  if isinstance(adder, SequenceWriter):
    adder.close(timeout_ms)
    return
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


class QueueIterator:
  """Yields `SequenceBatch`es (numpy) of the next `batch_size` items of a Reverb queue, taken
  in Python with Reverb's own sampler, no tf.data: an on-policy learner's batch exists only once
  its last item is in, and the actors wait for the update it makes, so nothing arrives after it
  to push it through a pipeline. A tf.data pipeline (an interleave and a prefetch, each its own
  thread) once held such a finished batch and never handed it on: a local PPO run on
  finger:spin hung at its 250th batch with every item of the queue sampled (the server's
  insert and sample counts both 16000) and the learner waiting. Each item is taken once, in
  the queue's order; a batch asks for exactly its own items.

  Reverb's sampler waits for items without a timeout, and goes on waiting when the server is
  gone (killed, or its machine lost). So it samples in a thread while this one asks the server
  for its info every `check_seconds`; a server that does not answer within that is an error
  that says so, and the sampler is cancelled (as it is when the wait is interrupted)."""

  def __init__(self, server_address: str, batch_size: int, table: str,
               check_seconds: float = 30.0):
    self._client = reverb.Client(server_address)
    self._address = server_address
    self._table = table
    self._batch_size = batch_size
    self._check_seconds = check_seconds
    self._signature = None

  def __iter__(self):
    return self

  def close(self):
    self._client = None

  def _check_server(self):
    try:
      return self._client.server_info(timeout=max(1, int(round(self._check_seconds))))
    except Exception as e:  # DeadlineExceededError, or a connection error
      raise RuntimeError(
          f"the replay server at {self._address} did not answer within "
          f"{self._check_seconds:g} s while the learner waited for table {self._table!r}'s next "
          f"{self._batch_size} items ({type(e).__name__}: {e}): it has stopped or is "
          "unreachable. Restart the run with --resume; it continues from its last checkpoint."
      ) from None

  def __next__(self) -> SequenceBatch:
    if self._signature is None:
      self._signature = self._check_server()[self._table].signature
    # reverb.Client.sample makes this sampler too, but keeps it out of reach: this one can be
    # cancelled (Close) when the wait ends without the batch.
    sampler = self._client._client.NewSampler(self._table, self._batch_size, 1)
    result = queue.Queue(maxsize=1)

    def take():
      try:
        result.put([sampler.GetNextTrajectory() for _ in range(self._batch_size)])
      except BaseException as e:  # cancelled, or the server's error: handed to the caller
        result.put(e)

    threading.Thread(target=take, name="queue-sampler", daemon=True).start()
    samples = None
    try:
      while samples is None:
        try:
          samples = result.get(timeout=self._check_seconds)
        except queue.Empty:
          self._check_server()
    finally:
      if samples is None:
        sampler.Close()
    if isinstance(samples, BaseException):
      raise samples
    # Each sample: key, probability, table size, priority, then the item's flat columns.
    items = [tree.unflatten_as(self._signature, list(sample[4:])) for sample in samples]
    return _to_batch(_Sample(tree.map_structure(lambda *x: np.stack(x), *items)))


class _Sample(collections.namedtuple("_Sample", "data")):
  """A stacked batch where `_to_batch` expects a Reverb sample."""


class BatchIterator:
  """Yields `SequenceBatch`es (numpy) from a Reverb dataset that samples ahead in TensorFlow.

  A dataset that ends (Reverb's sampler timed out, or the server went away) is an error that
  says so, never a silent `StopIteration` that would end a learner's loop.
  """

  def __init__(self, server_address: str, batch_size: int, prefetch_size: int,
               steps_per_update: int = 1, table: str = TABLE):
    self._table = table
    dataset = acme_datasets.make_reverb_dataset(
        server_address=server_address, batch_size=batch_size, table=table,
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
          f"the replay dataset ended: table {self._table!r} gave no samples before Reverb's timeout, "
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
