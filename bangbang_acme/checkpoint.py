"""Checkpoints of a run: arrays plus a JSON manifest in one `.npz` file, written atomically,
verified on load, and never unpickled (loading a checkpoint someone sent you runs no code).

A checkpoint is a standard NumPy `.npz` (a zip of `.npy` arrays, `allow_pickle=False` suffices)
holding, beside the arrays, `manifest.json`:

    {"format": "bangbang-acme-checkpoint", "version": 2, "meta": {...JSON...},
     "trees": {"learner": [["<key path>", "<entry>", [shape], "dtype", "<sha256>"], ...]}}

`meta` is plain JSON (counts, config, the actor's RNG state); each tree is a pytree of arrays
(e.g. the learner's `TrainingState`) flattened by key path. Loading checks the zip, the manifest
and every array's sha256; `Checkpoint.tree(name, like=template)` rebuilds a tree in the
template's structure and checks every path, shape and dtype against it.
"""
from __future__ import annotations

import glob
import hashlib
import io
import json
import os
import sys
import zipfile

import numpy as np

from bangbang_acme.run_dir import atomic_write

FORMAT = "bangbang-acme-checkpoint"
VERSION = 2
MANIFEST = "manifest.json"
PATTERN = "ckpt-*.npz"


class CheckpointError(RuntimeError):
  pass


def _flatten(tree):
  import jax
  leaves, _ = jax.tree_util.tree_flatten_with_path(tree)
  return [(jax.tree_util.keystr(path), np.asarray(jax.device_get(leaf))) for path, leaf in leaves]


def _npy_bytes(array: np.ndarray) -> bytes:
  buffer = io.BytesIO()
  np.lib.format.write_array(buffer, np.asarray(array, order="C"), allow_pickle=False)
  return buffer.getvalue()


def encode(trees: dict, meta: dict) -> bytes:
  """The checkpoint file's bytes: `trees` (name -> pytree of arrays) and JSON `meta`."""
  buffer = io.BytesIO()
  manifest = {"format": FORMAT, "version": VERSION, "meta": meta, "trees": {}}
  with zipfile.ZipFile(buffer, "w", zipfile.ZIP_STORED) as archive:
    for name, tree in trees.items():
      entries = []
      for index, (path, array) in enumerate(_flatten(tree)):
        if array.dtype == object:
          raise TypeError(f"checkpoint tree {name!r} has a non-numeric leaf at {path}")
        entry = f"{name}/{index:05d}.npy"
        data = _npy_bytes(array)
        archive.writestr(entry, data)
        entries.append([path, entry, list(array.shape), array.dtype.str,
                        hashlib.sha256(data).hexdigest()])
      manifest["trees"][name] = entries
    archive.writestr(MANIFEST, json.dumps(manifest, sort_keys=True))
  return buffer.getvalue()


def save(directory: str, step: int, trees: dict, meta: dict, keep: int = 3) -> str:
  """Writes `ckpt-<step>.npz` atomically; keeps the newest `keep`. Returns its path."""
  path = os.path.join(directory, f"ckpt-{step:012d}.npz")
  atomic_write(path, encode(trees, meta), mode="wb")
  for old in sorted(glob.glob(os.path.join(directory, PATTERN)))[:-keep]:
    os.unlink(old)
  return path


class Checkpoint:
  """A verified checkpoint: `meta` (JSON) and its trees, rebuilt with `tree(name, like)`."""

  def __init__(self, path: str, meta: dict, arrays: dict):
    self.path = path
    self.meta = meta
    self._arrays = arrays  # name -> [(key path, array)]

  @property
  def names(self):
    return sorted(self._arrays)

  def flat(self, name: str) -> dict:
    """{key path: array} of one tree."""
    return dict(self._arrays[name])

  def tree(self, name: str, like):
    """The tree `name` in the structure of `like`; CheckpointError if paths, shapes or dtypes
    differ (e.g. a checkpoint of other network sizes or another policy head)."""
    import jax
    if name not in self._arrays:
      raise CheckpointError(f"checkpoint {self.path} holds no {name!r} (it has {self.names})")
    saved = dict(self._arrays[name])
    paths, treedef = jax.tree_util.tree_flatten_with_path(like)
    leaves = []
    for path, template in paths:
      key = jax.tree_util.keystr(path)
      template = np.asarray(template)
      if key not in saved:
        raise CheckpointError(f"checkpoint {self.path} does not match this run: {name}{key} "
                              "is missing (was it written with another config?)")
      array = saved.pop(key)
      if array.shape != template.shape or array.dtype != template.dtype:
        raise CheckpointError(
            f"checkpoint {self.path} does not match this run: {name}{key} is "
            f"{array.dtype}{list(array.shape)}, expected {template.dtype}{list(template.shape)}")
      leaves.append(array)
    if saved:
      raise CheckpointError(f"checkpoint {self.path} does not match this run: it has "
                            f"{name} entries this run lacks, e.g. {sorted(saved)[0]}")
    return jax.tree_util.tree_unflatten(treedef, leaves)


def _corrupt(path: str, why: str) -> CheckpointError:
  return CheckpointError(
      f"checkpoint {path} is corrupt or not a bangbang-acme checkpoint ({why}). "
      "Delete it to resume from an older one, or start a new run directory.")


def load(path: str) -> Checkpoint:
  if path.endswith(".pkl"):
    raise CheckpointError(
        f"{path} is a pickle checkpoint of an older bangbang-acme; it is not loaded, since "
        "unpickling runs code. Start a new run directory (or move checkpoints/ away).")
  try:
    with open(path, "rb") as f:
      data = f.read()
  except OSError as e:
    raise CheckpointError(f"cannot read checkpoint {path}: {e}") from None
  try:
    archive = zipfile.ZipFile(io.BytesIO(data))
    manifest = json.loads(archive.read(MANIFEST))
    if manifest.get("format") != FORMAT or manifest.get("version") != VERSION:
      raise _corrupt(path, f"format {manifest.get('format')!r} version "
                     f"{manifest.get('version')!r}")
    arrays = {}
    for name, entries in manifest["trees"].items():
      arrays[name] = []
      for key, entry, shape, dtype, digest in entries:
        raw = archive.read(entry)
        if hashlib.sha256(raw).hexdigest() != digest:
          raise _corrupt(path, f"checksum mismatch in {entry}")
        array = np.lib.format.read_array(io.BytesIO(raw), allow_pickle=False)
        if list(array.shape) != shape or array.dtype.str != dtype:
          raise _corrupt(path, f"{entry} is not the {dtype}{shape} its manifest says")
        arrays[name].append((key, array))
  except CheckpointError:
    raise
  except (zipfile.BadZipFile, KeyError, ValueError, TypeError, OSError, EOFError) as e:
    raise _corrupt(path, f"{type(e).__name__}: {e}") from None
  return Checkpoint(path, manifest["meta"], arrays)


def latest(directory: str):
  """The newest checkpoint that loads, or None if there is none. Corrupt newer files are
  reported and skipped, never deleted."""
  errors = []
  paths = glob.glob(os.path.join(directory, PATTERN)) + glob.glob(
      os.path.join(directory, "ckpt-*.pkl"))
  for path in sorted(paths, key=os.path.basename, reverse=True):
    try:
      saved = load(path)
    except CheckpointError as e:
      errors.append(str(e))
      continue
    for error in errors:
      print(f"warning: skipping it: {error}", file=sys.stderr)
    return saved
  if errors:
    raise CheckpointError("no checkpoint in " + directory + " loads:\n" + "\n".join(errors))
  return None
