"""The shape keys the losses document, checked where they are used.

A loss that takes [N, B] weights and [B] masks computes garbage, silently, when handed a [B, 1]
mask: broadcasting makes it [B, B]. Each pure function of `critic` and `agents/*/losses` names
its arguments' shapes in the letters of its module's shape key, and `check` binds the letters
across the arguments and raises on the first that does not fit. Under `jax.jit` it runs once, at
trace time, on static shapes: it costs the compiled step nothing.

  check("mpo.e_step", q_values=(q, "N B"), mask=(mask, "B"))   # -> {"N": 20, "B": 256}

A dimension is a letter (bound by its first use), a number (literal) or `*` (any). An array
given as None is skipped; "" is a scalar.
"""
from __future__ import annotations

import numpy as np


def check(where: str, **arrays) -> dict:
  """arrays: argument name -> (array or None, shape key). Returns the letters' sizes; raises
  ValueError naming `where`, the argument, its key and both shapes at the first mismatch."""
  sizes: dict = {}
  for name, (array, key) in arrays.items():
    if array is None:
      continue
    shape, dims = tuple(np.shape(array)), key.split()
    expected = "[" + ", ".join(f"{d}={sizes[d]}" if d in sizes else d for d in dims) + "]"
    fits = len(shape) == len(dims)
    for dim, size in zip(dims, shape) if fits else ():
      if dim == "*":
        continue
      if dim.isdigit():
        fits = int(dim) == size
      else:
        fits = sizes.setdefault(dim, size) == size
      if not fits:
        break
    if not fits:
      raise ValueError(f"{where}: {name} has shape {list(shape)}, expected {expected} (the "
                       f"shape key of its docstring; bound so far: {sizes or 'nothing'})")
  return sizes
