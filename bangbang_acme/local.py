"""Everything in one process: actor, in-process Reverb server, learner and evaluator.

The learner is stepped from the actor's loop so that samples keep pace with inserts at
`samples_per_insert` (Reverb's rate limiter enforces the same ratio, with slack).
"""
from __future__ import annotations

import signal
import sys
import time

from bangbang_acme import builder, loops, runs
from bangbang_acme.environments import episode_observers
from bangbang_acme.experiment import ExperimentConfig
from bangbang_acme.progress import Progress
from bangbang_acme.run_dir import RunLogger
from bangbang_acme.stopping import StopRequest

STOP_FLUSH_MS = 10_000  # at the stop, the most a writer waits for its last items


class _Stop:
  """Turns SIGINT/SIGTERM into a flag, so the loop ends at a step boundary."""

  def __init__(self):
    self.requested = False
    self._first = None  # time.monotonic() of the first signal
    self._previous = {sig: signal.signal(sig, self._handle)
                      for sig in (signal.SIGINT, signal.SIGTERM)}

  def restore(self):
    for sig, handler in self._previous.items():
      signal.signal(sig, handler)

  def _handle(self, signum, frame):
    del frame
    now = time.monotonic()
    if self.requested and now - self._first < StopRequest.REPEAT_SECONDS:
      return  # the same stop delivered twice (by a terminal and by a study that forwards it)
    if self.requested:  # a second Ctrl-C: stop now
      raise KeyboardInterrupt
    self.requested, self._first = True, now
    try:  # a handler that lands inside a write to stderr cannot write to it (RuntimeError)
      print(f"\n{signal.Signals(signum).name}: stopping after this step "
            "(checkpoint and logs are being written)", file=sys.stderr, flush=True)
    except (RuntimeError, OSError, ValueError):
      pass


class _Schedule:
  """When to step the learner so that samples keep pace with inserts at `samples_per_insert`.

  It starts from the replay table's own insert and sample counts (restored with the table from a
  replay checkpoint, zero for an empty table), never from the learner's restored step count:
  a resumed run without its replay would otherwise wait for samples that cannot exist.
  """

  def __init__(self, config: ExperimentConfig, client):
    self._client, self._table = client, builder.table_name(config)
    limiter = client.server_info()[self._table].rate_limiter_info
    self.items = limiter.insert_stats.completed
    self._sampled = limiter.sample_stats.completed
    self._per_call = builder.batch_size(config) * builder.steps_per_update(config)
    self._min_size, self._ratio = builder.sampling(config)

  def count_inserted(self, created: int):
    """The items the server has completed, asked only when the `created` items (the writer's
    count, an upper bound) would make a learner call due."""
    if self._due(created) >= self._per_call:
      limiter = self._client.server_info()[self._table].rate_limiter_info
      self.items = limiter.insert_stats.completed

  def _due(self, items: int) -> float:
    return max(0, items - self._min_size) * self._ratio - self._sampled

  def learner_calls_due(self) -> int:
    calls = max(0, int(self._due(self.items) // self._per_call))
    self._sampled += calls * self._per_call
    return calls


def run(config: ExperimentConfig, run_dir: str, *, resume: bool = False,
        checkpoint_minutes: float = 10.0, quiet: bool = False, tensorboard: bool = True) -> dict:
  """Trains until `config.num_env_steps`; returns the final counts and evaluation."""
  import reverb
  from bangbang_acme import replay

  saved = runs.prepare_run_dir(config, run_dir, resume)
  if resume:
    resumed = runs.checkpoint_counts(saved) if saved is not None else {}
    dropped = runs.trim_logs(run_dir, resumed.get("env_steps", 0), resumed.get("learner_steps", 0))
    if dropped and not quiet:
      print("resuming: dropped the log rows past the checkpoint "
            f"({runs.describe_dropped(dropped)})", file=sys.stderr)

  environment = builder.make_env(config)
  eval_environment = builder.make_env(config, builder.EVALUATION_SEED_OFFSET)
  networks = builder.make_networks(config, environment)
  server = builder.make_replay_server(config, environment, run_dir)
  address = f"localhost:{server.port}"
  client = reverb.Client(address)
  schedule = _Schedule(config, client)  # before the dataset starts sampling ahead
  # The writer's waits for the server step the learner (train_due): see SequenceWriter.
  adder = builder.make_adder(config, client, on_wait=lambda: train_due())
  logs = {name: RunLogger(run_dir, name, step, tensorboard) for name, step in (
      ("learner", "learner_steps"), ("actor", "env_steps"), ("evaluator", "env_steps"))}
  iterator = builder.make_iterator(config, address)
  learner = builder.make_learner(config, networks, iterator, logger=logs["learner"])
  actor = builder.make_actor(config, networks, learner, adder)
  evaluators = builder.make_evaluators(config, networks, learner)
  counts = {"env_steps": 0, "episodes": 0, "learner_steps": 0}
  observers = episode_observers(environment, run_dir, "actor", resume=saved is not None)
  if saved is not None:
    counts.update({k: v for k, v in runs.checkpoint_counts(saved).items() if k in counts})
    learner.restore(saved.tree("learner", like=learner.state))
    actor.restore(saved.meta.get("actor", {}))  # a distributed run's has none
    actor.update(wait=True)
    size = client.server_info()[builder.table_name(config)].current_size
    print(f"resumed from {saved.path} at {counts['env_steps']} env steps, replay table of "
          f"{size} items", file=sys.stderr)

  # A learner step may sample only what the server already holds: below min_replay_size (or
  # for a queue, past its last item) the sample waits for an insert that this process, blocked
  # in it, never makes. So the schedule counts the items the server has completed, asked when
  # the items this writer created (an upper bound: inserts complete asynchronously, and an
  # item's last chunk goes with the next step) would make a learner call due. An estimate from
  # step counts ran ahead of the server by 3 items at min_replay_size and deadlocked.
  items_before = schedule.items
  stop = _Stop()
  start = last_ckpt = time.time()
  next_eval = (counts["env_steps"] // config.eval_every + 1) * config.eval_every
  last_eval = (float("nan"), float("nan"))
  progress = None if quiet else Progress(config.num_env_steps, counts["env_steps"])

  def save_checkpoint():
    learner.flush()
    runs.save_checkpoint(run_dir, learner.save(), config=config, counts=counts, runner="local",
                         actor=actor.save())
    runs.write_counter(run_dir, counts)  # what bangbang-launch --resume counts from
    if config.replay.checkpoint:
      client.checkpoint()

  def train_due():
    """The learner steps that the items the server has completed make due."""
    schedule.count_inserted(items_before + adder.items)
    for _ in range(schedule.learner_calls_due()):
      learner.step()
      counts["learner_steps"] += builder.steps_per_update(config)

  try:
    while counts["env_steps"] < config.num_env_steps and not stop.requested:
      episode_start = time.time()

      def on_step():
        counts["env_steps"] += 1
        train_due()
        if progress is not None:
          progress.update(counts["env_steps"], counts["learner_steps"], last_eval[0])

      episode = loops.run_episode(environment, actor, learning=True, on_step=on_step,
                                  should_stop=lambda: stop.requested, observers=observers)
      schedule.count_inserted(items_before + adder.items)
      if episode.finished:
        counts["episodes"] += 1
        logs["actor"].write({
            "env_steps": counts["env_steps"], "episodes": counts["episodes"],
            "episode_return": episode.episode_return,
            "steps_per_second": episode.steps / max(time.time() - episode_start, 1e-9)})
      due_eval = counts["env_steps"] >= min(next_eval, config.num_env_steps)
      if config.eval_episodes and due_eval:
        learner.publish()
        returns = loops.evaluation_row(eval_environment, evaluators)
        last_eval = (returns["return_mean"], returns["return_std"])
        logs["evaluator"].write({
            "env_steps": counts["env_steps"], "learner_steps": counts["learner_steps"],
            **returns, "time": time.time()})
        next_eval += config.eval_every
      if time.time() - last_ckpt > 60 * checkpoint_minutes:
        save_checkpoint()
        last_ckpt = time.time()
  finally:
    stop.restore()
    if progress is not None:
      progress.close()
    save_checkpoint()
    for log in logs.values():
      log.close()
    # The writer's and the dataset's streams end before the server goes, so it stops at once.
    # No learner step after the final checkpoint: items the rate limiter still holds back are
    # dropped (the replay checkpoint above is the table as trained).
    adder.on_wait = None
    try:
      adder.reset(timeout_ms=STOP_FLUSH_MS)
      replay.close_adder(adder, timeout_ms=STOP_FLUSH_MS)
    except reverb.errors.DeadlineExceededError:
      print("stop: the replay server still held some of the last items back (rate limiter); "
            "they were not inserted, as the replay checkpoint has it", file=sys.stderr)
    iterator.close()
    server.stop()
  result = dict(counts, eval_return_mean=last_eval[0], eval_return_std=last_eval[1],
                stopped_early=stop.requested, wall_seconds=time.time() - start)
  return result
