"""The policy network evaluated in numpy from the learner's Haiku parameters, for actors.

One observation at a time, a jitted JAX call costs more in dispatch than the network costs in
arithmetic; numpy on the same float32 parameters gives the same distribution (tests compare it
with the Haiku network to float tolerance) at a fraction of the cost (bench/actor.py).
It mirrors `networks.make_networks`: Linear -> LayerNorm -> tanh, ELU layers, then the head.
"""
from __future__ import annotations

import numpy as np

from bangbang_acme.networks import GAUSSIAN, MPONetworks

_LAYER_NORM_EPS = 1e-5  # Haiku's default
_LOG_SQRT_2PI = 0.5 * np.log(2.0 * np.pi)


def _elu(x):
  return np.maximum(x, 0) + np.expm1(np.minimum(x, 0))


def _softplus(x):
  return np.logaddexp(0.0, x)


class NumpyPolicy:
  """`act(obs, rng, evaluation) -> (action [D], log_prob)` with parameters set by `set_params`."""

  def __init__(self, networks: MPONetworks):
    self._head = networks.head
    self._atoms = None if networks.atoms is None else np.asarray(networks.atoms, np.float32)
    self._dims = np.arange(networks.action_size)
    self._init_scale = networks.init_scale
    self._min_scale = networks.min_scale
    self._layers = None

  def set_params(self, params):
    p = {name: {k: np.asarray(v, np.float32) for k, v in leaf.items()}
         for name, leaf in params.items()}
    hidden = sorted((n for n in p if n.startswith("mlp/~/linear_")),
                    key=lambda n: int(n.rsplit("_", 1)[1]))
    heads = ("mean", "stddev") if self._head.kind == GAUSSIAN else ("logits",)
    self._layers = (p["linear"], p["layer_norm"], [p[n] for n in hidden], [p[n] for n in heads])

  def outputs(self, obs: np.ndarray):
    """(mean, stddev) for the Gaussian head, logits [D, K] for a categorical one."""
    first, norm, hidden, heads = self._layers
    x = np.asarray(obs, np.float32) @ first["w"] + first["b"]
    n = x.shape[-1]  # np.add.reduce: np.mean's Python wrapper costs more than the sum here
    centred = x - np.add.reduce(x, -1, keepdims=True) / n
    var = np.add.reduce(centred * centred, -1, keepdims=True) / n
    x = np.tanh(centred / np.sqrt(var + _LAYER_NORM_EPS) * norm["scale"] + norm["offset"])
    for layer in hidden:
      x = _elu(x @ layer["w"] + layer["b"])
    out = [x @ h["w"] + h["b"] for h in heads]
    if self._head.kind == GAUSSIAN:
      scale = (self._init_scale - self._min_scale) / _softplus(0.0)
      return out[0], scale * _softplus(out[1]) + self._min_scale
    return out[0].reshape(out[0].shape[:-1] + self._atoms.shape)

  def act(self, obs: np.ndarray, rng: np.random.Generator, evaluation: bool):
    if self._head.kind == GAUSSIAN:
      mean, stddev = self.outputs(obs)
      action = mean if evaluation else mean + stddev * rng.standard_normal(mean.shape)
      z = (action - mean) / stddev
      log_prob = np.sum(-0.5 * z * z - np.log(stddev) - _LOG_SQRT_2PI, -1)
      return action.astype(np.float32), np.float32(log_prob)
    logits = self.outputs(obs)                                   # [D, K]
    if evaluation:
      index = logits.argmax(-1)
    else:  # Gumbel-max: one uniform draw per atom
      index = (logits - np.log(-np.log(rng.random(logits.shape) + 1e-20))).argmax(-1)
    peak = logits.max(-1)
    log_normaliser = peak + np.log(np.add.reduce(np.exp(logits - peak[:, None]), -1))
    dims = self._dims
    log_prob = np.add.reduce(logits[dims, index] - log_normaliser)
    return self._atoms[dims, index], np.float32(log_prob)
