"""`stopping.StopRequest`: a SIGINT or SIGTERM is recorded whatever the main thread is doing."""
import os
import queue
import random
import signal
import subprocess
import sys
import textwrap
import threading
import time

from bangbang_acme import stopping

ROUNDS = 40

# Each round installs a request and spins on `event.wait(0)`, where the main thread holds the
# event's lock most of the time: a handler that set the event there would wait for that lock
# forever (with the handler of before, 121 of 200 such stops hung).
CHILD = textwrap.dedent(f"""
    import signal, sys, time
    from bangbang_acme import stopping
    stopping.StopRequest.REPEAT_SECONDS = 0.5
    for round in range({ROUNDS}):
      stop = stopping.StopRequest.install()
      stop.on_second = lambda: print("second", flush=True)
      print("ready", flush=True)
      while not stop.event.wait(0):
        pass
      print(stop.signal_name, stop.count, flush=True)
      if round == {ROUNDS} - 1:  # the last round: a repeat is the same stop, a second is not
        print("again", flush=True)
        deadline = time.time() + 10
        while stop.count < 2 and time.time() < deadline:
          time.sleep(0.01)
        print("count", stop.count, flush=True)
      stop.restore()
    print("restored", signal.getsignal(signal.SIGINT) is signal.default_int_handler, flush=True)
""")


def test_every_signal_is_recorded_even_inside_event_wait():
  child = subprocess.Popen([sys.executable, "-c", CHILD], stdout=subprocess.PIPE, text=True)
  lines = queue.Queue()
  threading.Thread(target=lambda: [lines.put(line.strip()) for line in child.stdout],
                   daemon=True).start()

  def line():
    try:
      return lines.get(timeout=10)
    except queue.Empty:
      raise AssertionError("the child hangs: a signal was lost") from None

  try:
    for round in range(ROUNDS):
      assert line() == "ready"
      time.sleep(random.uniform(0.001, 0.005))  # the child is spinning by now
      sig = signal.SIGINT if round % 2 == 0 else signal.SIGTERM
      child.send_signal(sig)
      assert line() == f"{sig.name} 1", f"round {round}"
    assert line() == "again"
    child.send_signal(signal.SIGINT)  # within REPEAT_SECONDS of the first: the same stop
    time.sleep(0.7)
    child.send_signal(signal.SIGINT)  # after it: a second signal
    assert [line(), line(), line()] == ["second", "count 2", "restored True"]
    assert child.wait(10) == 0
  finally:
    if child.poll() is None:
      child.kill()


class _NoLockInMainThread(threading.Event):
  """An event whose lock the main thread must never take (a signal handler there sets it)."""

  def __init__(self):
    super().__init__()
    self.taken_in_main = []

  def _check(self, name):
    if threading.current_thread() is threading.main_thread():
      self.taken_in_main.append(name)

  def wait(self, timeout=None):
    self._check("wait")
    return super().wait(timeout)

  def set(self):
    self._check("set")
    super().set()


def test_run_until_stopped_never_takes_the_stop_events_lock_in_the_calling_thread():
  done, finals = [], []
  stop = _NoLockInMainThread()  # the work returns by itself: when_done, then final
  stopping.run_until_stopped("t", lambda: time.sleep(0.3), stop, when_done=lambda: done.append(1),
                             final=lambda: finals.append(1))
  assert stop.is_set() and done == [1] and finals == [1] and not stop.taken_in_main
  stop = _NoLockInMainThread()  # stopped from outside while the work blocks: final only
  threading.Timer(0.3, stop.set).start()
  started = time.monotonic()
  stopping.run_until_stopped("t", lambda: time.sleep(30), stop, when_done=lambda: done.append(2),
                             final=lambda: finals.append(2))
  assert time.monotonic() - started < 1.0  # polled, not waited on: within a tick of the stop
  assert done == [1] and finals == [1, 2] and not stop.taken_in_main


def test_a_node_stopped_while_launchpad_set_it_up_ends_at_starting():
  """A SIGTERM before `starting` reaches Launchpad's handler, which only sets the stop event: the
  node ends at `starting` (exit -15, as one stopped after it), never building on until killed."""
  code = ("import threading; from bangbang_acme import stopping; stop = threading.Event(); "
          "stopping.starting(stop); print('built', flush=True); stop.set(); "
          "stopping.starting(stop); print('not reached', flush=True)")
  result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                          env=dict(os.environ, **{stopping.NODE_ENV: "1"}))
  assert result.returncode == -signal.SIGTERM and result.stdout == "built\n", result
