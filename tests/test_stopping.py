"""`stopping.StopRequest`: a SIGINT or SIGTERM is recorded whatever the main thread is doing."""
import queue
import random
import signal
import subprocess
import sys
import textwrap
import threading
import time

ROUNDS = 40

# Each round installs a request and spins on `event.wait(0)`, where the main thread holds the
# event's lock most of the time: a handler that set the event there would wait for that lock
# forever (with the handler of before, 121 of 200 such stops hung).
CHILD = textwrap.dedent(f"""
    import signal, sys, time
    from bangbang_acme import stopping
    for round in range({ROUNDS}):
      stop = stopping.StopRequest.install()
      stop.on_second = lambda: print("second", flush=True)
      print("ready", flush=True)
      while not stop.event.wait(0):
        pass
      print(stop.signal_name, stop.count, flush=True)
      if round == {ROUNDS} - 1:  # the last round: a second signal calls on_second
        print("again", flush=True)
        deadline = time.time() + 10
        while stop.count < 2 and time.time() < deadline:
          time.sleep(0.01)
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
    child.send_signal(signal.SIGINT)
    assert [line(), line()] == ["second", "restored True"]
    assert child.wait(10) == 0
  finally:
    if child.poll() is None:
      child.kill()
