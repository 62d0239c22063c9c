"""Haiku networks as data: a policy (observation -> distribution, the head's) and critics Q(s, a).

Defaults follow Acme's MPO control baseline: policy 256-256-256, critic 512-512-256, the first
layer Linear -> LayerNorm -> tanh, ELU after.
"""
from __future__ import annotations

import dataclasses
from typing import Optional, Sequence

import haiku as hk
import jax
import jax.numpy as jnp
import numpy as np

from bangbang_acme import heads
from bangbang_acme.config import NetworkConfig


@dataclasses.dataclass(frozen=True)
class Networks:
  """policy.apply(params, obs[..., O]) -> distribution over [..., D];
  critic.apply(params, obs[..., O], action[..., D]) -> q[...] (or q[C, ...] for C > 1 critics;
  obs broadcasts against action, e.g. obs [S, O] with action [N, S, D])."""
  policy: hk.Transformed
  critic: hk.Transformed
  head: heads.PolicyHead
  observation_size: int
  action_size: int
  # What the policy's numpy twin (bangbang_acme.numpy_policy) needs besides the parameters.
  atoms: Optional[np.ndarray] = dataclasses.field(default=None, compare=False)  # [D, K]
  init_scale: float = 0.5
  min_scale: float = 1e-3
  # (minimum [D], maximum [D]) when a Gaussian head's samples are tanh-squashed into the bounds.
  squash_bounds: Optional[tuple] = dataclasses.field(default=None, compare=False)
  # (minimum [D], maximum [D]) when a Gaussian head's mean is tanh-bounded into the bounds.
  mean_bounds: Optional[tuple] = dataclasses.field(default=None, compare=False)

  def init(self, key):
    """(policy_params, critic_params) for a single unbatched observation."""
    policy_key, critic_key = jax.random.split(key)
    obs = jnp.zeros((1, self.observation_size), jnp.float32)
    action = jnp.zeros((1, self.action_size), jnp.float32)
    return self.policy.init(policy_key, obs), self.critic.init(critic_key, obs, action)


def elu(x):
  """ELU, x for x > 0 else exp(x) - 1. XLA's CPU `expm1` (which `jax.nn.elu` uses) costs ~3x
  `exp` on this machine's 5120 x 256 activations (bench/learner.py); exp(x) - 1 differs from
  expm1(x) by at most 1.2e-7, and the gradient (exp(x) for x <= 0) is the same."""
  return jnp.where(x > 0, x, jnp.exp(jnp.where(x > 0, 0.0, x)) - 1.0)


_FAN_AVG = hk.initializers.VarianceScaling(1.0, "fan_avg", "uniform")


class _ConcatLinear(hk.Module):
  """hk.Linear on concat([x, y], -1), computed as x @ w[:|x|] + y @ w[|x|:] + b so that x may
  have fewer leading dimensions than y (it broadcasts): the critic then scores N actions at S
  states without copying each state N times. Same parameters (`w`, `b`), initialisation and
  module name as the hk.Linear it replaces, so checkpoints load either way."""

  def __init__(self, output_size: int, name: str = "linear"):
    super().__init__(name=name)
    self._output_size = output_size

  def __call__(self, x, y):
    size_x, size_y = x.shape[-1], y.shape[-1]
    w = hk.get_parameter("w", [size_x + size_y, self._output_size], x.dtype, init=_FAN_AVG)
    b = hk.get_parameter("b", [self._output_size], x.dtype, init=jnp.zeros)
    return jnp.matmul(x, w[:size_x]) + jnp.matmul(y, w[size_x:]) + b


def layer_norm_mlp(sizes: Sequence[int], activate_final: bool = True) -> hk.Module:
  """Linear -> LayerNorm -> tanh, then an ELU MLP for the remaining sizes. Called with two
  inputs (x, y), the first layer is the Linear of their concatenation (see _ConcatLinear)."""
  def forward(x, y=None):
    if y is None:
      x = hk.Linear(sizes[0], w_init=_FAN_AVG)(x)
    else:
      x = _ConcatLinear(sizes[0])(x, y)
    x = jnp.tanh(hk.LayerNorm(axis=-1, create_scale=True, create_offset=True)(x))
    if len(sizes) > 1:
      x = hk.nets.MLP(sizes[1:], activation=elu, activate_final=activate_final,
                      w_init=_FAN_AVG)(x)
    return x
  return forward


# The observation normaliser's parameters: a module of both networks' parameters, so that the
# actors' policy, checkpoints and the published parameters carry its statistics with the weights.
NORMALIZER = "observation_normalizer"
_NORMALIZER_MIN_STD = 1e-2  # a constant observation dimension is divided by this, not by 0


def normalize_observations(obs):
  """(obs - mean) / std with the running statistics held as parameters of module NORMALIZER:
  `count`, `mean` and `mean_square` (no gradient reaches them; the learner sets them with
  `update_normalizer`). They start at count 0, mean 0 and mean square 1: the identity."""
  size = obs.shape[-1]
  with hk.name_scope(NORMALIZER):
    hk.get_parameter("count", [], jnp.float32, init=jnp.zeros)
    mean = hk.get_parameter("mean", [size], jnp.float32, init=jnp.zeros)
    mean_square = hk.get_parameter("mean_square", [size], jnp.float32, init=jnp.ones)
  mean, mean_square = jax.lax.stop_gradient(mean), jax.lax.stop_gradient(mean_square)
  return (obs - mean) / normalizer_std(mean, mean_square, jnp)


def normalizer_std(mean, mean_square, xp=np):
  return xp.maximum(xp.sqrt(xp.maximum(mean_square - xp.square(mean), 0.0)), _NORMALIZER_MIN_STD)


def update_normalizer(trees: tuple, observations, mask) -> tuple:
  """`trees` (each network's parameters) with the normaliser's statistics extended by
  `observations` [N, O] where `mask` [N] is 1: the mean and mean square over every observation
  seen so far, each weighted once. Computed once, from the first tree's statistics (every
  network holds the same), and set in each tree that has a normaliser; the others come back
  as they are."""
  old = next((t[NORMALIZER] for t in trees if NORMALIZER in t), None)
  if old is None:
    return tuple(trees)
  new_count = jnp.sum(mask)
  total = old["count"] + new_count
  w_old = old["count"] / jnp.maximum(total, 1.0)
  w_new = 1.0 - w_old
  batch_mean = lambda x: jnp.sum(x * mask[:, None], 0) / jnp.maximum(new_count, 1.0)
  stats = {"count": total,
           "mean": w_old * old["mean"] + w_new * batch_mean(observations),
           "mean_square": w_old * old["mean_square"] + w_new * batch_mean(jnp.square(observations))}
  stats = jax.tree_util.tree_map(
      lambda n, o: jnp.where(new_count > 0, n, o).astype(o.dtype), stats, old)
  return tuple({**t, NORMALIZER: stats} if NORMALIZER in t else t for t in trees)


_DEFAULTS = NetworkConfig()  # the one place network defaults live


def make_networks(action_minimum, action_maximum, observation_size: int,
                  head: heads.PolicyHead = heads.GaussianHead(),
                  policy_layer_sizes: Sequence[int] = _DEFAULTS.policy_layer_sizes,
                  critic_layer_sizes: Sequence[int] = _DEFAULTS.critic_layer_sizes,
                  init_scale: float = _DEFAULTS.init_scale,
                  min_scale: float = _DEFAULTS.min_scale,
                  clip_critic_actions: bool = _DEFAULTS.clip_critic_actions,
                  num_critics: int = 1,
                  squash: bool = False, state_value: bool = False,
                  free_stddev: bool = False, observation_normalizer: bool = False,
                  bounded_mean: bool = False) -> Networks:
  """Networks for actions bounded per dimension by [action_minimum, action_maximum].

  init_scale: the Gaussian's initial stddev; min_scale: its floor (stddev = softplus + min).
  clip_critic_actions: the critic sees actions clipped to the bounds, i.e. the action the
  environment executes (a Gaussian sample is unbounded; categorical atoms are inside already).
  num_critics: C > 1 independent critics (SAC's twins), stacked on a leading axis.
  squash: a Gaussian head's samples go through tanh into the bounds (SAC's policy).
  state_value: the critic is V(s), its action argument ignored (PPO's).
  free_stddev: a Gaussian head's stddev is one learned parameter per dimension (PPO's).
  observation_normalizer: both networks see (obs - mean) / std, running statistics kept in their
    parameters (`normalize_observations`; the learner updates them, `update_normalizer`).
  bounded_mean: a Gaussian head's mean is tanh-bounded into the action bounds (Tonic's PPO).
  """
  head = heads.parse(head)
  minimum = np.asarray(action_minimum, np.float32).reshape(-1)
  maximum = np.asarray(action_maximum, np.float32).reshape(-1)
  num_dims = minimum.shape[0]
  atoms = head.make_atoms(minimum, maximum)
  squash_bounds = (minimum, maximum) if squash and head.unbounded else None
  mean_bounds = (minimum, maximum) if bounded_mean and head.unbounded else None
  inputs = normalize_observations if observation_normalizer else (lambda obs: obs)
  small = hk.initializers.VarianceScaling(1e-4, "fan_in", "truncated_normal")

  def policy_fn(obs):
    x = layer_norm_mlp(policy_layer_sizes)(inputs(obs))
    return head.build(x, num_dims, atoms, w_init=small, init_scale=init_scale,
                      min_scale=min_scale, squash_bounds=squash_bounds, free_stddev=free_stddev,
                      mean_bounds=mean_bounds)

  def one_critic(obs, action):
    # obs [..., O] may have fewer leading dimensions than action [..., D]: it broadcasts.
    x = layer_norm_mlp(critic_layer_sizes)(obs, action)
    return hk.Linear(1, name="q")(x)[..., 0]

  def critic_fn(obs, action=None):
    obs = inputs(obs)
    if state_value:
      return hk.Linear(1, name="v")(layer_norm_mlp(critic_layer_sizes)(obs))[..., 0]
    if clip_critic_actions:
      action = jnp.clip(action, minimum, maximum)
    if num_critics == 1:
      return one_critic(obs, action)
    qs = []
    for i in range(num_critics):
      with hk.name_scope(f"q{i + 1}"):
        qs.append(one_critic(obs, action))
    return jnp.stack(qs)

  return Networks(policy=hk.without_apply_rng(hk.transform(policy_fn)),
                  critic=hk.without_apply_rng(hk.transform(critic_fn)),
                  head=head, observation_size=observation_size, action_size=num_dims,
                  atoms=atoms, init_scale=init_scale, min_scale=min_scale,
                  squash_bounds=squash_bounds, mean_bounds=mean_bounds)
