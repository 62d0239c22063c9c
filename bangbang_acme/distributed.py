"""The Launchpad program: replay, counter, learner, N actors and an evaluator.

The only module that imports Launchpad. Every node is built by the same builder as the
single-process runner (through `bangbang_acme.nodes`), from the same `ExperimentConfig`.

    program = make_program(config, run_dir, num_actors=2)
    launch(program, run_dir)   # local_mp, one log file per node under <run_dir>/nodes/
"""
from __future__ import annotations

import functools
import os

import launchpad as lp
from launchpad.launch import worker_manager
from launchpad.launch.run_locally import launch_local_output_to_files
from launchpad.nodes.python.local_multi_processing import PythonProcess

from bangbang_acme import builder, nodes
from bangbang_acme.experiment import ExperimentConfig

NODE_LOG_DIR = "nodes"  # in the run directory: <group>/<index> per node process
GROUPS = ("replay", "counter", "learner", "actor", "evaluator")


class ReplayNode(lp.ReverbNode):
  """Launchpad's Reverb node, plus a checkpoint when the program stops (upstream's node only
  checkpoints on its timer) and the parent watch that every node has."""

  def run(self):
    import reverb
    from launchpad import address as lp_address
    stop = lp.stop_event()
    nodes.watch_parent("replay", stop)
    server = reverb.Server(
        tables=self._priority_tables_fn(),
        port=lp_address.get_port_from_address(self._address.resolve()),
        checkpointer=self._checkpoint_ctor() if self._checkpoint_ctor else None)
    client = server.localhost_client()
    minutes = self._checkpoint_time_delta_minutes
    while not stop.wait(60 * minutes if minutes else None):
      client.checkpoint()
    if self._checkpoint_ctor is not None:
      nodes.log("replay", f"final checkpoint {client.checkpoint()}")
    server.stop()


def _tables(config: ExperimentConfig):
  return builder.make_tables(config, builder.make_env(config))


def _counter(run_dir, resume):
  return nodes.CounterNode(run_dir, lp.stop_event(), resume=resume)


def _learner(config, run_dir, replay_client, counter, resume, checkpoint_minutes):
  return nodes.LearnerNode(config, run_dir, replay_client.server_address, counter,
                           lp.stop_event(), resume=resume,
                           checkpoint_minutes=checkpoint_minutes)


def _actor(config, run_dir, actor_id, replay_client, learner, counter):
  return nodes.ActorNode(config, run_dir, actor_id, replay_client.server_address, learner,
                         counter, lp.stop_event())


def _evaluator(config, run_dir, learner, counter):
  return nodes.EvaluatorNode(config, run_dir, learner, counter, lp.stop_event(),
                             stop_program=lp.stop)


def make_program(config: ExperimentConfig, run_dir: str, *, num_actors: int = 2,
                 resume: bool = False, checkpoint_minutes: float = 10.0) -> lp.Program:
  if num_actors < 1:
    raise ValueError(f"num_actors must be >= 1, got {num_actors}")
  run_dir = os.path.abspath(run_dir)
  program = lp.Program("bangbang_mpo")
  checkpointer = (functools.partial(builder.make_replay_checkpointer, config, run_dir)
                  if config.replay.checkpoint else None)
  with program.group("replay"):
    replay = program.add_node(ReplayNode(
        functools.partial(_tables, config), checkpoint_ctor=checkpointer,
        checkpoint_time_delta_minutes=max(1, round(checkpoint_minutes))))
  with program.group("counter"):
    counter = program.add_node(lp.CourierNode(_counter, run_dir, resume))
  with program.group("learner"):
    learner = program.add_node(lp.CourierNode(
        _learner, config, run_dir, replay, counter, resume, checkpoint_minutes))
  with program.group("actor"):
    for actor_id in range(num_actors):
      program.add_node(lp.CourierNode(_actor, config, run_dir, actor_id, replay, learner,
                                      counter))
  with program.group("evaluator"):
    program.add_node(lp.CourierNode(_evaluator, config, run_dir, learner, counter))
  return program


def local_resources(learner_device: bool = True) -> dict:
  """Per-group process settings: only the learner may see an accelerator; every process takes
  accelerator memory as needed rather than preallocating it."""
  cpu_only = {"CUDA_VISIBLE_DEVICES": "", "JAX_PLATFORMS": "cpu",
              "XLA_PYTHON_CLIENT_PREALLOCATE": "false"}
  resources = {group: PythonProcess(env=dict(cpu_only)) for group in GROUPS}
  if learner_device:
    resources["learner"] = PythonProcess(env={"XLA_PYTHON_CLIENT_PREALLOCATE": "false"})
  return resources


def launch(program: lp.Program, run_dir: str) -> worker_manager.WorkerManager:
  """Starts the program with local processes, each node's output in
  `<run_dir>/nodes/<group>/<index>`; returns Launchpad's worker manager (call `.wait()`)."""
  from absl import flags
  if not flags.FLAGS.is_parsed():
    flags.FLAGS.mark_as_parsed()  # Launchpad reads its absl flags' defaults
  # Read by Launchpad at import time; set here for the launch that follows.
  launch_local_output_to_files._LOGGING_DIR = os.path.join(os.path.abspath(run_dir),
                                                           NODE_LOG_DIR)
  return lp.launch(program, launch_type=lp.LaunchType.LOCAL_MULTI_PROCESSING,
                   terminal="output_to_files", local_resources=local_resources())
