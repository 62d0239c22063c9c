"""The MPO step alone under two JAX installs, side by side: `bench/step_profile.py` runs under
each interpreter in turn (alternating rounds, as this machine's speed drifts), and the table
pairs their steps/s, GFLOP/s and fraction of the matmul peak that each process measured itself.

The algorithm core needs no TensorFlow, Reverb or Launchpad, so a modern JAX runs it: e.g.

  python3.12 -m venv ~/jax-modern && ~/jax-modern/bin/pip install .
  .venv/bin/python bench/jax_versions.py --other ~/jax-modern/bin/python [--heads gaussian
      bang_bang] [--sizes walker] [--rounds 3]
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys

import numpy as np

from bangbang_acme.cli import HelpFormatter

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LINE = re.compile(r"(\w+) sizes, (\w+): sgd_step ([\d.]+) ms = ([\d.]+) steps/s; ([\d.]+) "
                  r"GFLOP/step -> (\d+) GFLOP/s = ([\d.]+) of the matmul peak \((\d+) GFLOP/s\)")


def version(python: str) -> str:
  return subprocess.run([python, "-c", "import jax, jaxlib, sys; print(f'jax {jax.__version__}, "
                         "jaxlib {jaxlib.__version__}, Python {sys.version.split()[0]}')"],
                        capture_output=True, text=True, check=True).stdout.strip()


def measure(python: str, head: str, size: str, steps: int) -> dict:
  out = subprocess.run([python, os.path.join(ROOT, "bench", "step_profile.py"), "--heads", head,
                        "--sizes", size, "--repeats", "3", "--steps", str(steps)],
                       capture_output=True, text=True, cwd=ROOT, check=True,
                       env={**os.environ, "PYTHONPATH": ROOT}).stdout  # this tree's code
  match = LINE.search(out)
  if not match:
    raise RuntimeError(f"no summary line in step_profile.py's output:\n{out[-2000:]}")
  keys = ("ms", "steps_per_s", "gflop", "gflops", "fraction", "peak")
  return dict(zip(keys, map(float, match.groups()[2:])))


def main(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                   formatter_class=HelpFormatter)
  parser.add_argument("--other", required=True, help="the second install's Python")
  parser.add_argument("--heads", nargs="+", default=["gaussian", "bang_bang"], help="policy heads")
  parser.add_argument("--sizes", nargs="+", default=["walker"], help="network sizes")
  parser.add_argument("--rounds", type=int, default=3, help="alternating rounds per row")
  parser.add_argument("--steps", type=int, default=20, help="calls per timed block")
  args = parser.parse_args(argv)
  pythons = {"this": sys.executable, "other": args.other}
  names = {k: version(p) for k, p in pythons.items()}
  for key, name in names.items():
    print(f"{key}: {name} ({pythons[key]})")
  print("\n| size | head | install | steps/s | GFLOP/s | of its peak | peak GFLOP/s | "
        "other / this (steps/s, per round) |")
  print("| --- | --- | --- | --- | --- | --- | --- | --- |")
  for size in args.sizes:
    for head in args.heads:
      results = {k: [] for k in pythons}
      for _ in range(args.rounds):
        for key, python in pythons.items():
          results[key].append(measure(python, head, size, args.steps))
      ratios = [o["steps_per_s"] / t["steps_per_s"] for t, o in zip(results["this"],
                                                                    results["other"])]
      for key in pythons:
        rows = results[key]
        median = {k: float(np.median([r[k] for r in rows])) for k in rows[0]}
        ratio = " ".join(f"{r:.2f}" for r in ratios) if key == "other" else ""
        print(f"| {size} | {head} | {names[key]} | {median['steps_per_s']:.1f} | "
              f"{median['gflops']:.0f} | {median['fraction']:.2f} | {median['peak']:.0f} | "
              f"{ratio} |", flush=True)


if __name__ == "__main__":
  main()
