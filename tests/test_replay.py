"""The builder's replay pieces against a real in-process Reverb server."""
import threading

import numpy as np
import pytest
import reverb

from bangbang_acme import builder, replay
from bangbang_acme.experiment import load_config

T = 4


@pytest.fixture
def served():
  # Action repeat 10: 100-step episodes, so one episode end fits under the rate limiter's slack.
  config = load_config("configs/smoke.toml", ["mpo.sequence_length=4", "replay.min_replay_size=10",
                                              "replay.samples_per_insert=2.0",
                                              "environment.action_repeat=10"])
  env = builder.make_env(config)
  server = reverb.Server(builder.make_tables(config, env), port=None)
  client = reverb.Client(f"localhost:{server.port}")
  yield config, env, server, client
  server.stop()


def write_episodes(config, env, client, steps, on_wait=None):
  from bangbang_acme.acting import Actor
  networks = builder.make_networks(config, env)
  import jax
  params, _ = networks.init(jax.random.PRNGKey(0))
  source = type("Source", (), {"get_variables": lambda self, names: [params]})()
  adder = builder.make_adder(config, client, on_wait=on_wait)
  actor = Actor(networks, source, seed=0, adder=adder)
  written = 0
  while written < steps:
    ts = env.reset()
    actor.observe_first(ts)
    while not ts.last() and written < steps:
      a = actor.select_action(ts.observation)
      ts = env.step(a)
      actor.observe(a, ts)
      written += 1
  adder.reset()


def test_adder_items_come_out_of_the_dataset_with_shapes_and_extras(served):
  config, env, server, client = served
  write_episodes(config, env, client, 100)  # one whole episode: ends with the dummy step
  batch = next(builder.make_iterator(config, f"localhost:{server.port}"))
  b = config.mpo.batch_size
  assert batch.observation.shape == (b, T, 5) and batch.observation.dtype == np.float32
  assert batch.action.shape == (b, T, 1)
  assert batch.reward.shape == batch.discount.shape == batch.log_prob.shape == (b, T)
  assert set(np.unique(batch.mask)) <= {0.0, 1.0}
  real = batch.mask > 0
  assert np.all(np.isin(batch.action[real], [-1.0, 1.0]))  # bang-bang atoms
  assert np.all(batch.log_prob[real] < 0)
  assert np.all(batch.log_prob[~real] == 0) and np.all(batch.discount[~real] == 0)


def test_rate_limiter_blocks_sampling_until_min_replay_size(served):
  config, env, server, client = served
  write_episodes(config, env, client, 6)  # 2 items < min_replay_size 10
  got = []
  sampler = threading.Thread(
      target=lambda: got.extend(client.sample(builder.table_name(config), num_samples=1)), daemon=True)
  sampler.start()
  sampler.join(timeout=1.0)
  assert sampler.is_alive() and not got, "sampled below min_replay_size"
  write_episodes(config, env, client, 40)
  sampler.join(timeout=10.0)
  assert not sampler.is_alive() and len(got) == 1


def test_rate_limiter_blocks_inserts_that_run_ahead_of_sampling(served):
  config, env, server, client = served
  # Slack: max((prefetch 2 + 2) * batch 16, 10 * spi) = 64 samples = 32 items past min size 10,
  # so an actor that writes 300 steps (~100 items) with nobody sampling must block.
  writer = threading.Thread(target=write_episodes, args=(config, env, client, 300), daemon=True)
  writer.start()
  writer.join(timeout=5.0)
  assert writer.is_alive(), "inserts ran ahead of sampling without blocking"
  size = client.server_info()[builder.table_name(config)].current_size
  assert 40 <= size <= 46, size
  for _ in range(100):  # sampling releases the writer (2 samples per insert)
    list(client.sample(builder.table_name(config), num_samples=16))
    if not writer.is_alive():
      break
    writer.join(timeout=0.2)
  assert not writer.is_alive()


def test_a_writer_with_on_wait_samples_from_its_own_thread_instead_of_blocking(served):
  """The single-process runner's case: the thread that writes is the one that samples. The
  same 300 steps as above, with nobody else sampling, finish because the writer's waits call
  on_wait, which samples what is due; the table's limiter holds its ratio throughout."""
  config, env, server, client = served
  table = builder.table_name(config)
  calls = []

  def on_wait():
    calls.append(1)
    list(client.sample(table, num_samples=16))

  writer = threading.Thread(target=write_episodes, args=(config, env, client, 300, on_wait),
                            daemon=True)
  writer.start()
  writer.join(timeout=60.0)
  assert not writer.is_alive(), "the writer blocked although on_wait could sample"
  assert calls, "the rate limiter never held the writer back, so on_wait was not exercised"
  info = client.server_info()[table].rate_limiter_info
  inserts, samples = info.insert_stats.completed, info.sample_stats.completed
  assert inserts >= 95 and samples == 16 * len(calls)
  assert info.min_diff <= inserts * info.samples_per_insert - samples <= info.max_diff


def test_on_wait_gives_up_with_a_clear_error_when_nothing_is_due(served, monkeypatch):
  config, env, server, client = served
  monkeypatch.setattr(replay, "STALL_SECONDS", 1.0)
  with pytest.raises(RuntimeError, match="held this writer's items"):
    write_episodes(config, env, client, 300, on_wait=lambda: None)


def test_inconsistent_replay_config_fails_before_anything_starts():
  with pytest.raises(ValueError, match="min_replay_size <= max_replay_size"):
    load_config("configs/smoke.toml", ["replay.min_replay_size=100", "replay.max_replay_size=10"])
  with pytest.raises(ValueError, match="error_buffer .* too small"):
    load_config("configs/smoke.toml", ["replay.error_buffer=10.0"])


def fake_episode(length, episode):
  """Timesteps whose every field names its step: observation (t, episode), reward t; odd
  episodes end in a termination (discount 0), even ones at a time limit (discount 1)."""
  import dm_env
  steps = [dm_env.restart(np.array([0.0, episode], np.float32))]
  for t in range(1, length + 1):
    last = t == length
    discount = np.float32(0.0 if last and episode % 2 else 1.0)
    steps.append(dm_env.TimeStep(dm_env.StepType.LAST if last else dm_env.StepType.MID,
                                 np.float32(t), discount, np.array([t, episode], np.float32)))
  return steps


def items(client, table, count):
  out = []
  for sample in client.sample(table, num_samples=count, emit_timesteps=False):
    out.append([np.asarray(column) for column in sample.data])
  return out


@pytest.mark.parametrize("length,period,episode_steps", [
    (4, 3, 10), (4, 3, 2), (5, 2, 11), (3, 1, 7), (4, 4, 4), (4, 3, 3)])
def test_own_sequence_writer_writes_acmes_items(length, period, episode_steps):
  """The same episodes through Acme's SequenceAdder and our SequenceWriter give the same items,
  in the same order, field by field (two episodes each, the second from the same writer)."""
  from acme.adders import reverb as acme_adders
  server = reverb.Server([reverb.Table.queue("acme", 1000), reverb.Table.queue("own", 1000)],
                         port=None)
  client = reverb.Client(f"localhost:{server.port}")
  acme = acme_adders.SequenceAdder(client, sequence_length=length, period=period,
                                   priority_fns={"acme": None}, max_in_flight_items=1)
  own = replay.SequenceWriter(client, length, period, max_in_flight_items=1, table="own")
  for episode in range(2):
    steps = fake_episode(episode_steps, episode)
    for adder in (acme, own):
      adder.add_first(steps[0])
      for t, timestep in enumerate(steps[1:]):
        extras = {"log_prob": np.float32(-t), "mask": np.float32(1.0)}
        adder.add(np.array([t + 0.5], np.float32), timestep, extras)
  replay.close_adder(acme)
  replay.close_adder(own)
  sizes = {t: client.server_info()[t].current_size for t in ("acme", "own")}
  assert sizes["acme"] == sizes["own"] > 0
  for ours, theirs in zip(items(client, "own", sizes["own"]),
                          items(client, "acme", sizes["acme"])):
    assert len(ours) == len(theirs)
    for a, b in zip(ours, theirs):
      assert a.shape[0] == length
      np.testing.assert_array_equal(a, b)
  server.stop()


def test_own_sequence_writer_starts_afresh_after_a_cut_off_episode():
  server2 = reverb.Server([reverb.Table.queue("own", 100)], port=None)
  client2 = reverb.Client(f"localhost:{server2.port}")
  writer = replay.SequenceWriter(client2, 4, 3, max_in_flight_items=1, table="own")
  steps = fake_episode(10, 0)
  writer.add_first(steps[0])
  for t, timestep in enumerate(steps[1:6]):  # cut after 5 steps: one item (steps 0..3)
    writer.add(np.array([0.0], np.float32), timestep, {"log_prob": np.float32(0),
                                                       "mask": np.float32(1)})
  writer.reset()
  second = fake_episode(4, 2)
  writer.add_first(second[0])
  for timestep in second[1:]:
    writer.add(np.array([0.0], np.float32), timestep, {"log_prob": np.float32(0),
                                                       "mask": np.float32(1)})
  replay.close_adder(writer)
  found = items(client2, "own", client2.server_info()["own"].current_size)
  episodes = [set(item[0][:, 1].tolist()) - {0.0} for item in found]  # observation[:, 1]
  assert len(found) == 3 and episodes[1] == episodes[2] == {2.0}  # never mixed with episode 0
  server2.stop()


def test_the_on_policy_queue_gives_each_item_once_in_order_and_takes_none_ahead():
  """PPO's batches (`replay.QueueIterator`): each next() takes exactly its batch's items off the
  queue, in the order they were written (an episode's consecutive items share their boundary
  step), and fetches nothing ahead: tf.data's sampling ahead left a finished batch in its
  pipeline with the actors waiting on it (a local PPO run hung)."""
  config = load_config("configs/smoke.toml", [
      "agent=ppo", "ppo.batch_size=4", "ppo.sequence_length=5", "ppo.queue_batches=8",
      "environment.action_repeat=10"])
  env = builder.make_env(config)
  server = reverb.Server(builder.make_tables(config, env), port=None)
  try:
    client = reverb.Client(f"localhost:{server.port}")
    write_episodes(config, env, client, 100)  # one episode of 100 steps: 25 items of 4 steps
    table = builder.table_name(config)
    written = client.server_info()[table].current_size
    assert written == 25
    iterator = builder.make_iterator(config, f"localhost:{server.port}")
    assert isinstance(iterator, replay.QueueIterator)
    batches = [next(iterator) for _ in range(3)]
    info = client.server_info()[table]
    assert info.rate_limiter_info.sample_stats.completed == 12 and info.current_size == 13
    observation = np.concatenate([b.observation for b in batches])
    assert observation.shape == (12, 5, 5) and batches[0].action.shape == (4, 5, 1)
    # Item k+1 starts at item k's bootstrap step: the items came in the order written.
    np.testing.assert_array_equal(observation[1:, 0], observation[:-1, -1])
    assert np.all(batches[0].mask == 1.0)
  finally:
    server.stop()


_QUEUE_SERVER = """
import sys, time, reverb
from bangbang_acme import builder
from bangbang_acme.experiment import load_config
config = load_config("configs/smoke.toml", sys.argv[1:])
server = reverb.Server(builder.make_tables(config, builder.make_env(config)), port=None)
print(server.port, flush=True)
time.sleep(600)
"""


def test_the_on_policy_queue_says_when_its_server_is_gone_instead_of_waiting_forever():
  """Reverb's sampler waits on in a queue whose server was killed; the learner's iterator must
  not (a distributed PPO learner would hang with its replay node gone): it raises an error
  that names the server within about its check interval, and cancels its sampler."""
  import os
  import subprocess
  import sys
  import time
  overrides = ["agent=ppo", "ppo.batch_size=4", "ppo.sequence_length=5"]
  root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
  server = subprocess.Popen([sys.executable, "-c", _QUEUE_SERVER, *overrides], cwd=root,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
  try:
    address = f"localhost:{int(server.stdout.readline())}"
    config = load_config("configs/smoke.toml", overrides)
    iterator = replay.QueueIterator(address, 4, builder.table_name(config), check_seconds=1.0)
    errors = []

    def take():
      try:
        next(iterator)
      except Exception as e:
        errors.append((e, time.monotonic()))

    thread = threading.Thread(target=take, daemon=True)
    thread.start()
    time.sleep(3.0)  # waiting for items that never come: the server answers, no error
    assert thread.is_alive() and not errors
    server.kill()
    killed = time.monotonic()
    thread.join(30)
    assert not thread.is_alive(), "the iterator still waits on a killed server"
    (error, when), = errors
    assert isinstance(error, RuntimeError) and address in str(error)
    assert "--resume" in str(error) and when - killed < 10
  finally:
    server.kill()
    server.wait()
