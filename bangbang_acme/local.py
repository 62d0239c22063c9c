"""Everything in one process: actor, in-process Reverb server, learner and evaluator.

The learner is stepped from the actor's loop so that samples keep pace with inserts at
`samples_per_insert` (Reverb's rate limiter enforces the same ratio, with slack).
"""
from __future__ import annotations

import json
import os
import signal
import sys
import time

import numpy as np

from bangbang_acme import builder, checkpoint
from bangbang_acme.experiment import ExperimentConfig, save_config
from bangbang_acme.run_dir import CsvLogger


class _Stop:
  """Turns SIGINT/SIGTERM into a flag, so the loop ends at a step boundary."""

  def __init__(self):
    self.requested = False
    self._previous = {sig: signal.signal(sig, self._handle)
                      for sig in (signal.SIGINT, signal.SIGTERM)}

  def restore(self):
    for sig, handler in self._previous.items():
      signal.signal(sig, handler)

  def _handle(self, signum, frame):
    del frame
    if self.requested:  # a second Ctrl-C: stop now
      raise KeyboardInterrupt
    self.requested = True
    print(f"\n{signal.Signals(signum).name}: stopping after this step "
          "(checkpoint and logs are being written)", file=sys.stderr, flush=True)


# Keys a resumed run may change: how long it runs and how often it is evaluated.
_RUN_LENGTH_KEYS = ("num_env_steps", "eval_every", "eval_episodes")


def _resumable(config_dict: dict) -> dict:
  plain = json.loads(json.dumps(config_dict))  # tuples -> lists, as in config.json
  return {k: v for k, v in plain.items() if k not in _RUN_LENGTH_KEYS}


def evaluate(environment, actor, episodes: int):
  returns = []
  for _ in range(episodes):
    ts = environment.reset()
    total = 0.0
    while not ts.last():
      ts = environment.step(actor.select_action(ts.observation))
      total += ts.reward
    returns.append(total)
  return float(np.mean(returns)), float(np.std(returns))


def run(config: ExperimentConfig, run_dir: str, *, resume: bool = False,
        checkpoint_minutes: float = 10.0, quiet: bool = False) -> dict:
  """Trains until `config.num_env_steps`; returns the final counts and evaluation."""
  import reverb

  os.makedirs(run_dir, exist_ok=True)
  ckpt_dir = os.path.join(run_dir, "checkpoints")
  saved_path, saved = checkpoint.latest(ckpt_dir) if resume else (None, None)
  if not resume and os.path.exists(os.path.join(run_dir, "config.json")):
    raise FileExistsError(f"{run_dir} already holds a run; pass --resume to continue it or "
                          "choose another --run_dir")
  if saved is not None and _resumable(saved["config"]) != _resumable(config.to_dict()):
    raise checkpoint.CheckpointError(
        f"checkpoint {saved_path} was written with a different config; resume with the config "
        f"in {run_dir}/config.json")
  save_config(config, os.path.join(run_dir, "config.json"))

  environment = builder.make_env(config)
  eval_environment = builder.make_env(config, builder.EVALUATION_SEED_OFFSET)
  networks = builder.make_networks(config, environment)
  server = reverb.Server(builder.make_tables(config, environment), port=None)
  address = f"localhost:{server.port}"
  client = reverb.Client(address)
  adder = builder.make_adder(config, client)
  learner_log = CsvLogger(os.path.join(run_dir, "logs", "learner.csv"))
  actor_log = CsvLogger(os.path.join(run_dir, "logs", "actor.csv"))
  eval_log = CsvLogger(os.path.join(run_dir, "logs", "evaluator.csv"))
  learner = builder.make_learner(config, networks, builder.make_iterator(config, address),
                                 logger=learner_log)
  counts = {"env_steps": 0, "episodes": 0, "learner_steps": 0}
  if saved is not None:
    learner.restore(saved["learner"])
    counts.update(saved["counts"])
    print(f"resumed from {saved_path} at {counts['env_steps']} env steps", file=sys.stderr)
  actor = builder.make_actor(config, networks, learner, adder)
  evaluator = builder.make_evaluator_actor(config, networks, learner)

  period = config.replay.period(config.mpo.sequence_length)
  sgd_per_call = config.mpo.batch_size * config.mpo.steps_per_update
  stop = _Stop()
  start, last_ckpt, last_print = time.time(), time.time(), 0.0
  steps_at_start = counts["env_steps"]
  next_eval = (counts["env_steps"] // config.eval_every + 1) * config.eval_every
  last_eval = (float("nan"), float("nan"))
  # The replay table starts empty (it is not checkpointed): the sample/insert schedule counts
  # this process's items and learner steps only, never the restored totals.
  items = sgd_this_run = 0

  def save_checkpoint():
    checkpoint.save(ckpt_dir, counts["env_steps"], {
        "learner": learner.save(), "counts": dict(counts), "config": config.to_dict()})

  try:
    while counts["env_steps"] < config.num_env_steps and not stop.requested:
      ts = environment.reset()
      actor.observe_first(ts)
      episode_return, episode_start = 0.0, time.time()
      episode_steps = 0
      while not ts.last() and not stop.requested:
        action = actor.select_action(ts.observation)
        ts = environment.step(action)
        actor.observe(action, ts)
        actor.update()
        episode_return += ts.reward
        episode_steps += 1
        counts["env_steps"] += 1
        if episode_steps % period == 0:
          items += 1
        due = max(0, items - config.replay.min_replay_size) * config.replay.samples_per_insert
        while sgd_this_run * config.mpo.batch_size + sgd_per_call <= due:
          learner.step()
          sgd_this_run += config.mpo.steps_per_update
          counts["learner_steps"] += config.mpo.steps_per_update
      if ts.last():
        items += 1  # the zero-padded final sequence
        counts["episodes"] += 1
        actor_log.write({"env_steps": counts["env_steps"], "episodes": counts["episodes"],
                         "episode_return": episode_return,
                         "steps_per_second": episode_steps / max(time.time() - episode_start,
                                                                 1e-9)})
      due_eval = counts["env_steps"] >= min(next_eval, config.num_env_steps)
      if config.eval_episodes and due_eval:
        evaluator.update(wait=True)
        last_eval = evaluate(eval_environment, evaluator, config.eval_episodes)
        eval_log.write({"env_steps": counts["env_steps"], "learner_steps": counts["learner_steps"],
                        "return_mean": last_eval[0], "return_std": last_eval[1]})
        next_eval += config.eval_every
      if time.time() - last_ckpt > 60 * checkpoint_minutes:
        save_checkpoint()
        last_ckpt = time.time()
      if not quiet and time.time() - last_print > 10:
        last_print = time.time()
        rate = (counts["env_steps"] - steps_at_start) / max(time.time() - start, 1e-9)
        eta = (config.num_env_steps - counts["env_steps"]) / max(rate, 1e-9)
        print(f"env steps {counts['env_steps']:>9}/{config.num_env_steps} | learner steps "
              f"{counts['learner_steps']:>7} | eval return {last_eval[0]:8.1f} | "
              f"{rate:6.0f} steps/s | ETA {eta / 60:5.1f} min", file=sys.stderr, flush=True)
  finally:
    stop.restore()
    save_checkpoint()
    for log in (learner_log, actor_log, eval_log):
      log.close()
    adder.reset()  # closes its trajectory writer before the server goes
    server.stop()
  result = dict(counts, eval_return_mean=last_eval[0], eval_return_std=last_eval[1],
                stopped_early=stop.requested, wall_seconds=time.time() - start)
  return result
