"""Keeps the program's servers on loopback: Courier's and Reverb's C++ listen on "[::]:port"
(all interfaces) and take no host. `loopback.c`, preloaded into each node (LD_PRELOAD), turns a
bind() to the wildcard address into one to loopback; the single-process commands restart
themselves with it preloaded (`restart_preloaded`). It is compiled once with the system's C
compiler into the user's cache (`~/.cache/bangbang-acme/`), or taken ready-built from
$BBA_LOOPBACK_LIB (the Docker image builds it). `--bind_all_interfaces` goes without it.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile

SOURCE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "loopback.c")
LIBRARY_ENV = "BBA_LOOPBACK_LIB"
WHAT_TO_DO = ("install a C compiler (e.g. `apt install gcc`), or set BBA_LOOPBACK_LIB to a "
              f"copy built with `cc -shared -fPIC -O2 -o loopback.so {SOURCE} -ldl`, or pass "
              "--bind_all_interfaces (bangbang-train, bangbang-launch) to let the servers listen "
              "on every interface")


class LoopbackError(RuntimeError):
  """The loopback library can be neither found nor built."""


def cache_dir() -> str:
  base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
  return os.path.join(base, "bangbang-acme")


def library() -> str:
  """The path of the built `loopback.c`: $BBA_LOOPBACK_LIB, else the cached build of this source
  (built now, written atomically, if it is not there yet)."""
  given = os.environ.get(LIBRARY_ENV)
  if given:
    if not os.path.isfile(given):
      raise LoopbackError(f"{LIBRARY_ENV}={given} is not a file; unset it, or {WHAT_TO_DO}")
    return os.path.abspath(given)
  with open(SOURCE, "rb") as f:
    digest = hashlib.sha256(f.read()).hexdigest()[:16]
  path = os.path.join(cache_dir(), f"loopback-{digest}.so")
  if os.path.isfile(path):
    return path
  compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
  if not compiler:
    raise LoopbackError(f"no C compiler found to build {SOURCE}, which keeps the program's "
                        f"servers on localhost: {WHAT_TO_DO}")
  try:
    os.makedirs(cache_dir(), exist_ok=True)
    fd, partial = tempfile.mkstemp(dir=cache_dir(), suffix=".so.partial")
    os.close(fd)
  except OSError as e:
    raise LoopbackError(f"cannot write the loopback library into {cache_dir()} ({e}): set "
                        f"XDG_CACHE_HOME to a writable folder, or {WHAT_TO_DO}") from None
  try:
    try:
      built = subprocess.run([compiler, "-shared", "-fPIC", "-O2", "-o", partial, SOURCE, "-ldl"],
                             capture_output=True, text=True)
    except OSError as e:  # e.g. $CC names a compiler that is not installed
      raise LoopbackError(f"cannot run the C compiler {compiler!r} ({e}): {WHAT_TO_DO}") from None
    if built.returncode != 0:
      raise LoopbackError(f"{compiler} could not build {SOURCE}:\n{built.stderr[-2000:]}\n"
                          f"Fix the compiler, or {WHAT_TO_DO}")
    os.replace(partial, path)
  finally:
    if os.path.exists(partial):
      os.remove(partial)
  return path


def preload_env(path: str) -> dict:
  """The environment entry that preloads `path` before anything the user preloads already."""
  existing = os.environ.get("LD_PRELOAD", "")
  return {"LD_PRELOAD": " ".join(p for p in (path, existing) if p)}


def restart_preloaded(bind_all_interfaces: bool = False):
  """Restarts this command (same interpreter, same arguments) with the library preloaded, once,
  so that a Reverb server it starts in-process listens on loopback only (the single-process
  runner and the studies). No-op when already preloaded, with `bind_all_interfaces`, or when
  this process is no command that can be started again (`python -c`, an interactive shell)."""
  if bind_all_interfaces:
    return
  path = library()
  if path in os.environ.get("LD_PRELOAD", "").split():
    return
  if not (sys.argv and os.path.isfile(sys.argv[0])):
    return
  sys.stdout.flush()
  sys.stderr.flush()
  # orig_argv: the interpreter's own options too (-u, -X ...), and `-m module` as given.
  os.execve(sys.executable, [sys.executable, *sys.orig_argv[1:]],
            dict(os.environ, **preload_env(path)))
