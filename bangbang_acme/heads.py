"""Policy heads, one object per kind, in one registry: the one place where head kinds differ.

A head says what the policy network outputs and everything that depends on it:
- `build(...)`: the output layers (inside a Haiku transform) and the distribution they make;
- `numpy_outputs` / `numpy_act`: the same forward pass and sampling in numpy, for actors;
- `decoupled_parts(online, target)`: the parts a KL-constrained policy improvement (MPO's M-step)
  bounds one by one, each the online policy with the other parameters taken from the target;
- `reparameterised_sample(distribution, key)`: an action whose gradient flows into the policy
  (the reparameterisation for the Gaussian, the paper's straight-through estimator for the
  categorical heads) and the entropy term of a maximum-entropy objective;
- `max_entropy(num_dims)` and whether samples can leave the bounds (`unbounded`).

Names: 'gaussian', 'bang_bang' (K = 2 atoms per dimension: the bounds), 'bang_off_bang'
(K = 3: the bounds and their midpoint) and 'categorical:K'. `parse(name)` gives the head,
`NAMES` and `VALID` the names for help texts and errors. Importing this module imports no JAX
(configs and command lines parse head names without it).
"""
from __future__ import annotations

import dataclasses
import math
import re
from typing import NamedTuple, Optional

import numpy as np

GAUSSIAN = "gaussian"
CATEGORICAL = "categorical"
_LOG_SQRT_2PI = 0.5 * np.log(2.0 * np.pi)


class Sample(NamedTuple):
  action: object   # [..., D] in the action bounds; gradients as the head's estimator defines
  entropy: object  # [...] the head's entropy term (see `reparameterised_sample`)


def _softplus(x):
  return np.logaddexp(0.0, x)


def _bound(unit, minimum, maximum):
  """unit in [-1, 1] mapped affinely onto [minimum, maximum] (numpy or jax arrays)."""
  return (maximum + minimum) / 2.0 + (maximum - minimum) / 2.0 * unit


@dataclasses.dataclass(frozen=True)
class PolicyHead:
  """Base of the head kinds; `PolicyHead.parse(name)` is `parse(name)`."""
  kind: str = GAUSSIAN
  num_atoms: int = 0  # K for a categorical head

  @classmethod
  def parse(cls, spec: str) -> "PolicyHead":
    return parse(spec)

  @property
  def name(self) -> str:
    raise NotImplementedError

  def __str__(self):
    return self.name


@dataclasses.dataclass(frozen=True)
class GaussianHead(PolicyHead):
  """A diagonal Gaussian: mean and stddev = (init_scale - min_scale)·softplus(raw)/softplus(0)
  + min_scale, so that it starts at `init_scale` and never goes below `min_scale`. With
  `squash`, a = scale·tanh(u) + shift of u ~ N(mean, stddev²) (SAC's), else u itself (MPO's,
  which the environment clips)."""
  kind: str = GAUSSIAN
  num_atoms: int = 0
  output_layers = ("mean", "stddev")
  part_names = ("mean", "stddev")
  unbounded = True   # without squashing, samples leave the bounds

  @property
  def name(self) -> str:
    return GAUSSIAN

  def make_atoms(self, minimum, maximum):
    return None

  def build(self, x, num_dims: int, atoms, *, w_init, init_scale: float, min_scale: float,
            squash_bounds=None, free_stddev: bool = False, mean_bounds=None):
    """`free_stddev`: one learned log-stddev per action dimension, independent of the state
    (PPO's), stddev = min_scale + exp(log_stddev), starting at init_scale. `mean_bounds`
    (minimum, maximum): the mean is centre + half-range·tanh(linear), inside the bounds."""
    import haiku as hk
    import jax
    import jax.numpy as jnp
    from bangbang_acme import distributions
    mean = hk.Linear(num_dims, w_init=w_init, name="mean")(x)
    if mean_bounds is not None:
      mean = _bound(jnp.tanh(mean), *mean_bounds)
    if free_stddev:
      start = float(np.log(init_scale - min_scale))
      with hk.name_scope("stddev"):
        log_stddev = hk.get_parameter("log_stddev", [num_dims], x.dtype,
                                      init=hk.initializers.Constant(start))
      stddev = jnp.broadcast_to(min_scale + jnp.exp(log_stddev), mean.shape)
    else:
      raw = hk.Linear(num_dims, w_init=w_init, name="stddev")(x)
      stddev = ((init_scale - min_scale) * jax.nn.softplus(raw) / jax.nn.softplus(0.0)
                + min_scale)
    if squash_bounds is not None:
      return distributions.TanhGaussian(mean, stddev, *squash_bounds)
    return distributions.DiagonalGaussian(mean, stddev)

  def numpy_outputs(self, x, layers, atoms, *, init_scale: float, min_scale: float,
                    mean_bounds=None):
    """x: the torso's output; layers: the parameters of `output_layers`."""
    mean_layer, stddev_layer = layers
    mean = x @ mean_layer["w"] + mean_layer["b"]
    if mean_bounds is not None:
      mean = _bound(np.tanh(mean), *mean_bounds)
    if "log_stddev" in stddev_layer:  # free_stddev
      return mean, np.broadcast_to(min_scale + np.exp(stddev_layer["log_stddev"]), mean.shape)
    raw = x @ stddev_layer["w"] + stddev_layer["b"]
    return mean, (init_scale - min_scale) / _softplus(0.0) * _softplus(raw) + min_scale

  def numpy_act(self, outputs, rng, evaluation: bool, atoms, squash_bounds=None):
    mean, stddev = outputs
    u = mean if evaluation else mean + stddev * rng.standard_normal(mean.shape)
    z = (u - mean) / stddev
    log_prob = np.sum(-0.5 * z * z - np.log(stddev) - _LOG_SQRT_2PI, -1)
    if squash_bounds is None:
      return u.astype(np.float32), np.float32(log_prob)
    minimum, maximum = squash_bounds
    scale = (maximum - minimum) / 2.0
    # log|da/du| = log scale + log(1 - tanh(u)^2) = log scale + 2(log 2 - u - softplus(-2u)).
    log_jacobian = np.log(scale) + 2.0 * (np.log(2.0) - u - _softplus(-2.0 * u))
    action = scale * np.tanh(u) + (maximum + minimum) / 2.0
    return action.astype(np.float32), np.float32(log_prob - np.sum(log_jacobian, -1))

  def decoupled_parts(self, online, target) -> list:
    """Mean and stddev, each constrained on its own (decoupled KL)."""
    return [("mean", online._replace(stddev=target.stddev)),
            ("stddev", online._replace(mean=target.mean))]

  def reparameterised_sample(self, distribution, key) -> Sample:
    """a = f(mean + stddev·ε) with ε ~ N(0, I); entropy term -log π(a|s) of that sample (a
    squashed Gaussian's entropy has no closed form)."""
    action, log_prob = distribution.sample_and_log_prob(key)
    return Sample(action, -log_prob)

  def max_entropy(self, num_dims: int) -> Optional[float]:
    return None  # unbounded above


@dataclasses.dataclass(frozen=True)
class CategoricalHead(PolicyHead):
  """A factorised categorical over K evenly spaced atoms per dimension, from the lower to the
  upper bound (K = 2: bang-bang; K = 3: bang-off-bang, the midpoint is 'off')."""
  kind: str = CATEGORICAL
  num_atoms: int = 2
  output_layers = ("logits",)
  part_names = ("categorical",)
  unbounded = False

  def __post_init__(self):
    if self.num_atoms < 2:
      raise ValueError(f"a categorical head needs num_atoms >= 2, got {self.num_atoms}")

  @property
  def name(self) -> str:
    return {k: n for n, k in _NAMED_ATOMS.items()}.get(self.num_atoms,
                                                       f"{CATEGORICAL}:{self.num_atoms}")

  def make_atoms(self, minimum, maximum):
    from bangbang_acme import distributions
    return distributions.make_atoms(minimum, maximum, self.num_atoms)

  def build(self, x, num_dims: int, atoms, *, w_init, init_scale: float, min_scale: float,
            squash_bounds=None, free_stddev: bool = False, mean_bounds=None):
    import haiku as hk
    import jax.numpy as jnp
    from bangbang_acme import distributions
    logits = hk.Linear(num_dims * self.num_atoms, w_init=w_init, name="logits")(x)
    logits = logits.reshape(logits.shape[:-1] + (num_dims, self.num_atoms))
    return distributions.FactorisedCategorical(logits, jnp.asarray(atoms))

  def numpy_outputs(self, x, layers, atoms, *, init_scale: float, min_scale: float):
    (layer,) = layers
    logits = x @ layer["w"] + layer["b"]
    return logits.reshape(logits.shape[:-1] + atoms.shape)

  def numpy_act(self, logits, rng, evaluation: bool, atoms, squash_bounds=None):
    """logits [D, K]: the argmax, or a Gumbel-max sample (one uniform draw per atom)."""
    if evaluation:
      index = logits.argmax(-1)
    else:
      index = (logits - np.log(-np.log(rng.random(logits.shape) + 1e-20))).argmax(-1)
    peak = logits.max(-1)
    log_normaliser = peak + np.log(np.add.reduce(np.exp(logits - peak[:, None]), -1))
    dims = np.arange(logits.shape[0])
    log_prob = np.add.reduce(logits[dims, index] - log_normaliser)
    return atoms[dims, index], np.float32(log_prob)

  def decoupled_parts(self, online, target) -> list:
    """One KL over the atoms' probabilities."""
    return [("categorical", online)]

  def reparameterised_sample(self, distribution, key) -> Sample:
    """The paper's straight-through estimator (appendix, "Straight-through gradient for
    Categorical"): a one-hot sample per dimension plus `probs - stop_gradient(probs)`, so that
    the value is the sampled atom and the gradient that of Σ_k probs_k·atom_k. Entropy term:
    the exact entropy Σ_d H(π_d) (lower variance than one sample's -log π)."""
    import jax
    import jax.numpy as jnp
    logits = distribution.logits
    probs = jax.nn.softmax(logits, axis=-1)
    index = jax.random.categorical(key, logits, axis=-1)                          # [..., D]
    one_hot = jax.nn.one_hot(index, logits.shape[-1], dtype=probs.dtype)
    one_hot = one_hot + probs - jax.lax.stop_gradient(probs)
    action = jnp.sum(one_hot * distribution.atoms, axis=-1)
    return Sample(action, distribution.entropy())

  def max_entropy(self, num_dims: int) -> float:
    return num_dims * math.log(self.num_atoms)


_NAMED_ATOMS = {"bang_bang": 2, "bang_off_bang": 3}
NAMES = (GAUSSIAN,) + tuple(_NAMED_ATOMS) + (f"{CATEGORICAL}:K",)
VALID = " | ".join(NAMES) + " (K >= 2)"


def parse(spec) -> PolicyHead:
  """The head named `spec` (a head passes through), or a ValueError listing the valid names."""
  if isinstance(spec, PolicyHead):
    return spec
  if spec == GAUSSIAN:
    return GaussianHead()
  if spec in _NAMED_ATOMS:
    return CategoricalHead(num_atoms=_NAMED_ATOMS[spec])
  match = re.fullmatch(rf"{CATEGORICAL}:(\d+)", str(spec))
  if match and int(match.group(1)) >= 2:
    return CategoricalHead(num_atoms=int(match.group(1)))
  raise ValueError(f"unknown policy head {spec!r}; valid: {VALID}")
