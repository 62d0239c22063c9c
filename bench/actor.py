"""Actor throughput: env steps/s of the actor loop (policy + SequenceAdder into a local Reverb
server) beside raw dm_control stepping of the same task, measured side by side in this run.

Raw: `dm_control.suite.load(domain, task)` stepped with uniform random actions, nothing else.
Actor loop: the environment as the agent sees it (our wrappers), `acting.Actor` with the numpy
or the jitted-JAX forward pass, and a sequence writer into a Reverb table whose limiter never
blocks (no learner here): our `replay.SequenceWriter` (the default) or Acme's `SequenceAdder`.
Prints steps/s and the ratio to raw per task.

  .venv/bin/python bench/actor.py [--steps 3000] [--tasks cartpole:swingup,walker:walk,...]
"""
import argparse
import time

from bangbang_acme import _quiet  # noqa: F401

import jax
import numpy as np
import reverb
from dm_control import suite

from bangbang_acme import acting, builder, replay
from bangbang_acme.experiment import ExperimentConfig


class Params:
  def __init__(self, params):
    self._params = params

  def get_variables(self, names):
    return [self._params for _ in names]


def raw_steps_per_second(task: str, steps: int, seed: int = 0) -> float:
  domain, name = task.split(":")
  env = suite.load(domain, name, task_kwargs={"random": seed})
  spec = env.action_spec()
  rng = np.random.default_rng(seed)
  env.reset()
  start = time.perf_counter()
  for _ in range(steps):
    if env.step(rng.uniform(spec.minimum, spec.maximum)).last():
      env.reset()
  return steps / (time.perf_counter() - start)


def actor_steps_per_second(config: ExperimentConfig, steps: int, backend: str,
                           adder_kind: str = "own") -> float:
  env = builder.make_env(config)
  networks = builder.make_networks(config, env)
  params, _ = networks.init(jax.random.PRNGKey(0))
  tables = replay.make_tables(replay.environment_spec(env), config.replay,
                              config.mpo.sequence_length, config.mpo.batch_size,
                              limiter=reverb.rate_limiters.MinSize(1))
  server = reverb.Server(tables, port=None)
  client = reverb.Client(f"localhost:{server.port}")
  adder = replay.make_adder(client, config.mpo.sequence_length, config.replay, adder_kind)
  actor = acting.Actor(networks, Params(params), seed=0, adder=adder, backend=backend,
                       variable_update_period=config.variable_update_period)

  def loop(n):
    ts = env.reset()
    actor.observe_first(ts)
    for _ in range(n):
      action = actor.select_action(ts.observation)
      ts = env.step(action)
      actor.observe(action, ts)
      actor.update()
      if ts.last():
        ts = env.reset()
        actor.observe_first(ts)

  actor_warm = acting.Actor(networks, Params(params), seed=0, backend=backend)
  for _ in range(50):  # compile (JAX) and warm up
    actor_warm.select_action(env.reset().observation)
  start = time.perf_counter()
  loop(steps)
  rate = steps / (time.perf_counter() - start)
  adder.reset()
  replay.close_adder(adder)
  server.stop()
  return rate


def main():
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--tasks", default="cartpole:swingup,walker:walk,humanoid:walk")
  parser.add_argument("--policy", default="bang_bang")
  parser.add_argument("--steps", type=int, default=3000)
  args = parser.parse_args()
  print(f"policy {args.policy}, {args.steps} steps per measurement, JAX on "
        f"{jax.devices()[0].platform}")
  columns = [("numpy", "acme"), ("numpy", "own"), ("jax", "own")]
  print(f"{'task':<18} {'raw':>8}" + "".join(f" {b + '+' + a:>10} {'ratio':>6}"
                                           for b, a in columns))
  for task in args.tasks.split(","):
    config = ExperimentConfig(task=task, policy=args.policy)
    raw = raw_steps_per_second(task, args.steps)
    row = f"{task:<18} {raw:8.0f}"
    for backend, kind in columns:
      rate = actor_steps_per_second(config, args.steps, backend, kind)
      row += f" {rate:10.0f} {rate / raw:6.2f}"
    print(row, flush=True)


if __name__ == "__main__":
  main()
