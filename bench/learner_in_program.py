"""The learner's SGD steps/s inside the distributed program beside the same learner alone.

Inside: the program (2 actors, evaluator off) runs for --seconds after the learner's first rows;
the rate is the median of `learner/sgd_steps_per_second` over the second half of the learner's
log rows (1 s time-filtered rows). Alone: `Learner.step()` on a fixed host batch of the same
config's sizes in this process, as bench/learner.py measures it. The ratio says how much of the
learner's speed the other nodes take (goal >= 0.85). Each `--variant` is one extra program run
with those `--set` overrides, e.g. `--variant actor_niceness=0`.

From replay: the same learner fed by the Reverb dataset over gRPC from a filled table, with no
actors and no rate limiter (the server in a process of its own, as in the program), so the
step's data path is paid and nothing else runs: the part of the gap the data path explains.

Where the cores go: over the same window it reads each node's CPU time (its pid from the node's
log, utime + stime from /proc) and prints the cores each group used, what was left idle, and
the cores the learner used alone.

  .venv/bin/python bench/learner_in_program.py [--config configs/cartpole_swingup.toml]
      [--seconds 60] [--variant actor_niceness=0] [--variant mpo.steps_per_update=8]
"""
import argparse
import collections
import contextlib
import csv
import itertools
import os
import queue
import statistics
import subprocess
import sys
import tempfile
import time

import jax
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "bench"))
from learner import alternating_rates, make_batch  # noqa: E402  (bench/learner.py)
from throughput import stop_program  # noqa: E402  (bench/throughput.py)


def cpu_seconds(pids):
  """{group: utime + stime seconds} of the given processes (a gone process counts 0)."""
  ticks = os.sysconf("SC_CLK_TCK")
  used = collections.Counter()
  for pid, group in pids.items():
    try:
      with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
      continue
    used[group] += (int(fields[11]) + int(fields[12])) / ticks
  return used


def in_program(config_path, seconds, overrides):
  """(median SGD steps/s of the window's second half, {group: cores used over the window})."""
  run_dir = os.path.join(tempfile.mkdtemp(), "run")
  command = [sys.executable, "launch/run_distributed.py", "--config", config_path,
             "--num_actors", "2", "--run_dir", run_dir, "--eval_episodes", "0"]
  for override in overrides:
    command += ["--set", override]
  process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, start_new_session=True)
  path = os.path.join(run_dir, "logs", "learner.csv")
  try:
    deadline = time.time() + 600
    while not (os.path.exists(path) and os.path.getsize(path) > 2000):
      if time.time() > deadline or process.poll() is not None:
        raise RuntimeError(f"the program did not start; see {run_dir}/nodes")
      time.sleep(1)
    from bangbang_acme.stopping import node_pids
    pids = {pid: name.split("/")[0]
            for name, pid in node_pids(os.path.join(run_dir, "nodes")).items()}
    before, start = cpu_seconds(pids), time.time()
    time.sleep(seconds)
    after, wall = cpu_seconds(pids), time.time() - start
    with open(path, newline="") as f:
      rows = list(csv.DictReader(f))
  finally:
    stop_program(process)
  rates = [float(r["learner/sgd_steps_per_second"]) for r in rows[len(rows) // 2:]
           if r["learner/sgd_steps_per_second"] not in ("", "nan")]
  cores = {group: (after[group] - before[group]) / wall for group in sorted(after)}
  return statistics.median(rates), cores


def alone(config):
  from bangbang_acme import builder
  from bangbang_acme.agents.mpo import learning
  environment = builder.make_env(config)
  networks = builder.make_networks(config, environment)
  head = config.head
  obs = environment.observation_spec().shape[0]
  act = environment.action_spec().shape[0]
  k = config.mpo.steps_per_update
  batch = make_batch(head, config.mpo.batch_size, config.mpo.sequence_length, obs, act,
                     np.random.default_rng(0), leading=(k,) if k > 1 else ())
  learner = learning.make_learner(networks, config.mpo, itertools.repeat(batch),
                                  log_seconds=config.learner_log_seconds)

  def step():
    learner.step()
    jax.block_until_ready(learner.state.policy_params)
  step()  # compile
  cpu, start = time.process_time(), time.perf_counter()
  rates = alternating_rates({"learner": (step, k, lambda: learner.state.policy_params)},
                            steps=max(10, 40 // k) * k, repeats=1)
  return rates["learner"][0], (time.process_time() - cpu) / (time.perf_counter() - start)


def _serve(config, ports, stop):
  """A Reverb server with the config's table and no rate limiter, until `stop` is set."""
  import reverb
  from bangbang_acme import builder
  tables = builder.make_tables(config, builder.make_env(config),
                               limiter=reverb.rate_limiters.MinSize(1))
  server = reverb.Server(tables)
  ports.put(server.port)
  stop.wait()
  server.stop()


@contextlib.contextmanager
def filled_server(config, episodes: int = 3):
  """Yields (address, pid) of a Reverb server of the config's table with no rate limiter, in
  a process of its own (as in the program), filled by `episodes` episodes of an untrained
  actor."""
  import multiprocessing
  import reverb
  from bangbang_acme import builder, loops, replay, runs
  context = multiprocessing.get_context("spawn")
  ports, stop = context.Queue(), context.Event()
  server = context.Process(target=_serve, args=(config, ports, stop), daemon=True)
  server.start()
  try:
    try:
      address = f"localhost:{ports.get(timeout=120)}"
    except queue.Empty:
      raise RuntimeError("the replay server process gave no port within 120 s (exit code "
                         f"{server.exitcode}); its error is printed above") from None
    environment = builder.make_env(config)
    networks = builder.make_networks(config, environment)
    adder = builder.make_adder(config, reverb.Client(address))
    params, _ = networks.init(jax.random.PRNGKey(0))
    actor = builder.make_actor(config, networks, runs.FixedSource(params), adder)
    for _ in range(episodes):
      loops.run_episode(environment, actor, learning=True)
    replay.close_adder(adder)
    yield address, server.pid
  finally:
    stop.set()
    server.join(30)


def from_replay(config, seconds: float):
  """(SGD steps/s, cores of the learner's process, cores of the server's) of the same learner
  fed by the Reverb dataset over gRPC, with no actors: a server of the config's table in its
  own process (as in the program) with no rate limiter, filled by three episodes of an
  untrained actor. What the data path alone costs the learner."""
  from bangbang_acme import builder
  with filled_server(config) as (address, server_pid):
    networks = builder.make_networks(config, builder.make_env(config))
    iterator = builder.make_iterator(config, address)
    learner = builder.make_learner(config, networks, iterator)
    for _ in range(3):  # compile, and let the dataset fill its prefetch buffer
      learner.step()
    jax.block_until_ready(learner.state.policy_params)
    pids = {os.getpid(): "learner", server_pid: "replay"}
    steps, before, start = 0, cpu_seconds(pids), time.perf_counter()
    while time.perf_counter() - start < seconds:
      learner.step()
      steps += config.mpo.steps_per_update
    jax.block_until_ready(learner.state.policy_params)
    wall = time.perf_counter() - start
    after = cpu_seconds(pids)
    iterator.close()
    return (steps / wall, (after["learner"] - before["learner"]) / wall,
            (after["replay"] - before["replay"]) / wall)


def main():
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                   formatter_class=argparse.ArgumentDefaultsHelpFormatter)
  parser.add_argument("--config", default="configs/cartpole_swingup.toml", help="TOML file")
  parser.add_argument("--seconds", type=float, default=60.0, help="measurement window")
  parser.add_argument("--variant", action="append", default=[],
                      help="comma-separated overrides for one more program run")
  args = parser.parse_args()
  from bangbang_acme.experiment import load_config
  print(f"{args.config}, 2 actors, {args.seconds:.0f} s windows; jax on "
        f"{jax.devices()[0].platform}")
  print(f"{'overrides':>40} {'in program':>11} {'alone':>7} {'ratio':>6} {'from replay':>12} "
        f"{'ratio':>6}")
  for variant in [""] + args.variant:
    overrides = [v for v in variant.split(",") if v]
    config = load_config(args.config, overrides)
    inside, cores = in_program(args.config, args.seconds, overrides)
    by_itself, alone_cores = alone(config)
    fed, fed_cores, fed_replay = from_replay(config, min(args.seconds, 20.0))
    print(f"{variant or '(defaults)':>40} {inside:11.2f} {by_itself:7.2f} "
          f"{inside / by_itself:6.2f} {fed:12.2f} {fed / by_itself:6.2f}", flush=True)
    idle = (os.cpu_count() or 1) - sum(cores.values())
    print(" " * 8 + "cores: " + ", ".join(f"{g} {c:.2f}" for g, c in cores.items())
          + f", idle {idle:.2f} (of {os.cpu_count()}); alone: {alone_cores:.2f}; "
          f"from replay: {fed_cores:.2f} (its server {fed_replay:.2f})", flush=True)
    # CPU milliseconds per SGD step: what each part costs, and the rate 2 cores allow if
    # nothing ever waited (the learner's share in the program includes its data path).
    per_step = {g: 1000 * c / inside for g, c in cores.items() if c > 0.005}
    bound = 1000 * (os.cpu_count() or 1) / sum(per_step.values())
    print(" " * 8 + "CPU ms per SGD step: " + ", ".join(
        f"{g} {ms:.1f}" for g, ms in per_step.items()) +
        f"; alone {1000 * alone_cores / by_itself:.1f}, from replay {1000 * fed_cores / fed:.1f}"
        f" (its server {1000 * fed_replay / fed:.1f})"
        f"; all cores busy would give {bound:.1f} SGD/s ({bound / by_itself:.2f} of alone)",
        flush=True)
  print("columns: SGD steps/s (a fused step of K counts K); 'from replay': the learner fed by "
        "a Reverb dataset with no actors and no rate limiter")


if __name__ == "__main__":
  main()
