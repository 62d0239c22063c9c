"""PPO (Schulman et al. 2017) with the project's policy heads: the clipped surrogate with GAE(λ)
advantages, a value loss and an entropy bonus, several epochs of minibatches per batch of
trajectories; for the Gaussian a learned log-stddev per action dimension (the paper's setting),
the categorical heads with their exact log-probabilities. On-policy: its replay table is a queue
(each item sampled once, in order). `AGENT` is its `agents.base.Agent`."""
from __future__ import annotations

from bangbang_acme.agents.base import Agent
from bangbang_acme.agents.ppo.config import PPOConfig


class PPO(Agent):
  name = "ppo"
  config_class = PPOConfig
  table = "ppo_trajectories"
  learning_module = "bangbang_acme.agents.ppo.learning"
  smoke_overrides = ("ppo.sequence_length=17", "ppo.batch_size=4", "ppo.num_minibatches=4",
                     "ppo.num_epochs=2")
  on_policy = True

  def queue_size(self, section) -> int:
    return section.queue_batches * section.batch_size

  def make_networks(self, config, action_minimum, action_maximum, observation_size: int):
    from bangbang_acme import networks
    n = config.network
    return networks.make_networks(
        action_minimum, action_maximum, observation_size, config.head,
        policy_layer_sizes=n.policy_layer_sizes, critic_layer_sizes=n.critic_layer_sizes,
        init_scale=n.init_scale, min_scale=n.min_scale, state_value=True, free_stddev=True,
        observation_normalizer=self.section(config).normalize_observations,
        bounded_mean=self.section(config).bounded_mean)


AGENT = PPO()
