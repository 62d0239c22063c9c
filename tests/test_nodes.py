"""Each node's object without Launchpad: counter, actor loop (real Reverb server), learner,
evaluator, the step limit, and the run-until-stopped loop."""
import glob
import json
import os
import threading
import time

import jax
import numpy as np
import pytest
import reverb
from dm_control.rl.control import PhysicsError

from bangbang_acme import builder, checkpoint, nodes, runs, stopping
from bangbang_acme.environments.wrappers import Wrapper
from bangbang_acme.experiment import load_config

# 100-step episodes (action repeat 10), so tests run whole episodes quickly.
OVERRIDES = ["environment.action_repeat=10", "replay.min_replay_size=20",
             "replay.samples_per_insert=2.0", "num_env_steps=400", "eval_every=200",
             "learner_log_seconds=0"]


@pytest.fixture
def setup(tmp_path):
  config = load_config("configs/smoke.toml", OVERRIDES)
  server = reverb.Server(builder.make_tables(config, builder.make_env(config)), port=None)
  stop = threading.Event()
  counter = nodes.CounterNode(str(tmp_path), stop)
  yield config, str(tmp_path), f"localhost:{server.port}", counter, stop
  stop.set()
  server.stop()


class Params:
  def __init__(self, config):
    networks = builder.make_networks(config, builder.make_env(config))
    self.params = networks.init(jax.random.PRNGKey(0))[0]

  def get_variables(self, names):
    return [self.params for _ in names]


class DivergesOnce(Wrapper):
  """Raises dm_control's PhysicsError at step `at` of the first episode."""

  def __init__(self, env, at):
    super().__init__(env)
    self._at, self._steps, self._done = at, 0, False

  def step(self, action):
    self._steps += 1
    if not self._done and self._steps == self._at:
      self._done = True
      raise PhysicsError("mjWARN_BADQACC (simulated)")
    return self._environment.step(action)


def table_size(address):
  return reverb.Client(address).server_info()["mpo_sequences"].current_size


def test_counter_saves_and_restores(tmp_path):
  stop = threading.Event()
  counter = nodes.CounterNode(str(tmp_path), stop)
  counter.increment(env_steps=10, episodes=1)
  assert counter.increment(env_steps=5)["env_steps"] == 15
  thread = threading.Thread(target=counter.run)
  thread.start()
  stop.set()
  thread.join(10)
  saved = json.load(open(tmp_path / nodes.COUNTER_FILE))
  assert saved["counts"] == {"env_steps": 15, "episodes": 1}
  restored = nodes.CounterNode(str(tmp_path), threading.Event(), resume=True)
  assert restored.get_counts() == {"env_steps": 15, "episodes": 1}
  assert nodes.CounterNode(str(tmp_path), threading.Event()).get_counts() == {}  # fresh run
  # What the single-process runner writes is what the counter node restores.
  runs.write_counter(str(tmp_path), {"env_steps": 1234, "episodes": 3, "learner_steps": 50})
  assert nodes.CounterNode(str(tmp_path), threading.Event(), resume=True).get_counts() == {
      "env_steps": 1234, "episodes": 3, "learner_steps": 50}
  (tmp_path / nodes.COUNTER_FILE).write_text("{not json")
  with pytest.raises(checkpoint.CheckpointError, match="corrupt"):
    nodes.CounterNode(str(tmp_path), threading.Event(), resume=True)


def test_actor_writes_replay_and_drops_a_diverged_episode(setup):
  config, run_dir, address, counter, stop = setup
  env = DivergesOnce(builder.make_env(config), at=30)
  actor = nodes.ActorNode(config, run_dir, 0, address, Params(config), counter, stop,
                          environment=env)
  dropped = actor.run_episode()
  assert dropped["dropped"] and actor.dropped_episodes == 1
  assert counter.get_counts() == {"env_steps": 29, "dropped_episodes": 1}
  before = table_size(address)
  row = actor.run_episode()  # the actor carries on with a fresh adder
  assert row["env_steps"] == 129 and row["episodes"] == 1
  assert table_size(address) > before
  assert os.path.exists(os.path.join(run_dir, "logs", "actor_0.csv"))


def test_actor_keeps_what_its_tasks_observers_keep(tmp_path):
  """The node asks every task for its episode observers, naming none: point-mass visits are
  written after each episode and continued by the actor of a resumed program."""
  from bangbang_acme.environments import pointmass
  config = load_config("configs/smoke.toml", OVERRIDES + ["task=pointmass:explore"])
  server = reverb.Server(builder.make_tables(config, builder.make_env(config)), port=None)
  stop, run_dir = threading.Event(), str(tmp_path)
  counter = nodes.CounterNode(run_dir, stop)
  try:
    address = f"localhost:{server.port}"
    actor = nodes.ActorNode(config, run_dir, 0, address, Params(config), counter, stop)
    actor.run_episode()
    first = pointmass.read_visits(run_dir)["actor_0"]
    assert first.steps >= 1000  # control steps: 100 actions, each repeated 10 times
    # (A second episode here would wait on the rate limiter: nothing samples this table.)
    again = nodes.ActorNode(config, run_dir, 0, address, Params(config), counter, stop)
    continued = again._environment.task.visits
    assert continued.steps == first.steps
    np.testing.assert_array_equal(continued.counts, first.counts)
  finally:
    stop.set()
    server.stop()


def test_actor_stops_at_the_step_limit_within_one_episode(setup):
  config, run_dir, address, counter, stop = setup
  counter.increment(env_steps=config.num_env_steps - 10)
  actor = nodes.ActorNode(config, run_dir, 1, address, Params(config), counter, stop)
  thread = threading.Thread(target=actor.run)
  thread.start()
  deadline = time.time() + 60
  while counter.get_counts()["env_steps"] < config.num_env_steps and time.time() < deadline:
    time.sleep(0.1)
  time.sleep(2.0)  # it must not start another episode
  assert counter.get_counts()["env_steps"] == config.num_env_steps - 10 + 100
  assert thread.is_alive()  # waiting for the program to stop
  stop.set()
  thread.join(10)
  assert not thread.is_alive()


def test_learner_steps_saves_restores_and_reports_starvation(setup):
  config, run_dir, address, counter, stop = setup
  learner = nodes.LearnerNode(config, run_dir, address, counter, stop, starved_seconds=0.2)
  time.sleep(0.3)
  assert learner.check_starved()  # nothing in replay yet
  assert not learner.check_starved()  # once per period, not on every poll
  actor = nodes.ActorNode(config, run_dir, 0, address, learner, counter, stop)
  actor.run_episode()
  for _ in range(3):
    learner.step()
  assert counter.get_counts()["learner_steps"] == 3
  policy = learner.get_variables(["policy"])[0]
  assert all(isinstance(x, np.ndarray) for x in jax.tree_util.tree_leaves(policy))
  path = learner.save()
  restored = nodes.LearnerNode(config, run_dir, address, counter, stop, resume=True)
  saved = checkpoint.load(path).tree("learner", like=learner._learner.state)
  for a, b in zip(jax.tree_util.tree_leaves(saved),
                  jax.tree_util.tree_leaves(restored._learner.state)):
    np.testing.assert_array_equal(a, b)  # parameters, optimiser and dual states, step
  assert int(restored._learner.state.steps) == 3
  # The schema both runners write: the program's counts with the learner's own step.
  meta = checkpoint.load(path).meta
  assert meta["runner"] == "distributed" and meta["counts"]["learner_steps"] == 3
  assert meta["counts"]["env_steps"] == counter.get_counts()["env_steps"] > 0


def test_evaluator_is_paced_and_ends_the_program_at_the_limit(setup):
  config, run_dir, address, counter, stop = setup
  stopped = []
  evaluator = nodes.EvaluatorNode(config, run_dir, Params(config), counter, stop,
                                  stop_program=lambda: stopped.append(threading.current_thread()),
                                  poll_seconds=0.05)
  assert evaluator.poll(200) == 200  # not due: no evaluation
  counter.increment(env_steps=250)
  assert evaluator.poll(200) == 400
  assert evaluator.poll(400) == 400  # polled again without progress: no second evaluation
  counter.increment(env_steps=200)
  evaluator.run()  # at the limit: a final evaluation, then the program is asked to stop
  assert stopped == [threading.current_thread()]  # from the node's own thread
  rows = open(os.path.join(run_dir, "logs", "evaluator.csv")).read().splitlines()
  assert len(rows) == 3 and rows[-1].startswith("450,")  # header, 250, 450


def test_run_until_stopped_reports_failures_and_always_finalises():
  finals = []

  def fail():
    raise ValueError("boom")

  with pytest.raises(RuntimeError, match="boom"):
    stopping.run_until_stopped("t", fail, threading.Event(), final=lambda: finals.append(1))
  stop = threading.Event()
  ticks = []
  threading.Timer(1.5, stop.set).start()
  stopping.run_until_stopped("t", lambda: time.sleep(30), stop, final=lambda: finals.append(2),
                          watchdog=lambda: ticks.append(1))
  assert finals == [1, 2] and ticks  # a blocked work thread does not block the stop
