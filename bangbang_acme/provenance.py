"""What a run's provenance records of where it ran: the source commit and the machine (each
stretch of `provenance.json`, written by `runs.record_provenance`)."""
from __future__ import annotations

import os

PACKAGE_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # the checkout


def source_commit() -> dict:
  """The git commit of this package's source tree and whether it has uncommitted changes
  ({"commit": None} outside a git checkout, e.g. an installed wheel)."""
  import subprocess
  try:
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=PACKAGE_ROOT, capture_output=True,
                            text=True, timeout=10)
    if commit.returncode != 0:
      return {"commit": None}
    status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                            cwd=PACKAGE_ROOT, capture_output=True, text=True, timeout=10)
    return {"commit": commit.stdout.strip(), "dirty": bool(status.stdout.strip())}
  except (OSError, subprocess.SubprocessError):
    return {"commit": None}


def machine(cpuinfo: str = "/proc/cpuinfo") -> dict:
  """What this machine is, as far as a run's speed goes: the CPU model, its BogoMIPS (twice the
  clock, fixed per boot), AVX-512 or not, and the cores. Two machines lent as "AMD EPYC" ran
  the same walker learner at 28 and ~10 SGD steps/s; the model name alone does not tell them
  apart. {} where /proc/cpuinfo cannot be read (not Linux)."""
  fields = {}
  try:
    with open(cpuinfo) as f:
      for line in f:
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
  except OSError:
    return {}
  try:
    bogomips = round(float(fields.get("bogomips", "0")), -2)
  except ValueError:
    bogomips = 0.0
  return {"cpu": fields.get("model name", ""), "bogomips": bogomips,
          "avx512": "avx512f" in fields.get("flags", "").split(), "cores": os.cpu_count()}
