"""The program's node groups as services of their own: one node per process, each finding its
peers at addresses (`host:port`) it is given, not through a Launchpad launch. This is how
`docker/docker-compose.yml` runs a program, one service per node group, and how a program's
nodes can be placed on several hosts. The one-machine path (`bangbang-launch`, Launchpad's
local_mp in `bangbang_acme.distributed`) does not use it; both run the same node objects
(`bangbang_acme.nodes`).

    bangbang-node init --run_dir R [experiment flags]   # writes or checks R/config.json, exits
    bangbang-node replay --run_dir R                      # listens on --port (default 8000)
    bangbang-node counter --run_dir R                     # 8001
    bangbang-node learner --run_dir R --replay H:8000 --counter H:8001           # 8002
    bangbang-node actor --run_dir R --replay H:8000 --counter H:8001 --learner H:8002
    bangbang-node evaluator --run_dir R --counter H:8001 --learner H:8002

Every flag also reads an environment variable (BBA_RUN_DIR, BBA_REPLAY_ADDRESS, ...; `--help`).

Stopping. A SIGTERM (`docker compose stop`) stops one service: final checkpoint, exit code 0.
At the step limit the evaluator asks the counter to stop the program; every other service asks
the counter every `--poll_seconds` and stops when told, and the counter stops
`COUNTER_GRACE_SECONDS` later, so that the learner's final checkpoint still gets its counts.

Actor ids (each actor's seed offset and log name): `--actor_id`, or else the counter hands one
out per host name and pid, or per host name alone with BBA_ACTOR_NAME=host (a scaled compose
service gives its replicas no index, but each its own host name), and keeps the map in
`<run_dir>/nodes/actor_ids.json`, so a restarted container keeps its id. A name the
counter has not seen takes the smallest id that no actor has claimed since the counter started.
"""
from __future__ import annotations

import argparse
import json
import os
import shlex
import socket
import sys
import threading
import time

GROUPS = ("init", "replay", "counter", "learner", "actor", "evaluator")
PORTS = {"replay": 8000, "counter": 8001, "learner": 8002}
PEERS = {"replay": ("counter",), "counter": (), "learner": ("replay", "counter"),
         "actor": ("replay", "counter", "learner"), "evaluator": ("counter", "learner")}
ACTOR_IDS_FILE = "actor_ids.json"  # in <run_dir>/nodes/
COUNTER_GRACE_SECONDS = 20.0


def _env(name: str, default=None):
  return os.environ.get(f"BBA_{name.upper()}", default)


def parser() -> argparse.ArgumentParser:
  p = argparse.ArgumentParser(
      prog="bangbang-node", formatter_class=argparse.RawDescriptionHelpFormatter,
      description="Run one node group of the distributed program as a service of its own, "
      "finding its peers at the addresses given (docker/docker-compose.yml runs one per "
      "service). `bangbang-node init` first: it writes the run directory's config (or checks "
      "it, to resume). Each flag defaults to its environment variable, shown in brackets.",
      epilog="The experiment flags of `init` are bangbang-launch's (--task, --config, --head, "
      "--agent, --seed, --num_env_steps, --set, ...); BBA_ARGS adds more, shell-quoted.")
  p.add_argument("group", choices=GROUPS, help="the node group this process runs")
  p.add_argument("--run_dir", default=_env("run_dir"),
                 help="the run directory, on storage every service sees [BBA_RUN_DIR]")
  p.add_argument("--port", type=int, default=_env("port"),
                 help="the port this service listens on (default: replay 8000, counter 8001, "
                 "learner 8002) [BBA_PORT]")
  for peer in PORTS:
    p.add_argument(f"--{peer}", default=_env(f"{peer}_address", f"localhost:{PORTS[peer]}"),
                   help=f"host:port of the {peer} service [BBA_{peer.upper()}_ADDRESS]")
  p.add_argument("--actor_id", type=int, default=_env("actor_id"),
                 help="this actor's id (default: handed out by the counter) [BBA_ACTOR_ID]")
  p.add_argument("--bind_all_interfaces", action="store_true",
                 default=_env("bind_all_interfaces", "") not in ("", "0"),
                 help="listen on every network interface, as peers on other hosts or "
                 "containers need (default: loopback only) [BBA_BIND_ALL_INTERFACES=1]")
  p.add_argument("--peer_timeout", type=float, default=float(_env("peer_timeout", 180)),
                 help="seconds to wait for the peers to listen before giving up "
                 "[BBA_PEER_TIMEOUT]")
  p.add_argument("--poll_seconds", type=float, default=float(_env("poll_seconds", 2)),
                 help="how often a service asks the counter whether the program is stopping "
                 "[BBA_POLL_SECONDS]")
  p.add_argument("--checkpoint_minutes", type=float,
                 default=float(_env("checkpoint_minutes", 10)),
                 help="minutes between learner and replay checkpoints [BBA_CHECKPOINT_MINUTES]")
  return p


def _fail(message: str) -> int:
  print(f"bangbang-node: error: {message}", file=sys.stderr, flush=True)
  return 2


def _wait_for(name: str, address: str, timeout: float):
  """Until something listens at `address` (host:port); a TimeoutError that says what to do."""
  host, _, port = address.rpartition(":")
  deadline = time.time() + timeout
  while True:
    try:
      with socket.create_connection((host or "localhost", int(port)), timeout=2):
        return
    except (OSError, ValueError) as e:
      if time.time() > deadline:
        raise TimeoutError(
            f"nothing listens at {address}, the {name} service, after {timeout:.0f} s ({e}): "
            f"start it (docker compose ps), or give its address with --{name}") from None
      time.sleep(0.5)


def _check_port(group: str, port: int):
  """A ValueError that says what to do when `port` is taken (checked before anything is
  built: a taken port otherwise surfaces as Courier's "Failed to start Courier gRPC server")."""
  with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
    # As the servers bind: a port that a stopped server's connections still hold (TIME_WAIT,
    # for a minute after a restart) is free; one that something listens on is not.
    probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
      probe.bind(("", port))
    except OSError as e:
      raise ValueError(f"the {group} service cannot listen on port {port} ({e.strerror}): stop "
                       "what uses it, or give this service another --port (and its peers the "
                       "new address)") from None


def _init(args, extra) -> int:
  """Writes the run directory's config (a new run) or checks the one there (a resume)."""
  from bangbang_acme import checkpoint, cli
  from bangbang_acme.run_dir import RunDirError
  from bangbang_acme.runs import prepare_run_dir
  flags = cli._parser("bangbang-node init", "").parse_args(
      extra + shlex.split(_env("args", "")))
  flags.run_dir = args.run_dir
  flags.resume = os.path.exists(os.path.join(args.run_dir, "config.json"))
  try:
    config, _ = cli._experiment(flags, "bangbang-node init")
    # The services train, each in a container of its own: this one-shot process holds no lock.
    saved = prepare_run_dir(config, args.run_dir, flags.resume, lock=False)
  except (ValueError, FileExistsError, checkpoint.CheckpointError, RunDirError) as e:
    return _fail(e)
  os.makedirs(os.path.join(args.run_dir, "nodes"), exist_ok=True)
  print(f"bangbang-node init: {'resuming' if flags.resume else 'new run'} in {args.run_dir} "
        f"({config.task}, {config.agent}, {config.policy}, seed {config.seed}, "
        f"{config.num_env_steps} env steps)"
        + (f"; the learner from step {saved.meta['learner_steps']}" if saved else ""),
        flush=True)
  return 0


def _saved_config(run_dir: str):
  from bangbang_acme.runs import read_config
  try:
    return read_config(run_dir)
  except FileNotFoundError:
    raise FileNotFoundError(f"{os.path.join(run_dir, 'config.json')} does not exist: run "
                            f"`bangbang-node init --run_dir {run_dir} [experiment flags]` "
                            "first") from None


def _follow_program_stop(counter, stop: threading.Event, seconds: float, label: str):
  """Sets `stop` once the counter says the program is stopping (a counter that does not answer
  is asked again: it may be restarting)."""
  from bangbang_acme.stopping import log

  def poll():
    while not stop.wait(seconds):
      try:
        if counter.stop_requested():
          log(label, "the program is stopping (the counter says so)")
          stop.set()
      except Exception:  # pylint: disable=broad-except
        pass
  threading.Thread(target=poll, name=f"{label}-program-stop", daemon=True).start()


def _serve(instance, port: int):
  """A Courier server exposing `instance`'s public methods, as Launchpad's CourierNode does."""
  from launchpad.nodes.courier import courier_utils
  server = courier_utils.make_courier_server(instance, port=port)
  server.Start()
  return server


class ServiceCounter:
  """The counter node with what separate services need besides: a program-wide stop request
  and actor ids by host name."""

  def __init__(self, run_dir: str, stop: threading.Event,
               grace_seconds: float = COUNTER_GRACE_SECONDS):
    from bangbang_acme import nodes
    self._node = nodes.CounterNode(run_dir, stop, resume=True, exit_process=True)
    self._stop = stop
    self._grace = grace_seconds
    self._stop_reason = None
    self._ids_path = os.path.join(run_dir, "nodes", ACTOR_IDS_FILE)
    self._lock = threading.Lock()
    try:
      with open(self._ids_path) as f:
        self._ids = {str(k): int(v) for k, v in json.load(f).items()}
    except (OSError, ValueError, AttributeError):
      self._ids = {}
    self._claimed = set()  # host names that claimed an id since this counter started

  def increment(self, **counts) -> dict:
    return self._node.increment(**counts)

  def get_counts(self) -> dict:
    return self._node.get_counts()

  def set_counts(self, **counts) -> dict:
    return self._node.set_counts(**counts)

  def request_stop(self, reason: str) -> bool:
    """Stops the program: the other services stop on their next poll, this one after the
    grace period."""
    from bangbang_acme.stopping import log
    with self._lock:
      if self._stop_reason is None:
        self._stop_reason = reason
        log("counter", f"stop requested ({reason}); stopping in {self._grace:.0f} s")
        timer = threading.Timer(self._grace, self._stop.set)
        timer.daemon = True
        timer.start()
    return True

  def stop_requested(self) -> bool:
    return self._stop_reason is not None

  def claim_actor_id(self, name: str) -> int:
    from bangbang_acme.run_dir import atomic_write
    with self._lock:
      taken = {self._ids[n] for n in self._claimed if n in self._ids}
      if name not in self._ids:
        actor_id = next(i for i in range(len(taken) + 1) if i not in taken)
        self._ids = {n: i for n, i in self._ids.items() if i != actor_id}
        self._ids[name] = actor_id
        atomic_write(self._ids_path, json.dumps(self._ids, indent=1, sort_keys=True))
      self._claimed.add(name)
      return self._ids[name]

  def run(self):
    self._node.run()


def _actor_name() -> str:
  """What the counter knows an actor by: its host name and pid, or with BBA_ACTOR_NAME=host
  (docker-compose.yml) its host name alone: each replica of a scaled service is a container of
  its own, whose host name survives `docker compose stop` and `start` (its pid need not)."""
  host = socket.gethostname()
  return host if _env("actor_name") == "host" else f"{host}:{os.getpid()}"


def _run(args) -> int:
  # TensorFlow before Courier: with Courier imported first, TensorFlow's eager context
  # segfaults as it starts (the learner's TensorBoard writer). Launchpad imports them so.
  import launchpad  # noqa: F401
  import courier
  from bangbang_acme import nodes, stopping
  os.environ[stopping.NODE_ENV] = "1"  # exit codes 0/1 after the final checkpoint
  stopping.without_launcher()
  stop = stopping.StopRequest.install().event  # SIGTERM, SIGINT: the final checkpoint, exit 0
  stopping.starting()  # until the node runs, a SIGTERM ends it at once: nothing to save yet
  label = args.group
  port = args.port or PORTS.get(args.group)
  try:
    config = _saved_config(args.run_dir)
    if args.group in PORTS:
      _check_port(args.group, port)
    for peer in PEERS[args.group]:
      _wait_for(peer, getattr(args, peer), args.peer_timeout)
  except (FileNotFoundError, TimeoutError, ValueError) as e:
    return _fail(e)
  clients = {peer: courier.Client(getattr(args, peer)) for peer in ("counter", "learner")
             if peer in PEERS[args.group]}
  if "counter" in clients:
    _follow_program_stop(clients["counter"], stop, args.poll_seconds, label)
  run_dir = os.path.abspath(args.run_dir)
  if args.group == "replay":
    nodes.serve_replay(config, run_dir, port, stop, args.checkpoint_minutes, exit_process=True)
  elif args.group == "counter":
    counter = ServiceCounter(run_dir, stop)
    server = _serve(counter, port)
    try:
      counter.run()
    finally:
      server.Stop()
  elif args.group == "learner":
    learner = nodes.LearnerNode(config, run_dir, args.replay, clients["counter"], stop,
                                resume=True, checkpoint_minutes=args.checkpoint_minutes,
                                exit_process=True)
    server = _serve(learner, port)  # kept: a Courier server stops when it is collected
    learner.run()
    del server
  elif args.group == "actor":
    actor_id = args.actor_id
    if actor_id is None:
      actor_id = int(clients["counter"].claim_actor_id(_actor_name()))
    stopping.log(f"actor_{actor_id}", f"actor id {actor_id} ({_actor_name()})")
    nodes.ActorNode(config, run_dir, actor_id, args.replay, clients["learner"],
                    clients["counter"], stop, exit_process=True).run()
  elif args.group == "evaluator":
    counter = clients["counter"]
    nodes.EvaluatorNode(
        config, run_dir, clients["learner"], counter, stop, exit_process=True,
        stop_program=lambda: counter.request_stop("evaluator: step limit reached")).run()
  return 0


def main(argv=None) -> int:
  from bangbang_acme import stopping
  stopping.safe_stdio()
  args, extra = parser().parse_known_args(argv)
  if args.group != "init" and extra:
    return _fail(f"unrecognized arguments: {' '.join(extra)}")
  if not args.run_dir:
    return _fail("--run_dir (or BBA_RUN_DIR) is required")
  if argv is None and args.group != "init":
    from bangbang_acme import loopback  # servers on loopback unless asked otherwise
    try:
      loopback.restart_preloaded(args.bind_all_interfaces)
    except loopback.LoopbackError as e:
      return _fail(e)
  if args.group == "init":
    return _init(args, extra)
  return _run(args)


if __name__ == "__main__":
  sys.exit(main())
