"""Actor throughput: env steps/s of the actor loop (policy + SequenceAdder into a local Reverb
server) beside raw dm_control stepping of the same task, measured side by side in this run.

Raw: `dm_control.suite.load(domain, task)` stepped with uniform random actions, nothing else.
Actor loop: the environment as the agent sees it (our wrappers), `acting.Actor` with the numpy
or the jitted-JAX forward pass, and a sequence writer into a Reverb table whose limiter never
blocks (no learner here): our `replay.SequenceWriter` (the default) or Acme's `SequenceAdder`;
`numpy+none` writes nothing, the actor's ceiling with free replay writes.

This machine's speed drifts by up to 2x within minutes, so raw and actor stepping alternate in
blocks of --steps, --repeats times per column; each ratio is the median of the ratios of
neighbouring blocks, and each rate the median of its blocks. Prints steps/s and the ratio to
raw per task.

  .venv/bin/python bench/actor.py [--steps 1000] [--repeats 5] [--tasks cartpole:swingup,...]
"""
import argparse
import time

from bangbang_acme.cli import HelpFormatter
from bangbang_acme import _quiet  # noqa: F401

import jax
import numpy as np
import reverb
from dm_control import suite

from bangbang_acme import acting, builder, replay
from bangbang_acme.cli import split_list
from bangbang_acme.experiment import ExperimentConfig


class Params:
  def __init__(self, params):
    self._params = params

  def get_variables(self, names):
    return [self._params for _ in names]


def raw_stepper(task: str, seed: int = 0):
  """`run(n)`: n more steps of the bare dm_control task with uniform random actions."""
  domain, name = task.split(":")
  env = suite.load(domain, name, task_kwargs={"random": seed})
  spec = env.action_spec()
  rng = np.random.default_rng(seed)
  env.reset()

  def run(n):
    for _ in range(n):
      if env.step(rng.uniform(spec.minimum, spec.maximum)).last():
        env.reset()
  return run


def actor_stepper(config: ExperimentConfig, backend: str, adder_kind: str = "own"):
  """`run(n)`: n more steps of the actor loop into a local Reverb server; and `close()`."""
  env = builder.make_env(config)
  networks = builder.make_networks(config, env)
  params, _ = networks.init(jax.random.PRNGKey(0))
  tables = replay.make_tables(replay.environment_spec(env), config.replay,
                              config.mpo.sequence_length, config.mpo.batch_size,
                              limiter=reverb.rate_limiters.MinSize(1))
  server = reverb.Server(tables, port=None)
  client = reverb.Client(f"localhost:{server.port}")
  adder = None if adder_kind == "none" else replay.make_adder(
      client, config.mpo.sequence_length, config.replay, adder_kind)
  actor = acting.Actor(networks, Params(params), seed=0, adder=adder, backend=backend,
                       variable_update_period=config.variable_update_period)
  warm = acting.Actor(networks, Params(params), seed=0, backend=backend)
  for _ in range(50):  # compile (JAX) and warm up
    warm.select_action(env.reset().observation)
  state = {"ts": env.reset()}
  actor.observe_first(state["ts"])

  def run(n):
    ts = state["ts"]
    for _ in range(n):
      action = actor.select_action(ts.observation)
      ts = env.step(action)
      actor.observe(action, ts)
      actor.update()
      if ts.last():
        ts = env.reset()
        actor.observe_first(ts)
    state["ts"] = ts

  def close():
    if adder is not None:
      adder.reset()
      replay.close_adder(adder)
    server.stop()
  return run, close


def rate(run, steps: int) -> float:
  start = time.perf_counter()
  run(steps)
  return steps / (time.perf_counter() - start)


def side_by_side(raw_run, actor_run, steps: int, repeats: int):
  """(median raw rate, median actor rate, median ratio of neighbouring blocks)."""
  raw_run(steps // 4)
  actor_run(steps // 4)  # warm both
  raws, actors = [], []
  for _ in range(repeats):
    raws.append(rate(raw_run, steps))
    actors.append(rate(actor_run, steps))
  ratios = [a / r for a, r in zip(actors, raws)]
  return float(np.median(raws)), float(np.median(actors)), float(np.median(ratios))


def main():
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                   formatter_class=HelpFormatter)
  parser.add_argument("--tasks", nargs="+", default=["cartpole:swingup", "walker:walk",
                                                     "humanoid:walk"], help="domain:task names")
  parser.add_argument("--head", default="bang_bang", help="policy head")
  parser.add_argument("--steps", type=int, default=1000, help="steps per block")
  parser.add_argument("--repeats", type=int, default=5, help="blocks of each, alternating")
  args = parser.parse_args()
  print(f"policy {args.head}, {args.repeats} alternating blocks of {args.steps} steps per "
        f"column, JAX on {jax.devices()[0].platform}")
  columns = [("numpy", "acme"), ("numpy", "own"), ("jax", "own"), ("numpy", "none")]
  print(f"{'task':<18} {'raw':>8}" + "".join(f" {b + '+' + a:>10} {'ratio':>6}"
                                           for b, a in columns))
  for task in split_list(args.tasks):
    config = ExperimentConfig(task=task, policy=args.head)
    raw_run = raw_stepper(task)
    raws, cells = [], ""
    for backend, kind in columns:
      actor_run, close = actor_stepper(config, backend, kind)
      raw, actor, ratio = side_by_side(raw_run, actor_run, args.steps, args.repeats)
      close()
      raws.append(raw)
      cells += f" {actor:10.0f} {ratio:6.2f}"
    print(f"{task:<18} {np.median(raws):8.0f}" + cells, flush=True)
  print("raw: the median of its blocks over all columns; ratio: actor / raw, the median over "
        "neighbouring blocks")


if __name__ == "__main__":
  main()
