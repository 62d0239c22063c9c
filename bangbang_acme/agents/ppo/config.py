"""Hyper-parameters of the PPO learner (the `ppo` section of the experiment config).

Defaults as Stable-Baselines3's PPO for continuous control (2048 transitions per update, 10
epochs of minibatches of 64, lr 3e-4, clip 0.2, GAE λ 0.95, γ 0.99, value coefficient 0.5,
gradient norm 0.5), in our items: 32 trajectories of 64 transitions each (65 steps, the last
bootstrapping the value).

The paper's PPO runs used the Tonic library, whose update is another scheme: 4096 transitions,
80 iterations on the whole batch, the policy's iterations stopped once its approximate KL from
the behaviour policy passes 0.015 (the value function goes on), GAE λ 0.97. `configs/ppo.toml`
sets that scheme in these keys (64 items of 64 transitions, `num_minibatches` 1, `num_epochs`
80, `kl_threshold` 0.015); `kl_threshold` 0, the default, turns the early stop off (SB3's
`target_kl` None: with 320 minibatch steps of 64 a batch, a 0.015 stop leaves the policy 13 %
of them, docs/results-ppo.md). Tonic still takes the step of the iteration whose KL passed;
here, as SB3's `target_kl`, that step is not taken.
"""
from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class PPOConfig:
  sequence_length: int = 65       # T steps per item: T-1 transitions and the bootstrap step
  batch_size: int = 32            # items (trajectories) per learner step, each used once
  num_epochs: int = 10            # passes over a batch
  num_minibatches: int = 32       # per pass; batch_size·(T-1) must divide by it
  learning_rate: float = 3e-4
  max_gradient_norm: float = 0.5
  clip_epsilon: float = 0.2
  value_clip_epsilon: float = 0.0  # > 0: clip the value loss around the old values
  gae_lambda: float = 0.95
  discount: float = 0.99
  value_coefficient: float = 0.5
  entropy_coefficient: float = 0.0
  normalize_advantages: bool = True  # per minibatch, over its real steps
  # Stop the policy's updates on a batch once a minibatch's approximate KL(μ || π), measured
  # before its step, exceeds this (that step is not taken); 0 turns it off.
  kl_threshold: float = 0.0
  # Tonic's PPO (the paper's) has both; SB3's PPO neither. The normaliser: both networks see
  # (obs - mean) / std, running statistics over every observation trained on, updated after
  # each batch's epochs (so a batch's behaviour log-probabilities are the trained policy's);
  # they travel in the parameters (networks.NORMALIZER). bounded_mean: the Gaussian's mean is
  # tanh-bounded into the action bounds (Tonic's loc activation); unbounded, it may leave them
  # and the environment clips.
  normalize_observations: bool = False
  bounded_mean: bool = False
  # The queue holds this many batches of items before the actors wait (on-policy: each item
  # is sampled once, in the order written).
  queue_batches: int = 4

  def __post_init__(self):
    if self.sequence_length < 2 or self.batch_size < 1 or self.num_epochs < 1:
      raise ValueError("ppo.sequence_length must be >= 2, ppo.batch_size and ppo.num_epochs "
                       ">= 1")
    transitions = self.batch_size * (self.sequence_length - 1)
    if self.num_minibatches < 1 or transitions % self.num_minibatches:
      raise ValueError(f"ppo.num_minibatches ({self.num_minibatches}) must divide the "
                       f"{transitions} transitions of a batch (ppo.batch_size · "
                       "(ppo.sequence_length - 1))")
    if self.kl_threshold < 0:
      raise ValueError(f"ppo.kl_threshold must be >= 0 (0: no early stopping), got "
                       f"{self.kl_threshold}")
    if not 0.0 < self.clip_epsilon < 1.0 or self.queue_batches < 2:
      raise ValueError("ppo.clip_epsilon must be in (0, 1) and ppo.queue_batches >= 2")
