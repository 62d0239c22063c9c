"""The launcher of the distributed program: checks the run directory, starts the Launchpad
program with local processes, shows progress from the counter's and evaluator's files, and stops
the nodes itself, in order, on Ctrl-C, SIGTERM, the step limit or a node's failure.

The stop: first the actors and the evaluator (nothing more enters replay), then the learner
(its final checkpoint), then the counter and the replay server (theirs). Each stage gets
`STAGE_SECONDS` before its stragglers are killed. Afterwards the launcher records every node's
exit code in `nodes/exit_codes.json`, checks which final checkpoints exist and verify, and says
so: it claims only what it found.
"""
from __future__ import annotations

import csv
import glob
import json
import os
import re
import signal
import sys
import threading
import time

from bangbang_acme import checkpoint, loopback, nodes, runs
from bangbang_acme.experiment import ExperimentConfig
from bangbang_acme.runs import prepare_run_dir
from bangbang_acme.progress import Progress
from bangbang_acme.run_dir import atomic_write
from bangbang_acme.stopping import StopRequest

STOP_ORDER = (("actor", "evaluator"), ("learner",), ("counter", "replay"))
STAGE_SECONDS = 15.0
EXIT_CODES_FILE = "exit_codes.json"  # in <run_dir>/nodes/


def read_counts(run_dir: str) -> dict:
  """The counter node's last saved counts ({} before its first save)."""
  try:
    with open(os.path.join(run_dir, nodes.COUNTER_FILE)) as f:
      return json.load(f).get("counts", {})
  except (OSError, ValueError):
    return {}


def _json_file(path: str) -> bool:
  """Whether `path` holds a whole JSON document."""
  try:
    with open(path) as f:
      json.load(f)
    return True
  except (OSError, ValueError):
    return False


def last_evaluation(run_dir: str):
  try:
    with open(os.path.join(run_dir, "logs", "evaluator.csv"), newline="") as f:
      rows = list(csv.DictReader(f))
  except OSError:
    return None
  return rows[-1] if rows else None


def _show_progress(config: ExperimentConfig, run_dir: str, done: threading.Event):
  progress = Progress(config.num_env_steps, int(read_counts(run_dir).get("env_steps", 0)))
  while not done.wait(2.0):
    counts = read_counts(run_dir)
    evaluation = last_evaluation(run_dir)
    progress.update(int(counts.get("env_steps", 0)), int(counts.get("learner_steps", 0)),
                    float(evaluation["return_mean"]) if evaluation else float("nan"))
  progress.close()


def _say(message: str):
  print(message, file=sys.stderr, flush=True)


def newest_replay_checkpoint(run_dir: str):
  """(path, mtime) of the newest complete Reverb checkpoint (its DONE file), or (None, None)."""
  done = glob.glob(os.path.join(run_dir, "replay", "*", "DONE"))
  if not done:
    return None, None
  newest = max(done, key=os.path.getmtime)
  return os.path.dirname(newest), os.path.getmtime(newest)


def last_error(log_path: str) -> str:
  """The last error a node's log reports: our `failed:` line or a traceback's last line."""
  try:
    with open(log_path, errors="replace") as f:
      lines = f.read().splitlines()
  except OSError:
    return ""
  for line in reversed(lines):
    if "] failed: " in line:
      return line.split("] failed: ", 1)[1].strip()
  for line in reversed(lines):
    if re.match(r"^([\w.]+\.)?\w*(Error|Exception|Exit)\b.*", line):
      return line.strip()
  return ""


class Supervisor:
  """Watches the node processes and stops them in `STOP_ORDER`."""

  def __init__(self, processes: dict, stop: StopRequest, stage_seconds: float = STAGE_SECONDS):
    self.processes = processes  # {'actor/0': Popen}
    self.stop = stop
    self.stage_seconds = stage_seconds
    self.failed = None  # (name, code) of the first node that failed before a stop
    self.killed = []
    self.stop_began = None
    stop.on_second = self.kill_all

  def wait(self):
    """Until a stop is requested or a node fails; then stops the others."""
    while not self.stop.event.wait(0.2):
      for name, process in self.processes.items():
        code = process.poll()
        if code not in (None, 0):
          self.failed = (name, code)
          self.stop.request(f"{name} failed")
          break
      else:
        if all(p.poll() is not None for p in self.processes.values()):
          self.stop.request("every node ended")
    self.stop_began = time.time()
    self.shutdown()

  def shutdown(self):
    for groups in STOP_ORDER:
      stage = {n: p for n, p in self.processes.items() if n.split("/")[0] in groups}
      for process in stage.values():
        if process.poll() is None:
          _signal(process, signal.SIGTERM)
      deadline = time.time() + self.stage_seconds
      while any(p.poll() is None for p in stage.values()) and time.time() < deadline:
        time.sleep(0.05)
      for name, process in stage.items():
        if process.poll() is None:
          self.killed.append(name)
          _signal(process, signal.SIGKILL)
          process.wait()

  def kill_all(self):
    """A second Ctrl-C: end every node now (the final checkpoints may be lost)."""
    for name, process in self.processes.items():
      if process.poll() is None:
        self.killed.append(name)
        _signal(process, signal.SIGKILL)

  def exit_codes(self) -> dict:
    return {name: process.wait() for name, process in sorted(self.processes.items())}


def _signal(process, sig):
  try:
    process.send_signal(sig)
  except ProcessLookupError:
    pass


def started(log_path: str) -> bool:
  """Whether a node got as far as running (its first log line, from `stopping.watch_parent`)."""
  try:
    with open(log_path, errors="replace") as f:
      return re.search(r"\] pid \d+, launcher pid", f.read()) is not None
  except OSError:
    return False


def check_final_checkpoints(config: ExperimentConfig, run_dir: str, since: float,
                            expected=("learner", "counter", "replay")):
  """([what was written], [what was not]) by the stop that began at `since`, for the nodes in
  `expected` (those that ran: a node stopped during start-up has nothing to save)."""
  written, missing = [], []
  if "learner" in expected:
    try:
      saved = checkpoint.latest(os.path.join(run_dir, "checkpoints"))
    except checkpoint.CheckpointError:
      saved = None
    if saved is not None and os.path.getmtime(saved.path) >= since:
      written.append(f"learner step {saved.meta['learner_steps']} "
                     f"({os.path.relpath(saved.path, run_dir)})")
    else:
      older = f"; the newest good one is at step {saved.meta['learner_steps']}" if saved else ""
      missing.append(f"learner (no final checkpoint{older})")
  counter_path = os.path.join(run_dir, nodes.COUNTER_FILE)
  if "counter" in expected:
    if _json_file(counter_path) and os.path.getmtime(counter_path) >= since:
      written.append(f"counter ({read_counts(run_dir).get('env_steps', 0)} env steps)")
    else:
      missing.append("counter (counter.json not saved at the stop)")
  if config.replay.checkpoint and "replay" in expected:
    path, mtime = newest_replay_checkpoint(run_dir)
    if path is not None and mtime >= since:
      written.append(f"replay ({os.path.relpath(path, run_dir)})")
    else:
      missing.append("replay (no complete checkpoint since the stop"
                     + (f"; the newest complete one is {os.path.relpath(path, run_dir)})"
                        if path else ")"))
  return written, missing


def describe_resume(config: ExperimentConfig, run_dir: str, saved) -> list:
  """What a resumed run starts from, for the terminal."""
  lines = [f"resuming: the learner from step {saved.meta['learner_steps']} "
           f"({os.path.relpath(saved.path, run_dir)})" if saved is not None else
           "no learner checkpoint: the learner starts from step 0"]
  counts = read_counts(run_dir)
  lines.append(f"resuming: the counter from {counts.get('env_steps', 0)} env steps" if counts
               else "no counter checkpoint: counting starts from 0")
  if config.replay.checkpoint:
    path, _ = newest_replay_checkpoint(run_dir)
    lines.append(f"resuming: replay from {os.path.relpath(path, run_dir)}" if path else
                 "no replay checkpoint: replay starts empty")
  return lines


def run(config: ExperimentConfig, run_dir: str, *, num_actors: int, resume: bool = False,
        checkpoint_minutes: float = 10.0, stop: StopRequest = None,
        bind_all_interfaces: bool = False) -> int:
  """Runs the program to its step limit or a stop; returns the exit code. The nodes' servers
  listen on loopback only (bangbang_acme.loopback), unless `bind_all_interfaces`."""
  if sys.version_info[:2] != (3, 10):
    raise ImportError("the distributed program needs Launchpad, which exists for Python 3.10 "
                      "only: run it from the venv that `make setup` creates")
  # Before anything is written: a missing compiler is an error that leaves the run as it was.
  loopback_library = None if bind_all_interfaces else loopback.library()
  stop = stop or StopRequest.install()
  saved = prepare_run_dir(config, run_dir, resume)
  run_dir = os.path.abspath(run_dir)
  if resume:
    for line in describe_resume(config, run_dir, saved):
      _say(line)
    learner_steps = int(saved.meta.get("learner_steps", 0)) if saved is not None else 0
    dropped = runs.trim_logs(run_dir, int(read_counts(run_dir).get("env_steps", 0)),
                             learner_steps)
    if dropped:
      _say("resuming: dropped the log rows past what the run continues from "
           f"({runs.describe_dropped(dropped)})")
  from bangbang_acme import distributed
  log_dir = os.path.join(run_dir, distributed.NODE_LOG_DIR)
  if stop.requested:
    _say(f"stopped ({stop.signal_name}) before the program started; nothing was launched")
    return 0
  program = distributed.make_program(config, run_dir, num_actors=num_actors, resume=resume,
                                     checkpoint_minutes=checkpoint_minutes)
  _say(f"run directory {run_dir}; node logs in {log_dir}/<group>/<index>")
  processes = distributed.launch(program, run_dir, loopback_library=loopback_library)
  supervisor = Supervisor(processes, stop)
  done = threading.Event()
  progress = threading.Thread(target=_show_progress, args=(config, run_dir, done), daemon=True)
  progress.start()
  try:
    supervisor.wait()
  finally:
    done.set()
    progress.join(5)
    if supervisor.stop_began is None:  # an error in the launcher itself: leave nothing behind
      supervisor.stop_began = time.time()
      supervisor.shutdown()
  codes = supervisor.exit_codes()
  try:
    atomic_write(os.path.join(log_dir, EXIT_CODES_FILE), json.dumps(codes, indent=1))
  except OSError as e:
    _say(f"warning: cannot write {EXIT_CODES_FILE}: {e}")
  return _report(config, run_dir, log_dir, supervisor, codes)


def _report(config, run_dir, log_dir, supervisor, codes) -> int:
  stop = supervisor.stop
  ran = {name for name in codes if started(os.path.join(log_dir, name))}
  written, missing = check_final_checkpoints(config, run_dir, supervisor.stop_began,
                                             expected={name.split("/")[0] for name in ran})
  # A node stopped before it ran ends by SIGTERM's default action: it had nothing to save.
  early = sorted(name for name, code in codes.items()
                 if name not in ran and code == -signal.SIGTERM)
  bad = {name: code for name, code in codes.items() if code != 0 and name not in early}
  resume_hint = f"continue with --resume --run_dir {run_dir}"
  lines = []
  if supervisor.failed is not None:
    name, code = supervisor.failed
    error = last_error(os.path.join(log_dir, name))
    lines.append(f"bangbang-launch: a node failed: {name} exited with code {code}"
                 + (f": {error}" if error else "") + f". Its log is {os.path.join(log_dir, name)}."
                 " The program was stopped.")
  for name, code in bad.items():
    if supervisor.failed is None or name != supervisor.failed[0]:
      why = "killed after the stop timed out" if name in supervisor.killed else last_error(
          os.path.join(log_dir, name))
      lines.append(f"bangbang-launch: {name} ended with code {code} during the stop"
                   + (f" ({why})" if why else "") + f"; see {os.path.join(log_dir, name)}")
  if early:
    lines.append("stopped during start-up (nothing to save): " + ", ".join(early))
  if written:
    lines.append("final checkpoints written: " + ", ".join(written))
  if missing:
    lines.append("final checkpoints NOT written: " + "; ".join(missing))
  counts = read_counts(run_dir)
  finished = counts.get("env_steps", 0) >= config.num_env_steps
  if supervisor.failed is not None or bad or missing:
    lines.append(resume_hint + (" (it starts from what is listed as written)" if missing else ""))
    _say("\n" + "\n".join(lines))
    return 1
  evaluation = last_evaluation(run_dir) or {}
  if not finished:
    lines.append(f"stopped ({stop.signal_name}) at {counts.get('env_steps', 0)} env steps; "
                 + resume_hint)
  _say("\n" + "\n".join(lines))
  print(f"done: {counts.get('env_steps', 0)} env steps, {counts.get('learner_steps', 0)} "
        f"learner steps, eval return {float(evaluation.get('return_mean', 'nan')):.1f} ± "
        f"{float(evaluation.get('return_std', 'nan')):.1f}; run directory {run_dir}",
        flush=True)
  return 0
