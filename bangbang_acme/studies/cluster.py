"""A study's runs as tasks on a Ray cluster: `bangbang-study NAME --ray ADDRESS --runs_dir DIR`.

Each run that is not complete is one Ray task that asks for the CPUs one run takes
(`--ray_cpus`). The task runs the command a local study runs for it (`base.run_command`: the
single-process runner or the Launchpad program) as a child process of its worker, into the run
directory under `--runs_dir`, which must be a path that every node of the cluster sees (a
shared filesystem). A node that dies takes the training processes of its tasks with it (each
dies with its worker, PR_SET_PDEATHSIG); Ray runs those tasks again on another node
(`--ray_retries`), and each run resumes from its newest checkpoint in the shared directory.
The study command is the driver: it waits for every task, then analyses the runs as a local
study does. A run that fails (exit code not 0) is not retried: the study says which and where
its log is.

Ray is the `cluster` extra (requirements/cluster.txt): ray 2.48.0, the newest Ray whose
requirements the lock satisfies (2.49 and later need protobuf >= 3.20; TensorFlow 2.8 needs
< 3.20). Every node needs the same installed stack and package as the driver.
"""
from __future__ import annotations

import ctypes
import os
import signal
import socket
import subprocess
import time

from bangbang_acme import runs
from bangbang_acme.studies import base

PR_SET_PDEATHSIG = 1


def _die_with_parent():
  """In the child, before exec: SIGKILL this process when the worker that started it dies, so
  that a retried task never trains beside a lost attempt of itself."""
  ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


class RunFailed(RuntimeError):
  pass


def run_task(options: base.Options, config_dict: dict, directory: str) -> dict:
  """One run, on whichever node Ray placed this task: resumes it if its directory holds one.
  Returns where it ran and whether it completed; raises RunFailed on a non-zero exit."""
  import ray
  from bangbang_acme.experiment import config_from_dict
  config = config_from_dict(config_dict)
  resume = os.path.exists(os.path.join(directory, "config.json"))
  node = ray.get_runtime_context().get_node_id()
  os.makedirs(os.path.dirname(directory), exist_ok=True)
  log_path = directory + ".log"
  start = time.time()
  with open(log_path, "a") as out:
    out.write(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} on {socket.gethostname()}, Ray node "
              f"{node}" + (" (resuming)" if resume else "") + "\n")
    out.flush()
    code = subprocess.run(base.run_command(options, config, directory, resume), stdout=out,
                          stderr=subprocess.STDOUT, preexec_fn=_die_with_parent).returncode
  if code != 0:
    raise RunFailed(f"exited with code {code}; see {log_path}")
  return {"node": node, "resumed": resume, "seconds": time.time() - start,
          "complete": runs.is_complete(directory, config.num_env_steps)}


def train(todo, options: base.Options, log):
  """Runs `todo` ([(spec, config, directory)]) as Ray tasks and waits for all of them."""
  local = {}
  if options.ray.split(":")[0] in ("127.0.0.1", "localhost"):
    # A cluster on loopback is this machine's. Ray rewrites a loopback address to the machine's
    # own IP (services.resolve_ip_for_localhost), where such a cluster does not listen, unless
    # its multi-node mode is off (this variable, for this driver); and the driver attaches to
    # the head's raylet, at the head's address (the task owner's raylet must outlive the others).
    os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    local = {"_node_ip_address": "127.0.0.1"}
  try:
    import ray
  except ImportError:
    raise RuntimeError("--ray needs Ray, the cluster extra: pip install --no-deps -r "
                       "requirements/cluster.txt (make setup does)") from None
  if not options.runs_dir:
    raise ValueError("--ray needs --runs_dir: a path that every node of the cluster sees")
  ray.init(address=options.ray, log_to_driver=False, logging_level="ERROR", **local)
  try:
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    log(f"Ray cluster at {options.ray}: {len(nodes)} node(s), "
        f"{sum(n['Resources'].get('CPU', 0) for n in nodes):.0f} CPUs; "
        f"{options.ray_cpus:g} CPU(s) per run")
    task = ray.remote(num_cpus=options.ray_cpus, max_retries=options.ray_retries,
                      retry_exceptions=False)(run_task)
    pending = {task.remote(options, config.to_dict(), directory): spec.key
               for spec, config, directory in todo}
    failed, stopped = [], []
    while pending:
      done, _ = ray.wait(list(pending), num_returns=1, timeout=5.0)
      for ref in done:
        key = pending.pop(ref)
        try:
          result = ray.get(ref)
        except (RunFailed, ray.exceptions.RayTaskError) as e:
          failed.append(f"{key}: {getattr(e, 'cause', None) or e}")
          continue
        except ray.exceptions.RayError as e:  # lost more often than --ray_retries allows
          failed.append(f"{key}: {type(e).__name__}: {e}")
          continue
        if result["complete"]:
          log(f"finished {key} on Ray node {result['node'][:8]} in {result['seconds']:.0f} s"
              + (" (resumed)" if result["resumed"] else ""))
        else:
          stopped.append(key)
  except KeyboardInterrupt:
    raise base.StudyInterrupted("stopped; the tasks on the cluster go on until they end (ray "
                                "job / ray stop to end them); run the same command again to "
                                "continue") from None
  finally:
    ray.shutdown()
  if failed:
    raise RuntimeError("runs failed:\n  " + "\n  ".join(failed))
  if stopped:
    raise base.StudyInterrupted(f"stopped ({', '.join(stopped)} ended before its budget); run "
                                "the same command again to continue where it stopped")
