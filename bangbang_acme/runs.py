"""Runs on disk: the one checkpoint schema both runners write, and the public API that reads a
finished (or running) run back.

    run = load_run("runs/cartpole_swingup-gaussian-0-...")
    env = run.make_environment()                  # the run's task; keyword options change it
    episodes = rollout(env, policy(run), episodes=2)
    episodes[0].actions                           # [T, |A|], episodes[0].episode_return

A run directory holds `config.json`, `checkpoints/ckpt-<n>.npz`, `logs/<source>.csv`, a replay
checkpoint in `replay/` and, in the distributed program, `counter.json` and `nodes/`. Every
checkpoint carries the learner's `TrainingState` as its "learner" tree and this JSON meta:

    runner         "local" (bangbang-train) or "distributed" (bangbang-launch)
    config         the experiment config
    counts         env_steps, episodes, learner_steps when it was written
    learner_steps  the learner's own step
    actor          (single process only) the actor's sampling state

so that either runner resumes the other's run.
"""
from __future__ import annotations

import csv
import dataclasses
import json
import os
from typing import Optional

import numpy as np

from bangbang_acme import checkpoint
from bangbang_acme.provenance import machine, source_commit
from bangbang_acme.experiment import BUDGET_KEYS, ExperimentConfig, config_from_dict, save_config
from bangbang_acme.run_dir import RunDirError, atomic_write

COUNTER_FILE = "counter.json"
PROVENANCE_FILE = "provenance.json"
LOCK_FILE = ".lock"
RUNNERS = ("local", "distributed")


# ----------------------------------------------------------------------------- writing a run

def _resumable(config_dict: dict) -> dict:
  """What a resumed run must keep: every key but the budget's, and of the agents' sections only
  the trained agent's (a change to another agent's defaults does not change this run)."""
  from bangbang_acme import agents
  plain = json.loads(json.dumps(config_dict))  # tuples -> lists, as in config.json
  unused = set(agents.config_sections()) - {plain.get("agent", agents.DEFAULT)}
  return {k: v for k, v in plain.items() if k not in BUDGET_KEYS and k not in unused}


def _completed(config_dict: dict) -> dict:
  """A checkpoint's config with the keys added since it was written at their defaults (which
  keep the behaviour of before), so that a run resumes after a release adds a config key."""
  try:
    return config_from_dict(config_dict).to_dict()
  except ValueError:
    return config_dict  # a key since removed: compared as it is, and refused as different


_LOCKS: dict = {}  # run directory -> the open lock file this process holds


def lock_run_dir(run_dir: str):
  """Takes `run_dir`'s lock for the rest of this process's life (a second call in the same
  process keeps the one it has), so that two trainers never write one run. The operating
  system drops the lock when the process ends, however it ends: a killed run leaves none
  behind. A clear RunDirError when another process holds it."""
  import fcntl
  key = os.path.realpath(run_dir)
  if key in _LOCKS:
    return
  path = os.path.join(run_dir, LOCK_FILE)
  handle = open(path, "a+")
  try:
    fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
  except OSError:
    handle.seek(0)
    holder = handle.read().strip() or "?"
    handle.close()
    raise RunDirError(
        f"another process (pid {holder}) is training in {run_dir}: wait for it to finish, stop "
        f"it (kill -INT {holder} writes its final checkpoints), or choose another --run_dir"
    ) from None
  handle.seek(0)
  handle.truncate()
  handle.write(f"{os.getpid()}\n")
  handle.flush()
  _LOCKS[key] = handle


def prepare_run_dir(config: ExperimentConfig, run_dir: str, resume: bool, lock: bool = True):
  """Checks that `run_dir` may hold this run (a new run needs an unused directory; a resumed one
  the same config, up to run length), takes its lock (`lock_run_dir`, unless `lock` is False:
  a process that only writes the config for others), saves the config, and returns the newest
  good learner checkpoint (a `checkpoint.Checkpoint`), or None. Writes nothing but the lock
  file when it raises."""
  has_run = os.path.exists(os.path.join(run_dir, "config.json"))
  if resume and not has_run:
    raise FileExistsError(f"{run_dir} holds no run to resume (no config.json)")
  if not resume and has_run:
    raise FileExistsError(f"{run_dir} already holds a run; pass --resume to continue it or "
                          "choose another --run_dir")
  saved = checkpoint.latest(os.path.join(run_dir, "checkpoints")) if resume else None
  if saved is not None:
    before, now = _resumable(_completed(saved.meta["config"])), _resumable(config.to_dict())
    if before != now:
      changed = [k for k in sorted(set(before) | set(now)) if before.get(k) != now.get(k)]
      raise checkpoint.CheckpointError(
          f"checkpoint {saved.path} was written with a different config ({', '.join(changed)} "
          f"differ); resume with the config in {run_dir}/config.json")
  try:
    os.makedirs(run_dir, exist_ok=True)
    if lock:
      lock_run_dir(run_dir)
    save_config(config, os.path.join(run_dir, "config.json"))
    record_provenance(run_dir, resumed_from=saved.meta.get("counts") if saved else None)
  except OSError as e:
    raise RunDirError(f"cannot write to the run directory {run_dir}: {e.strerror or e}. "
                      "Choose a writable --run_dir with free space.") from None
  return saved


def trim_logs(run_dir: str, env_steps: int, learner_steps: int) -> dict:
  """Drops the CSV log rows of a stretch whose training a resume does not keep: rows past
  `env_steps` (actor and evaluator logs) or past `learner_steps` (the learner's), the counts
  the resumed run continues from. A run killed after its last checkpoint (kill -9, a hang,
  a lost machine) otherwise logs that stretch twice, and its curves go back and forth. Each
  log is rewritten atomically; returns {log name: rows dropped} for the logs that lost any.
  TensorBoard's event files keep both stretches (it draws the later one over the earlier)."""
  logs, dropped = os.path.join(run_dir, "logs"), {}
  names = sorted(n for n in os.listdir(logs) if n.endswith(".csv")) if os.path.isdir(logs) else []
  for name in names:
    key, limit = (("learner_steps", learner_steps) if name == "learner.csv"
                  else ("env_steps", env_steps))
    path = os.path.join(logs, name)
    with open(path, newline="") as f:
      lines = f.read().splitlines(keepends=True)
    if not lines:
      continue
    header = next(csv.reader(lines[:1]))
    if key not in header:
      continue
    column = header.index(key)
    kept = [line for line in lines[1:] if _row_value(line, column, len(header)) <= limit]
    if len(kept) < len(lines) - 1:
      dropped[name] = len(lines) - 1 - len(kept)
      atomic_write(path, "".join(lines[:1] + kept))
  return dropped


def describe_dropped(dropped: dict) -> str:
  """`trim_logs`'s result for the terminal: "12 from evaluator.csv, 3 from learner.csv"."""
  return ", ".join(f"{n} from {name}" for name, n in dropped.items())


def _row_value(line: str, column: int, width: int) -> float:
  """The row's value in `column`; infinite for a torn row (the process killed mid-write: fewer
  fields than the header, or no newline), which goes too."""
  fields = next(csv.reader([line]), [])
  if len(fields) != width or not line.endswith("\n"):
    return float("inf")
  try:
    return float(fields[column])
  except ValueError:
    return float("inf")


def record_provenance(run_dir: str, resumed_from: Optional[dict] = None):
  """Appends this start (or resume) of the run to `provenance.json`: when, from which commit,
  on what machine and the counts it resumed from, so that every stretch of a run names the
  code that trained it (and `--until` knows which runs' speeds are this machine's)."""
  import time
  path = os.path.join(run_dir, PROVENANCE_FILE)
  entries = read_provenance(run_dir)
  entries.append({"time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                  **source_commit(), "machine": machine(), "resumed_from": resumed_from})
  atomic_write(path, json.dumps(entries, indent=1))


def read_provenance(run_dir: str) -> list:
  try:
    with open(os.path.join(run_dir, PROVENANCE_FILE)) as f:
      entries = json.load(f)
    return entries if isinstance(entries, list) else []
  except (OSError, ValueError):
    return []


def save_checkpoint(run_dir: str, state, *, config: ExperimentConfig, counts: dict,
                    runner: str, actor: Optional[dict] = None) -> str:
  """Writes the learner `state` with the schema's meta; returns the checkpoint's path."""
  assert runner in RUNNERS, runner
  steps = int(np.asarray(state.steps))
  counts = {k: int(v) for k, v in counts.items()}
  counts["learner_steps"] = steps
  meta = {"runner": runner, "config": config.to_dict(), "counts": counts,
          "learner_steps": steps}
  if actor is not None:
    meta["actor"] = actor
  # Named by learner step in both runners, so that the newest file is the newest checkpoint
  # even in a run that both runners have continued.
  return checkpoint.save(os.path.join(run_dir, "checkpoints"), steps, {"learner": state}, meta)


def checkpoint_counts(saved: checkpoint.Checkpoint) -> dict:
  """The counts a checkpoint was written at, or a CheckpointError if it predates the schema."""
  if "counts" not in saved.meta:
    raise checkpoint.CheckpointError(
        f"{saved.path} was written by an older bangbang-launch without its counts; resume this "
        "run with bangbang-launch --resume (which keeps them in counter.json)")
  return dict(saved.meta["counts"])


def write_counter(run_dir: str, counts: dict):
  """`counter.json` in the format of Acme's `Counter.save()`, which the counter node restores."""
  atomic_write(os.path.join(run_dir, COUNTER_FILE),
               json.dumps({"counts": {k: int(v) for k, v in counts.items()}, "cache": {}}))


# ----------------------------------------------------------------------------- reading a run

@dataclasses.dataclass
class Run:
  run_dir: str
  config: ExperimentConfig
  networks: object            # networks.Networks
  policy_params: dict         # haiku parameters of the online policy
  checkpoint_path: str
  counts: dict                # env_steps, episodes, learner_steps of that checkpoint

  def make_environment(self, seed_offset: Optional[int] = None, **options):
    """The run's task with its environment options, changed by keyword `options` (e.g.
    `observation_noise=0.3`). Seeds default to the evaluator's."""
    from bangbang_acme import builder
    from bangbang_acme.environments import make_environment
    offset = builder.EVALUATION_SEED_OFFSET if seed_offset is None else seed_offset
    return make_environment(self.config.task, seed=self.config.seed + offset,
                            options=self.config.environment, **options)


def read_config(run_dir: str) -> ExperimentConfig:
  path = os.path.join(run_dir, "config.json")
  try:
    with open(path) as f:
      return config_from_dict(json.load(f))
  except FileNotFoundError:
    raise FileNotFoundError(f"{run_dir} is not a run directory (no config.json); runs are made "
                            "by bangbang-train, bangbang-launch or bangbang-study") from None
  except (json.JSONDecodeError, ValueError) as e:
    raise ValueError(f"{path} is not a valid run config: {e}") from None


def _policy_params(saved: checkpoint.Checkpoint, template) -> dict:
  """The online policy's parameters out of the learner tree, in `template`'s structure."""
  import jax
  flat = saved.flat("learner")
  paths, treedef = jax.tree_util.tree_flatten_with_path(template)
  leaves = []
  for path, leaf in paths:
    key = ".policy_params" + jax.tree_util.keystr(path)
    array = flat.get(key)
    if array is None or array.shape != np.shape(leaf):
      raise checkpoint.CheckpointError(
          f"checkpoint {saved.path} does not match the run's config.json: {key} is "
          f"{'missing' if array is None else list(array.shape)}, expected {list(np.shape(leaf))}")
    leaves.append(array)
  return jax.tree_util.tree_unflatten(treedef, leaves)


def load_run(run_dir: str, checkpoint_path: Optional[str] = None) -> Run:
  """The config, networks and newest good policy parameters of a run made by either runner
  (or those of `checkpoint_path`)."""
  import jax
  from bangbang_acme import builder
  config = read_config(run_dir)
  if checkpoint_path is None:
    saved = checkpoint.latest(os.path.join(run_dir, "checkpoints"))
    if saved is None:
      raise checkpoint.CheckpointError(f"{run_dir} has no checkpoint yet; a run writes one every "
                                       "--checkpoint_minutes and when it ends")
  else:
    saved = checkpoint.load(checkpoint_path)
  environment = builder.make_env(config)
  networks = builder.make_networks(config, environment)
  template = networks.policy.init(jax.random.PRNGKey(0),
                                  np.zeros((1, networks.observation_size), np.float32))
  counts = dict(saved.meta.get("counts", {"learner_steps": saved.meta.get("learner_steps", 0)}))
  return Run(run_dir, config, networks, _policy_params(saved, template), saved.path, counts)


class FixedSource:
  """A variable source that always returns the same parameters."""

  def __init__(self, params):
    self._params = params

  def get_variables(self, names):
    return [self._params for _ in names]


def policy(run: Run, greedy: bool = True, seed: int = 0, backend: str = "numpy"):
  """An actor of the run's policy (`select_action(observation)`): the mode if `greedy`, else
  samples. Works on any environment with the run's observation and action sizes."""
  from bangbang_acme import acting
  return acting.Actor(run.networks, FixedSource(run.policy_params), seed=seed, evaluation=greedy,
                      variable_update_period=1, backend=backend)


@dataclasses.dataclass
class Trajectory:
  observations: np.ndarray   # [T + 1, O]: the reset observation, then one per step
  actions: np.ndarray        # [T, |A|], as the policy chose them (before any clipping)
  rewards: np.ndarray        # [T]
  finished: bool

  @property
  def episode_return(self) -> float:
    return float(np.sum(self.rewards))


def rollout(environment, actor, episodes: int = 1) -> list:
  """`episodes` episodes of `actor` in `environment`, as `Trajectory`s of arrays."""
  from bangbang_acme import loops
  trajectories = []
  for _ in range(episodes):
    observations, actions, rewards = [], [], []

    def record(timestep, action, next_timestep):
      if not observations:
        observations.append(np.asarray(timestep.observation))
      observations.append(np.asarray(next_timestep.observation))
      actions.append(np.asarray(action, np.float32))
      rewards.append(float(next_timestep.reward))

    episode = loops.run_episode(environment, actor, record=record)
    size = environment.action_spec().shape
    trajectories.append(Trajectory(np.asarray(observations, np.float32),
                                   np.asarray(actions, np.float32).reshape((-1,) + size),
                                   np.asarray(rewards, np.float64), episode.finished))
  return trajectories


def read_log(run_dir: str, source: str = "evaluator") -> dict:
  """`logs/<source>.csv` as {column: float array} (empty dict if there is no such log)."""
  path = os.path.join(run_dir, "logs", f"{source}.csv")
  if not os.path.exists(path):
    return {}
  with open(path, newline="") as f:
    rows = list(csv.DictReader(f))
  if not rows:
    return {}
  return {key: np.asarray([float(r[key]) if r[key] not in ("", None) else np.nan for r in rows])
          for key in rows[0]}


def is_complete(run_dir: str, num_env_steps: Optional[int] = None) -> bool:
  """Whether the run reached `num_env_steps` (default: its own limit) and wrote its final
  checkpoint."""
  try:
    limit = num_env_steps or read_config(run_dir).num_env_steps
    saved = checkpoint.latest(os.path.join(run_dir, "checkpoints"))
  except (FileNotFoundError, ValueError, checkpoint.CheckpointError):
    return False
  return saved is not None and saved.meta.get("counts", {}).get("env_steps", 0) >= limit
