"""The policy network evaluated in numpy from the learner's Haiku parameters, for actors.

One observation at a time, a jitted JAX call costs more in dispatch than the network costs in
arithmetic; numpy on the same float32 parameters gives the same distribution (tests compare it
with the Haiku network to float tolerance) at a fraction of the cost (bench/actor.py).
It mirrors `networks.make_networks`: Linear -> LayerNorm -> tanh, ELU layers, then the head.
"""
from __future__ import annotations

import numpy as np

from bangbang_acme.networks import NORMALIZER, Networks, normalizer_std

_LAYER_NORM_EPS = 1e-5  # Haiku's default


def _elu(x):
  return np.maximum(x, 0) + np.expm1(np.minimum(x, 0))


class NumpyPolicy:
  """`act(obs, rng, evaluation) -> (action [D], log_prob)` with parameters set by `set_params`.
  The torso is the same for every head; the head object (`bangbang_acme.heads`) does the rest."""

  def __init__(self, networks: Networks):
    self._head = networks.head
    self._atoms = None if networks.atoms is None else np.asarray(networks.atoms, np.float32)
    self._scales = {"init_scale": networks.init_scale, "min_scale": networks.min_scale}
    if networks.mean_bounds is not None:
      self._scales["mean_bounds"] = tuple(np.asarray(b, np.float32) for b in networks.mean_bounds)
    self._squash = (None if networks.squash_bounds is None else
                    tuple(np.asarray(b, np.float32) for b in networks.squash_bounds))
    self._layers = None

  def set_params(self, params):
    p = {name: {k: np.asarray(v, np.float32) for k, v in leaf.items()}
         for name, leaf in params.items()}
    hidden = sorted((n for n in p if n.startswith("mlp/~/linear_")),
                    key=lambda n: int(n.rsplit("_", 1)[1]))
    stats = p.get(NORMALIZER)  # the observation normaliser's (networks.normalize_observations)
    self._normalizer = None if stats is None else (
        stats["mean"], normalizer_std(stats["mean"], stats["mean_square"]))
    self._layers = (p["linear"], p["layer_norm"], [p[n] for n in hidden],
                    [p[n] for n in self._head.output_layers])

  def outputs(self, obs: np.ndarray):
    """The head's outputs: (mean, stddev) for the Gaussian head, logits [D, K] for a
    categorical one."""
    first, norm, hidden, output_layers = self._layers
    x = np.asarray(obs, np.float32)
    if self._normalizer is not None:
      x = (x - self._normalizer[0]) / self._normalizer[1]
    x = x @ first["w"] + first["b"]
    n = x.shape[-1]  # np.add.reduce: np.mean's Python wrapper costs more than the sum here
    centred = x - np.add.reduce(x, -1, keepdims=True) / n
    var = np.add.reduce(centred * centred, -1, keepdims=True) / n
    x = np.tanh(centred / np.sqrt(var + _LAYER_NORM_EPS) * norm["scale"] + norm["offset"])
    for layer in hidden:
      x = _elu(x @ layer["w"] + layer["b"])
    return self._head.numpy_outputs(x, output_layers, self._atoms, **self._scales)

  def act(self, obs: np.ndarray, rng: np.random.Generator, evaluation: bool):
    return self._head.numpy_act(self.outputs(obs), rng, evaluation, self._atoms, self._squash)
