"""Checkpoints of a run: learner state and counters, written atomically, verified on load."""
from __future__ import annotations

import glob
import hashlib
import os
import pickle
import sys

import jax

from bangbang_acme.run_dir import atomic_write

_MAGIC = b"BBACKPT1"


class CheckpointError(RuntimeError):
  pass


def save(directory: str, step: int, payload: dict, keep: int = 3) -> str:
  """Writes `ckpt-<step>.pkl` (magic, sha256, pickle) atomically; keeps the newest `keep`."""
  body = pickle.dumps(jax.device_get(payload), protocol=pickle.HIGHEST_PROTOCOL)
  path = os.path.join(directory, f"ckpt-{step:012d}.pkl")
  atomic_write(path, _MAGIC + hashlib.sha256(body).digest() + body, mode="wb")
  for old in sorted(glob.glob(os.path.join(directory, "ckpt-*.pkl")))[:-keep]:
    os.unlink(old)
  return path


def load(path: str) -> dict:
  try:
    with open(path, "rb") as f:
      data = f.read()
  except OSError as e:
    raise CheckpointError(f"cannot read checkpoint {path}: {e}") from None
  magic, digest, body = data[:8], data[8:40], data[40:]
  if magic != _MAGIC or hashlib.sha256(body).digest() != digest:
    raise CheckpointError(
        f"checkpoint {path} is corrupt or not a bangbang-acme checkpoint (checksum mismatch). "
        "Delete it to resume from an older one, or start a new run directory.")
  return pickle.loads(body)


def latest(directory: str):
  """The newest checkpoint that loads, as (path, payload), or (None, None) if there is none.
  Corrupt newer files are reported and skipped, never deleted."""
  errors = []
  for path in sorted(glob.glob(os.path.join(directory, "ckpt-*.pkl")), reverse=True):
    try:
      payload = load(path)
    except CheckpointError as e:
      errors.append(str(e))
      continue
    for error in errors:
      print(f"warning: skipping it: {error}", file=sys.stderr)
    return path, payload
  if errors:
    raise CheckpointError("no checkpoint in " + directory + " loads:\n" + "\n".join(errors))
  return None, None
