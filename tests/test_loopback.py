"""The loopback library (bangbang_acme/loopback.c, preloaded into the program's nodes): a bind()
to the wildcard address lands on loopback, any other passes through; it is built once into the
cache; without a compiler the launch is refused with what to do, and nothing is created."""
import ipaddress
import os
import signal
import subprocess
import sys
import time

import psutil
import pytest

from bangbang_acme import loopback

# Binds TCP sockets as a server does (port 0: any free port) and prints where each one listens.
BIND = """
import socket
for family, host in ((socket.AF_INET, "0.0.0.0"), (socket.AF_INET6, "::"),
                     (socket.AF_INET, "127.0.0.1")):
  s = socket.socket(family, socket.SOCK_STREAM)
  if family == socket.AF_INET6:
    s.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 0)  # dual stack, as gRPC's "[::]"
  s.bind((host, 0))
  s.listen()
  print(s.getsockname()[0])
"""


def bound(env):
  out = subprocess.run([sys.executable, "-c", BIND], capture_output=True, text=True, env=env,
                       timeout=60)
  assert out.returncode == 0, out.stderr
  return out.stdout.split()


@pytest.fixture
def cache(tmp_path, monkeypatch):
  monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
  monkeypatch.delenv(loopback.LIBRARY_ENV, raising=False)
  return tmp_path / "cache" / "bangbang-acme"


def test_wildcard_binds_land_on_loopback(cache):
  path = loopback.library()
  assert os.path.dirname(path) == str(cache) and os.listdir(cache) == [os.path.basename(path)]
  built = os.stat(path).st_mtime_ns
  assert loopback.library() == path and os.stat(path).st_mtime_ns == built  # built once
  assert bound(dict(os.environ)) == ["0.0.0.0", "::", "127.0.0.1"]
  env = dict(os.environ, **loopback.preload_env(path))
  assert bound(env) == ["127.0.0.1", "::ffff:127.0.0.1", "127.0.0.1"]


def test_without_a_compiler_the_launch_is_refused_and_creates_nothing(cache, tmp_path):
  env = dict(os.environ, PATH=str(tmp_path / "no-bin"), CC="")
  env.pop(loopback.LIBRARY_ENV, None)
  run_dir = tmp_path / "run"
  out = subprocess.run([sys.executable, "launch/run_distributed.py", "--config",
                        "configs/smoke.toml", "--run_dir", str(run_dir)],
                       capture_output=True, text=True, env=env, timeout=120)
  assert out.returncode == 2, out.stderr[-2000:]
  assert "no C compiler" in out.stderr and "--bind_all_interfaces" in out.stderr
  assert "Traceback" not in out.stderr and not run_dir.exists() and not cache.exists()


def test_a_missing_prebuilt_library_is_a_clear_error(cache, tmp_path, monkeypatch):
  monkeypatch.setenv(loopback.LIBRARY_ENV, str(tmp_path / "missing.so"))
  with pytest.raises(loopback.LoopbackError, match="is not a file"):
    loopback.library()


def test_the_single_process_runner_restarts_itself_on_loopback(tmp_path):
  """`bangbang-train` re-executes itself (same pid) with the library preloaded, so its
  in-process Reverb server listens on loopback; --bind_all_interfaces does not."""
  for flags, expect_loopback in (([], True), (["--bind_all_interfaces"], False)):
    run_dir = tmp_path / f"run{len(flags)}"
    process = subprocess.Popen([sys.executable, "launch/run_local.py", "--config",
                                "configs/smoke.toml", "--num_env_steps", "1000000",
                                "--run_dir", str(run_dir), *flags],
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
      deadline = time.time() + 120
      while not (run_dir / "logs" / "actor.csv").exists():
        assert process.poll() is None and time.time() < deadline, process.communicate()[1]
        time.sleep(0.5)
      listening = [c.laddr[0] for c in psutil.Process(process.pid).net_connections("tcp")
                   if c.status == psutil.CONN_LISTEN]
    finally:
      process.send_signal(signal.SIGKILL)
      process.communicate()
    assert listening
    loopback_only = all(
        (getattr(a, "ipv4_mapped", None) or a).is_loopback
        for a in (ipaddress.ip_address(ip) for ip in listening))
    assert loopback_only == expect_loopback, listening
