"""The objects behind the distributed program's nodes, free of Launchpad so each can be tested
alone: counter, learner, actor, evaluator. Each runs through `stopping.run_until_stopped`.

Every node takes `stop`, a `threading.Event` that Launchpad sets on SIGTERM/SIGINT (or a test
sets by hand). Its work runs in a thread; the node's main thread only waits for `stop`, so a
work thread blocked inside Reverb (a rate-limited insert or sample) never keeps a node from
writing its final checkpoint and exiting.
"""
from __future__ import annotations

import json
import os
import threading
import time

import jax
import numpy as np
from dm_control.rl.control import PhysicsError

from bangbang_acme import builder, checkpoint, loops, runs, stopping
from bangbang_acme.environments import NonFiniteError, episode_observers
from bangbang_acme.experiment import ExperimentConfig
from bangbang_acme.run_dir import RunLogger, atomic_write
from bangbang_acme.stopping import log, run_until_stopped, watch_parent

COUNTER_FILE = runs.COUNTER_FILE
# Episodes that end in these are dropped (logged), not fatal: the simulation diverged.
EPISODE_ERRORS = (PhysicsError, NonFiniteError)


class CounterNode:
  """Acme's `Counter`, saved to `<run_dir>/counter.json` every `save_seconds` and at stop;
  restored from it on resume."""

  def __init__(self, run_dir: str, stop: threading.Event, resume: bool = False,
               save_seconds: float = 5.0, exit_process: bool = False):
    from acme.utils import counting
    self._path = os.path.join(run_dir, COUNTER_FILE)
    self._counter = counting.Counter(time_delta=0.0)
    if resume and os.path.exists(self._path):
      try:
        with open(self._path) as f:
          self._counter.restore(json.load(f))
      except (ValueError, KeyError) as e:
        raise checkpoint.CheckpointError(
            f"counter checkpoint {self._path} is corrupt ({e}); restore it or delete it to "
            "count from zero") from None
    self._stop = stop
    self._save_seconds = save_seconds
    self._exit_process = exit_process
    self._last_save = time.time()
    self._lock = threading.Lock()

  def increment(self, **counts) -> dict:
    with self._lock:
      return self._counter.increment(**counts)

  def get_counts(self) -> dict:
    with self._lock:
      return self._counter.get_counts()

  def set_counts(self, **counts) -> dict:
    """Sets counts to the given values (a resumed learner's own step, say)."""
    with self._lock:
      current = self._counter.get_counts()
      return self._counter.increment(**{k: v - current.get(k, 0) for k, v in counts.items()})

  def save(self):
    with self._lock:
      state = self._counter.save()
    self._last_save = time.time()
    atomic_write(self._path, json.dumps(state))

  def run(self):
    watch_parent("counter", self._stop)
    run_until_stopped("counter", self._stop.wait, self._stop, final=self.save,
                      watchdog=self._save_if_due, exit_process=self._exit_process)

  def _save_if_due(self):
    if time.time() - self._last_save >= self._save_seconds:
      self.save()


def serve_replay(config: ExperimentConfig, run_dir: str, port: int, stop: threading.Event,
                 checkpoint_minutes: float, exit_process: bool = False):
  """The replay node: a Reverb server on `port` made by the builder (the single-process
  runner's code path: its checkpoint errors say what to do), a checkpoint every
  `checkpoint_minutes` and at stop, and exit code 0 only once the final checkpoint is written."""
  try:
    server = builder.make_replay_server(config, builder.make_env(config), run_dir, port=port)
  except Exception as e:  # a corrupt replay checkpoint, a port in use
    log("replay", f"failed: {type(e).__name__}: {e}")
    if exit_process:
      stopping.end_process(1)
    raise
  watch_parent("replay", stop)
  client = server.localhost_client()

  def save():
    if config.replay.checkpoint:
      log("replay", f"checkpoint {client.checkpoint()}")

  run_until_stopped("replay", stop.wait, stop, final=save, exit_process=exit_process,
                    watchdog=every(60 * checkpoint_minutes, save))


def every(seconds: float, function):
  """A watchdog that calls `function` once every `seconds`."""
  last = [time.time()]

  def tick():
    if time.time() - last[0] >= seconds:
      last[0] = time.time()
      function()
  return tick


class LearnerNode:
  """The learner, stepping as fast as replay allows; the actors' and evaluator's variable source.
  Checkpoints every `checkpoint_minutes` and at stop; warns when no batch came for a while."""

  def __init__(self, config: ExperimentConfig, run_dir: str, replay_address: str, counter,
               stop: threading.Event, resume: bool = False, checkpoint_minutes: float = 10.0,
               starved_seconds: float = 60.0, exit_process: bool = False):
    self._config = config
    self._run_dir = run_dir
    self._ckpt_dir = os.path.join(run_dir, "checkpoints")
    self._stop = stop
    self._checkpoint_seconds = 60 * checkpoint_minutes
    self._starved_seconds = starved_seconds
    self._exit_process = exit_process
    environment = builder.make_env(config)
    networks = builder.make_networks(config, environment)
    self._logger = RunLogger(run_dir, "learner", "learner_steps")
    self._counter = counter
    self._learner = builder.make_learner(
        config, networks, builder.make_iterator(config, replay_address),
        logger=self._logger, counter=counter)
    if resume:
      saved = checkpoint.latest(self._ckpt_dir)
      if saved is not None:
        self._learner.restore(saved.tree("learner", like=self._learner.state))
        log("learner", f"restored {saved.path} at learner step {int(self._learner.state.steps)}")
      else:
        log("learner", "no learner checkpoint: the learner starts from step 0")
    # The counter's learner_steps follow this learner's own step (which a resume may put behind
    # the counter's saved count: the counter saves every few seconds, the learner less often).
    counter.set_counts(learner_steps=int(self._learner.state.steps))
    self._last_step = time.time()
    self._last_warning = 0.0

  def get_variables(self, names):
    return jax.device_get(self._learner.get_variables(names))

  def step(self):
    """One learner update (tests drive the learner by hand with this)."""
    self._learner.step()
    self._last_step = time.time()

  def save(self) -> str:
    state = self._learner.save()
    try:  # the program's counts, so that the single-process runner can resume this run too
      counts = {k: v for k, v in self._counter.get_counts().items()
                if k in ("env_steps", "episodes")}
    except Exception as e:  # a counter that is gone must not cost the checkpoint
      log("learner", f"checkpoint without counts (the counter did not answer: {e})")
      counts = {}
    return runs.save_checkpoint(self._run_dir, state, config=self._config, counts=counts,
                                runner="distributed")

  def run(self):
    watch_parent("learner", self._stop)
    last_ckpt = [time.time()]

    def work():
      while not self._stop.is_set():
        self.step()
        if time.time() - last_ckpt[0] > self._checkpoint_seconds:
          self.save()
          last_ckpt[0] = time.time()

    def final():
      try:  # the last log row and count; a log that cannot be written must not cost the checkpoint
        self._learner.flush()
      except Exception as e:
        log("learner", f"could not write the last log row: {type(e).__name__}: {e}")
      path = self.save()
      log("learner", f"final checkpoint {path}")
      self._logger.close()

    run_until_stopped("learner", work, self._stop, final=final, watchdog=self.check_starved,
                      exit_process=self._exit_process)

  def check_starved(self):
    """Reports, once per `starved_seconds`, that no batch has come for that long."""
    now = time.time()
    waited = now - self._last_step
    if waited >= self._starved_seconds and now - self._last_warning >= self._starved_seconds:
      self._last_warning = now
      log("learner", f"no samples for {waited:.0f} s: the replay table is below "
          f"min_replay_size ({self._config.replay.min_replay_size}) or the rate limiter is "
          "waiting for inserts. Check the actors' logs.")
      return True
    return False


class TimedSource:
  """A variable source that records how long each fetch took (seconds), for the actor logs."""

  def __init__(self, source):
    self._source = source
    self.durations = []

  def get_variables(self, names):
    start = time.perf_counter()
    variables = self._source.get_variables(names)
    self.durations.append(time.perf_counter() - start)
    return variables

  def percentiles_ms(self) -> dict:
    """p50/p99 of the fetches since the last call (NaN if none), then forgets them."""
    d, self.durations = np.asarray(self.durations) * 1e3, []
    if not d.size:
      return {"fetch_ms_p50": float("nan"), "fetch_ms_p99": float("nan")}
    return {"fetch_ms_p50": float(np.percentile(d, 50)), "fetch_ms_p99": float(np.percentile(d, 99))}


class ActorNode:
  """An environment loop writing sequences into replay, until the counter reaches the step
  limit (checked before each episode: at most one episode of overshoot per actor)."""

  def __init__(self, config: ExperimentConfig, run_dir: str, actor_id: int, replay_address: str,
               variable_source, counter, stop: threading.Event, environment=None,
               exit_process: bool = False):
    import reverb
    self._config = config
    self._exit_process = exit_process
    self._id = actor_id
    self._label = f"actor_{actor_id}"
    self._stop = stop
    self._counter = counter
    self._environment = environment or builder.make_env(config, seed_offset=actor_id)
    networks = builder.make_networks(config, self._environment)
    self._client = reverb.Client(replay_address)
    self._adder = builder.make_adder(config, self._client)
    self._source = TimedSource(variable_source)
    self._actor = builder.make_actor(config, networks, self._source, self._adder, actor_id)
    self._logger = RunLogger(run_dir, self._label, "env_steps")
    # A node cannot tell a fresh run from a resumed one: what its run directory holds decides.
    self._observers = episode_observers(self._environment, run_dir, self._label, resume=True)
    self.dropped_episodes = 0

  def run_episode(self) -> dict:
    """One episode; its steps reach the counter at the end. A diverged simulation drops the
    episode (sequences already written stay: each is a valid piece of experience)."""
    start, steps = time.time(), [0]

    def on_step():
      steps[0] += 1

    try:
      episode = loops.run_episode(self._environment, self._actor, learning=True,
                                  should_stop=self._stop.is_set, on_step=on_step,
                                  observers=self._observers)
    except EPISODE_ERRORS as e:
      self.dropped_episodes += 1
      log(self._label, f"episode dropped after {steps[0]} steps: {type(e).__name__}: {e}")
      self._new_adder()
      counts = self._counter.increment(env_steps=steps[0], dropped_episodes=1)
      return dict(counts, episode_return=float("nan"), dropped=True)
    if not episode.finished:  # stopped mid-episode
      return {}
    counts = self._counter.increment(env_steps=episode.steps, episodes=1)
    row = {"env_steps": int(counts["env_steps"]), "episodes": int(counts["episodes"]),
           "episode_return": episode.episode_return,
           "steps_per_second": episode.steps / max(time.time() - start, 1e-9),
           **self._source.percentiles_ms()}
    self._logger.write(row)
    return row

  def _new_adder(self):
    """An adder after a cut-off episode: Reverb's writer keeps the cut step's partial data, so
    a reset alone would make the next `add_first` fail."""
    self._adder.reset()
    self._adder = builder.make_adder(self._config, self._client)
    self._actor.replace_adder(self._adder)

  def run(self):
    watch_parent(self._label, self._stop)

    def work():
      while not self._stop.is_set():
        if self._counter.get_counts().get("env_steps", 0) >= self._config.num_env_steps:
          log(self._label, "step limit reached; waiting for the program to stop")
          self._stop.wait()
          return
        self.run_episode()

    def final():
      self._logger.close()

    run_until_stopped(self._label, work, self._stop, final=final,
                      exit_process=self._exit_process)


class EvaluatorNode:
  """The greedy policy, evaluated each time the counter passes a multiple of `eval_every` env
  steps (polled every `poll_seconds`, so never back to back), and once more at the step limit,
  after which it asks the program to stop (`stop_program`)."""

  def __init__(self, config: ExperimentConfig, run_dir: str, variable_source, counter,
               stop: threading.Event, stop_program=None, poll_seconds: float = 1.0,
               exit_process: bool = False):
    self._config = config
    self._exit_process = exit_process
    self._counter = counter
    self._stop = stop
    self._stop_program = stop_program
    self._poll = poll_seconds
    self._environment = builder.make_env(config, builder.EVALUATION_SEED_OFFSET)
    networks = builder.make_networks(config, self._environment)
    self._evaluators = builder.make_evaluators(config, networks, variable_source)
    self._logger = RunLogger(run_dir, "evaluator", "env_steps")

  def evaluate(self, counts: dict) -> dict:
    try:
      returns = loops.evaluation_row(self._environment, self._evaluators)
    except EPISODE_ERRORS as e:
      log("evaluator", f"evaluation dropped: {type(e).__name__}: {e}")
      return {}
    row = {"env_steps": int(counts.get("env_steps", 0)),
           "learner_steps": int(counts.get("learner_steps", 0)), **returns, "time": time.time()}
    self._logger.write(row)
    sampled = (f", sampled {row['sampled_return_mean']:.1f} ± {row['sampled_return_std']:.1f}"
               if "sampled_return_mean" in row else "")
    log("evaluator", f"env steps {row['env_steps']}, learner steps {row['learner_steps']}: "
        f"return {row['return_mean']:.1f} ± {row['return_std']:.1f}{sampled}")
    return row

  def poll(self, next_eval: int) -> int:
    """Evaluates if due; returns the next threshold (0 once the step limit has been handled)."""
    counts = self._counter.get_counts()
    steps = counts.get("env_steps", 0)
    done = steps >= self._config.num_env_steps
    if self._config.eval_episodes and (steps >= next_eval or done):
      self.evaluate(counts)
    if done:
      log("evaluator", f"step limit {self._config.num_env_steps} reached at {steps} env steps; "
          "stopping the program")
      return 0
    while next_eval <= steps:
      next_eval += self._config.eval_every
    return next_eval

  def run(self):
    watch_parent("evaluator", self._stop)

    def work():
      steps = self._counter.get_counts().get("env_steps", 0)
      next_eval = (steps // self._config.eval_every + 1) * self._config.eval_every
      while next_eval and not self._stop.wait(self._poll):
        next_eval = self.poll(next_eval)

    run_until_stopped("evaluator", work, self._stop, final=self._logger.close,
                      when_done=self._stop_program, exit_process=self._exit_process)
