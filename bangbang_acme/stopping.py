"""Stop requests that are never lost, for the launcher and for node processes.

Launcher: `StopRequest.install()` turns SIGINT/SIGTERM into a request that a thread of its
own records (never the handler: it could wait forever for a lock the main thread holds).
It raises nothing, so a Ctrl-C that lands inside a callback (JAX's garbage-collection hook prints
and swallows exceptions) is never lost, and it prints nothing, so a closed stdout cannot break
it. The launcher's main loop reads the request and stops the program itself.
`safe_stdio()` makes a closed stdout or stderr (a dead `tee`, a log collector that exited)
harmless: the first failed write points that descriptor at /dev/null.

Nodes: the launcher starts node processes with SIGINT blocked (`blocked_sigint`), and it stays
blocked: the launcher alone reacts to Ctrl-C and stops the nodes in order, with SIGTERM. Until a
node runs (`mark_running`), SIGTERM keeps its default action: a node still starting has nothing
to save and ends at once (exit -15), even while blocked in C++ code (a gRPC connect). Once it
runs, Launchpad's handler sets the node's stop event and the node writes its final checkpoint.

Running a node: `watch_parent` (stop when the launcher is gone), `run_until_stopped` (work in a
thread, the final checkpoint in the calling one) and `log`, a node log line that never raises.
"""
from __future__ import annotations

import contextlib
import errno
import os
import signal
import sys
import threading
import time
import traceback

NODE_ENV = "BANGBANG_NODE"  # set in every node process's environment by the launcher
_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopRequest:
  """SIGINT/SIGTERM as a flag: `requested`, `signal_name`, `count`, `event`.

  The Python-level handler does nothing. Python runs it in the main thread between two
  bytecodes, which may be inside `event.wait()` while that thread holds the event's lock: a
  handler that set the event there would wait for the lock forever (a Ctrl-C lost that way
  once, with the nodes training on). Instead the C-level handler writes the signal's number to
  a pipe (`signal.set_wakeup_fd`), and a thread of this object reads it and records the request
  (and calls `on_second` for a second signal, one more than `REPEAT_SECONDS` after the first)
  outside any handler."""

  # A signal this soon after the first is the same stop delivered twice (a terminal's Ctrl-C
  # reaches a study's runs and the study, which forwards it to them), not a second one.
  REPEAT_SECONDS = 2.0

  def __init__(self):
    self.event = threading.Event()
    self.count = 0
    self._first_signal = None  # time.monotonic() of the first signal
    self.signal_name = None
    self.time = None
    self.on_second = None  # called (by the relay thread) for a second signal, e.g. to kill nodes
    self._previous = {}
    self._previous_wakeup_fd = -1
    self._wakeup = None  # (read end, write end) of the pipe the signals are written to

  @classmethod
  def install(cls) -> "StopRequest":
    """From the main thread (Python's rule for signal handlers)."""
    request = cls()
    read_end, write_end = os.pipe()
    os.set_blocking(write_end, False)  # set_wakeup_fd's requirement: a signal never blocks
    request._wakeup = (read_end, write_end)
    request._previous_wakeup_fd = signal.set_wakeup_fd(write_end, warn_on_full_buffer=False)
    for sig in _SIGNALS:
      request._previous[sig] = signal.signal(sig, _record_nothing)
    threading.Thread(target=request._relay, args=(read_end,), name="stop-request",
                     daemon=True).start()
    return request

  def restore(self):
    for sig, handler in self._previous.items():
      signal.signal(sig, handler)
    if self._wakeup is not None:
      signal.set_wakeup_fd(self._previous_wakeup_fd)
      os.close(self._wakeup[1])  # the relay thread reads the end of the pipe and returns
      self._wakeup = None

  @property
  def requested(self) -> bool:
    return self.event.is_set()

  def request(self, reason: str):
    """A stop asked for from inside the program (a failed node, the step limit)."""
    if not self.event.is_set():
      self.signal_name, self.time = reason, time.time()
      self.event.set()

  def _relay(self, read_end: int):
    with contextlib.suppress(OSError):
      while True:
        data = os.read(read_end, 64)
        if not data:
          break
        for signum in data:  # one byte per signal delivered: its number
          if signum in _SIGNALS:
            self._signalled(signum)
    os.close(read_end)

  def _signalled(self, signum: int):
    now = time.monotonic()
    if self._first_signal is not None and now - self._first_signal < self.REPEAT_SECONDS:
      return
    self.count += 1
    if self.count == 1:
      self._first_signal = now
      self.request(signal.Signals(signum).name)
    elif self.on_second is not None:
      self.on_second()


def _record_nothing(signum, frame):
  """The Python-level handler of `StopRequest`: the wakeup pipe carries the signal."""
  del signum, frame


def _silence_on_error(stream):
  """Wraps `stream.write`/`flush`: on EPIPE/EIO its descriptor becomes /dev/null."""

  class Safe:
    def __init__(self, inner):
      self._inner = inner

    def _guard(self, method, *args):
      try:
        return getattr(self._inner, method)(*args)
      except (BrokenPipeError, ValueError):  # ValueError: the stream was closed
        pass
      except OSError as e:
        if e.errno not in (errno.EPIPE, errno.EIO, errno.EBADF):
          raise
      with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, self._inner.fileno())
        os.close(devnull)
      return None

    def write(self, text):
      result = self._guard("write", text)
      return len(text) if result is None else result

    def flush(self):
      self._guard("flush")

    def __getattr__(self, name):
      return getattr(self._inner, name)

  return Safe(stream)


def safe_stdio():
  if sys.stdout is not None and not hasattr(sys.stdout, "_guard"):
    sys.stdout = _silence_on_error(sys.stdout)
  if sys.stderr is not None and not hasattr(sys.stderr, "_guard"):
    sys.stderr = _silence_on_error(sys.stderr)


@contextlib.contextmanager
def blocked_sigint():
  """Blocks SIGINT in this thread: processes started meanwhile inherit the mask (and never see
  a terminal's Ctrl-C). A SIGINT that arrives meanwhile is delivered when it ends."""
  signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
  try:
    yield
  finally:
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


_launchpad_handler = None


def in_node_process() -> bool:
  """Whether this process is a node of a local_mp program (not a thread of test_mt)."""
  return bool(os.environ.get(NODE_ENV))


def starting(stop: threading.Event = None):
  """Called as a node's objects are built (after Launchpad's handler is installed): until
  `mark_running`, SIGTERM ends the process at once: it has done nothing to save yet. `stop`
  (`lp.stop_event()`) already set means a SIGTERM came earlier, while Launchpad set the node up
  (its handler only sets that event): the node ends now, as the default action would have."""
  global _launchpad_handler
  if in_node_process() and threading.current_thread() is threading.main_thread():
    _launchpad_handler = signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if stop is not None and stop.is_set():
      os.kill(os.getpid(), signal.SIGTERM)


def mark_running():
  """From here on a SIGTERM stops the node through its stop event (final checkpoint)."""
  global _launchpad_handler
  if _launchpad_handler is not None and threading.current_thread() is threading.main_thread():
    signal.signal(signal.SIGTERM, _launchpad_handler)
    _launchpad_handler = None


def end_process(code: int):
  """Ends a node process once its final checkpoint is written, skipping interpreter teardown:
  Reverb's and TensorFlow's C++ threads can abort or crash in it ("terminate called without an
  active exception"), which would make a clean stop look like a failure."""
  for stream in (sys.stdout, sys.stderr):
    with contextlib.suppress(Exception):
      stream.flush()
  os._exit(code)


# ------------------------------------------------------------- running a node until it stops

def log(label: str, message: str):
  """A line in the node's log. A log that cannot be written (a full disk) never raises: the
  node's own outcome (exit code, checkpoints) must not depend on it."""
  try:
    print(f"[{time.strftime('%H:%M:%S')} {label}] {message}", file=sys.stderr, flush=True)
  except (OSError, ValueError):
    pass


def node_pids(log_dir: str) -> dict:
  """{'actor/0': pid, ...} of the nodes whose log in `log_dir/<group>/<index>` has the line that
  `watch_parent` writes at start ("pid N, launcher pid P")."""
  import glob
  import re
  pids = {}
  for path in glob.glob(os.path.join(log_dir, "*", "*")):
    with open(path, errors="replace") as f:
      found = re.search(r"\] pid (\d+), launcher pid", f.read())
    if found:
      pids[os.path.relpath(path, log_dir)] = int(found.group(1))
  return pids


_without_launcher = False


def without_launcher():
  """For a node that runs as a service of its own (bangbang_acme.services): it has no launcher
  to watch, and its parent may be any shell or init."""
  global _without_launcher
  _without_launcher = True


def watch_parent(label: str, stop: threading.Event, interval: float = 1.0):
  """Stops this process when its parent (the launcher) is gone, e.g. after a SIGKILL of the
  launcher: the parent pid changes when the process is re-parented. SIGTERM to itself runs the
  node's normal stop (final checkpoint); if that has not ended it in 20 s, it exits hard."""
  parent = os.getppid()
  mark_running()
  if _without_launcher:
    log(label, f"pid {os.getpid()}, a service without a launcher")
    return
  log(label, f"pid {os.getpid()}, launcher pid {parent}")

  def poll():
    while not stop.wait(interval):
      if os.getppid() != parent:
        log(label, f"launcher (pid {parent}) is gone: stopping")
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(20)
        os._exit(1)

  threading.Thread(target=poll, name=f"{label}-parent-watch", daemon=True).start()


def _is_set_within(event: threading.Event, seconds: float, tick: float = 0.05) -> bool:
  """`event.wait(seconds)` without taking the event's lock: `is_set` polled every `tick` s."""
  deadline = time.monotonic() + seconds
  while not event.is_set():
    left = deadline - time.monotonic()
    if left <= 0:
      return False
    time.sleep(min(tick, left))
  return True


def run_until_stopped(label: str, work, stop: threading.Event, final=None, watchdog=None,
                      when_done=None, exit_process: bool = False):
  """Runs `work()` in a thread until it returns or `stop` is set, calling `watchdog()` every
  second meanwhile; then `when_done()` if the work finished by itself, and `final()`
  (checkpoints, log flushes), both in the calling thread (Launchpad's context, which `lp.stop`
  needs, lives there). A failure in `work` (before the stop) or in `final` is printed and
  re-raised here, so Launchpad sees it. With `exit_process` (node processes) the process ends
  right here instead, with exit code 0 or 1 (`stopping.end_process`)."""
  failure, finished = [], []

  def target():
    try:
      work()
      if not stop.is_set():
        finished.append(True)
    except BaseException as e:  # reported by the main thread
      if stop.is_set():  # a peer that stopped first, say: not this node's failure
        log(label, f"after the stop: {type(e).__name__}: {e}")
        return
      failure.append(e)
      log(label, f"failed: {type(e).__name__}: {e}\n" + traceback.format_exc())
    finally:
      stop.set()  # a work loop that ended on its own ends the node's other threads too

  thread = threading.Thread(target=target, name=f"{label}-work", daemon=True)
  thread.start()
  try:
    # The calling thread never takes `stop`'s lock (`stop.wait`, `stop.set`): Launchpad's SIGTERM
    # handler sets `stop` in this thread, and would wait forever for a lock that the code it
    # interrupted holds (see `StopRequest`).
    while thread.is_alive() and not _is_set_within(stop, 1.0):
      if watchdog is not None:
        watchdog()
    if finished and when_done is not None:
      when_done()
    if final is not None:
      final()
  except BaseException as e:
    log(label, f"failed: {type(e).__name__}: {e}\n" + traceback.format_exc())
    if exit_process:
      end_process(1)
    raise
  if failure:
    if exit_process:
      end_process(1)
    raise RuntimeError(f"{label} failed: {failure[0]!r} (traceback above)")
  log(label, "stopped")
  if exit_process:
    end_process(0)


def raise_keyboard_interrupt(signum, frame):
  """A handler that makes a signal (SIGTERM) act as Ctrl-C."""
  del signum, frame
  raise KeyboardInterrupt


def stop_child_processes(processes):
  """Sends each run's process a SIGINT and waits for their final checkpoints. A Ctrl-C at a
  terminal reached them already (and they take this repeat as the same stop:
  `StopRequest.REPEAT_SECONDS`); a `kill -INT` or SIGTERM of the study alone reached none. A
  further Ctrl-C here is forwarded as well: a run takes one that comes later as "stop now"."""
  while True:
    alive = [process for process in processes if process.poll() is None]
    for process in alive:
      with contextlib.suppress(ProcessLookupError):
        process.send_signal(signal.SIGINT)
    try:
      for process in alive:
        process.wait()
      return
    except KeyboardInterrupt:
      continue
