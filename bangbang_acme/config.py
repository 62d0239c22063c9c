"""The settings every agent shares: replay's and the networks' (each agent's own section is in
its package). `networks.make_networks` takes its defaults from `NetworkConfig`, so a network
built without a config is the one a config without a [network] section builds.

An item is a sequence of `sequence_length` steps (the agent's) starting every
`period(sequence_length)` steps; the rate limiter holds samples per inserted item near
`samples_per_insert`, so that SGD steps per env step are fixed whatever the machine's speed.
"""
from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
  policy_layer_sizes: tuple = (256, 256, 256)
  critic_layer_sizes: tuple = (256, 256, 256)  # paper: (512, 512, 256)
  init_scale: float = 0.5     # Gaussian initial stddev
  min_scale: float = 1e-3     # Gaussian stddev floor
  # The critic values clip(a) to the bounds, the action the environment executes (a Gaussian
  # sample is unbounded). Ablation (docs/ablations.md): Gaussian on cartpole at 40k env steps,
  # 728 vs 350.
  clip_critic_actions: bool = True


@dataclasses.dataclass(frozen=True)
class ReplayConfig:
  max_replay_size: int = 1_000_000   # FIFO: oldest items removed first
  min_replay_size: int = 1_000       # items before the first sample
  samples_per_insert: float = 48.0   # each item sampled this often on average (paper: 32)
  error_buffer: float = 0.0          # rate-limiter slack in samples; 0 = derived (see below)
  sequence_period: int = 0           # steps between sequence starts; 0 = sequence_length - 1
  prefetch_size: int = 2             # batches the dataset samples ahead
  max_in_flight_items: int = 32      # adder items sent but not yet confirmed (Acme's default: 2)
  checkpoint: bool = True            # save the table (and its limiter) with each checkpoint

  def __post_init__(self):
    if self.min_replay_size < 1 or self.max_replay_size < self.min_replay_size:
      raise ValueError(f"need 1 <= min_replay_size <= max_replay_size, got "
                       f"{self.min_replay_size} and {self.max_replay_size}")
    if self.samples_per_insert <= 0:
      raise ValueError(f"samples_per_insert must be > 0, got {self.samples_per_insert}")

  def period(self, sequence_length: int) -> int:
    """Steps between the starts of consecutive sequences (overlap of one step by default)."""
    return self.sequence_period or max(1, sequence_length - 1)

  def rate_limiter_buffer(self, batch_size: int) -> float:
    """Slack (in samples) so that the prefetching dataset never deadlocks a single-process loop:
    at least the samples in flight ((prefetch + 1) batches) plus one batch."""
    needed = (self.prefetch_size + 2) * batch_size
    if self.error_buffer and self.error_buffer < needed:
      raise ValueError(
          f"replay error_buffer {self.error_buffer} is too small for batch_size {batch_size} "
          f"with prefetch_size {self.prefetch_size}: it must be >= {needed} "
          "((prefetch_size + 2) * batch_size), or 0 to derive it")
    return self.error_buffer or max(needed, self.samples_per_insert * 10)
