"""The Launchpad program: replay, counter, learner, N actors and an evaluator.

The only module that imports Launchpad. Every node is built by the same builder as the
single-process runner (through `bangbang_acme.nodes`), from the same `ExperimentConfig`.

    program = make_program(config, run_dir, num_actors=2)
    processes = launch(program, run_dir)  # local_mp, one log file per node under <run_dir>/nodes/
"""
from __future__ import annotations

import contextlib
import functools
import io
import os
from typing import Optional

import launchpad as lp
from launchpad.launch import worker_manager
from launchpad.launch.run_locally import launch_local_output_to_files
from launchpad.nodes.python.local_multi_processing import PythonProcess

from bangbang_acme import builder, loopback, nodes, stopping
from bangbang_acme.experiment import ExperimentConfig

NODE_LOG_DIR = "nodes"  # in the run directory: <group>/<index> per node process
GROUPS = ("replay", "counter", "learner", "actor", "evaluator")


class ReplayNode(lp.ReverbNode):
  """Launchpad's Reverb node with the server made by the builder (the single-process runner's
  code path: its checkpoint errors say what to do), a checkpoint every `checkpoint_minutes` and
  at stop, the parent watch that every node has, and exit code 0 only once the final checkpoint
  is written."""

  def __init__(self, config: ExperimentConfig, run_dir: str, checkpoint_minutes: float):
    super().__init__(functools.partial(_tables, config))
    self._config = config
    self._run_dir = run_dir
    self._minutes = max(1, round(checkpoint_minutes))

  def run(self):
    from launchpad import address as lp_address
    stopping.starting(lp.stop_event())
    nodes.serve_replay(self._config, self._run_dir, lp_address.get_port_from_address(
        self._address.resolve()), lp.stop_event(), self._minutes,
        exit_process=stopping.in_node_process())


def _lower_priority(config: ExperimentConfig):
  """Lets actors and the evaluator yield the cores to the learner (`actor_niceness`). Off by
  default: on 2 cores, three alternating pairs of 45 s program runs gave the sampled learner
  16.6/16.5, 15.5/15.5 and 7.3/7.3 SGD/s at niceness 10/0; with enumerated actions, three
  pairs gave 95.0/83.0, 93.9/92.5 and 95.7/90.7 at 19/0 (docs/speed.md), a gain inside
  the learning runs' spread that no learning run has checked."""
  if stopping.in_node_process() and config.actor_niceness:
    os.nice(config.actor_niceness)


def _tables(config: ExperimentConfig):
  return builder.make_tables(config, builder.make_env(config))


def _counter(run_dir, resume):
  stopping.starting(lp.stop_event())
  return nodes.CounterNode(run_dir, lp.stop_event(), resume=resume,
                           exit_process=stopping.in_node_process())


def _learner(config, run_dir, replay_client, counter, resume, checkpoint_minutes):
  stopping.starting(lp.stop_event())
  return nodes.LearnerNode(config, run_dir, replay_client.server_address, counter,
                           lp.stop_event(), resume=resume,
                           checkpoint_minutes=checkpoint_minutes,
                           exit_process=stopping.in_node_process())


def _actor(config, run_dir, actor_id, replay_client, learner, counter):
  stopping.starting(lp.stop_event())
  _lower_priority(config)
  return nodes.ActorNode(config, run_dir, actor_id, replay_client.server_address, learner,
                         counter, lp.stop_event(), exit_process=stopping.in_node_process())


def _evaluator(config, run_dir, learner, counter):
  stopping.starting(lp.stop_event())
  _lower_priority(config)
  return nodes.EvaluatorNode(config, run_dir, learner, counter, lp.stop_event(),
                             stop_program=lp.stop,
                             exit_process=stopping.in_node_process())


def make_program(config: ExperimentConfig, run_dir: str, *, num_actors: int = 2,
                 resume: bool = False, checkpoint_minutes: float = 10.0) -> lp.Program:
  if num_actors < 1:
    raise ValueError(f"num_actors must be >= 1, got {num_actors}")
  run_dir = os.path.abspath(run_dir)
  program = lp.Program(f"bangbang_{config.agent}")
  with program.group("replay"):
    replay = program.add_node(ReplayNode(config, run_dir, checkpoint_minutes))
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


def local_resources(learner_device: bool = True, loopback_library: Optional[str] = None) -> dict:
  """Per-group process settings: only the learner may see an accelerator; every process takes
  accelerator memory as needed rather than preallocating it; each knows it is a node; with
  `loopback_library` (bangbang_acme.loopback), each node's servers listen on loopback only."""
  common = {"XLA_PYTHON_CLIENT_PREALLOCATE": "false", stopping.NODE_ENV: "1"}
  if loopback_library:
    common.update(loopback.preload_env(loopback_library))
  cpu_only = {"CUDA_VISIBLE_DEVICES": "", "JAX_PLATFORMS": "cpu", **common}
  resources = {group: PythonProcess(env=dict(cpu_only)) for group in GROUPS}
  if learner_device:
    resources["learner"] = PythonProcess(env=dict(common))
  return resources


def launch(program: lp.Program, run_dir: str, loopback_library: Optional[str] = None) -> dict:
  """Starts the program with local processes, each node's output in
  `<run_dir>/nodes/<group>/<index>`; returns {'actor/0': subprocess.Popen, ...}. The nodes'
  servers listen on loopback only when `loopback_library` is given (`loopback.library()`).

  Launchpad's own signal handling stays out of this process: its SIGINT/SIGTERM handlers print
  (and die on a closed stdout), and its stop ends in a SIGKILL of the whole runtime, launcher
  included, after 10 s. The launcher (`bangbang_acme.launcher`) stops the nodes itself. The
  nodes start with SIGINT blocked (see `bangbang_acme.stopping`)."""
  import atexit
  import signal
  from absl import flags
  if not flags.FLAGS.is_parsed():
    flags.FLAGS.mark_as_parsed()  # Launchpad reads its absl flags' defaults
  # Read by Launchpad at import time; set here for the launch that follows.
  launch_local_output_to_files._LOGGING_DIR = os.path.join(os.path.abspath(run_dir),
                                                           NODE_LOG_DIR)
  if worker_manager._SIGNAL_HANDLERS is None:  # pinned Launchpad 0.5.2: registered, never run
    worker_manager._SIGNAL_HANDLERS = {sig: set() for sig in (
        signal.SIGTERM, signal.SIGQUIT, signal.SIGINT, signal.SIGALRM, signal.SIGUSR1)}
  # Launchpad prints where each log goes; the launcher says it in one line.
  with stopping.blocked_sigint(), contextlib.redirect_stdout(io.StringIO()):
    manager = lp.launch(program, launch_type=lp.LaunchType.LOCAL_MULTI_PROCESSING,
                        terminal="output_to_files",
                          local_resources=local_resources(loopback_library=loopback_library))
  atexit.unregister(manager.wait)  # the launcher waits for (and reaps) the nodes itself
  return {name: process for name, processes in manager._active_workers.items()
          for process in processes}
