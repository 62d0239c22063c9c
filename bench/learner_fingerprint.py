"""A fingerprint of the learner and the actor: per head, a hash of the training state after 30
SGD steps on fixed batches and of the numpy actor's first 50 actions on cartpole, with the smoke
config (`--agent` picks the agent). Equal hashes from two commits mean a change kept both
bit for bit, e.g. with a worktree of the older one:

  git worktree add --detach /tmp/old <commit>
  (cd /tmp/old && PYTHONPATH=. $PWD/.venv/bin/python bench/learner_fingerprint.py)
  .venv/bin/python bench/learner_fingerprint.py
"""
import argparse
import hashlib
import os
import sys

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from learner import make_batch  # noqa: E402  (bench/learner.py)
from bangbang_acme.cli import HelpFormatter
from bangbang_acme import builder  # noqa: E402
from bangbang_acme.experiment import load_config  # noqa: E402


def main(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                   formatter_class=HelpFormatter)
  parser.add_argument("--agent", default=None, help="the agent (None: the config's)")
  parser.add_argument("--config", default="configs/smoke.toml", help="TOML file")
  args = parser.parse_args(argv)
  for head in ("gaussian", "bang_bang", "bang_off_bang"):
    fields = {"policy": head} if args.agent is None else {"policy": head, "agent": args.agent}
    config = load_config(args.config, **fields)
    t = builder.sequence_length(config) if hasattr(builder, "sequence_length") else 4
    env = builder.make_env(config)
    networks = builder.make_networks(config, env)
    rng = np.random.default_rng(0)
    section = config.agent_config if hasattr(config, "agent_config") else config.mpo  # older
    batch_size = section.batch_size
    batches = [make_batch(config.head, batch_size, t, 5, 1, rng) for _ in range(30)]
    learner = builder.make_learner(config, networks, iter(batches))
    for _ in range(30):
      learner.step()
    leaves = jax.tree_util.tree_leaves(jax.device_get(learner.save()))
    h = hashlib.sha256(b"".join(np.asarray(x).tobytes() for x in leaves)).hexdigest()[:16]
    actor = builder.make_actor(config, networks, learner, None)
    timestep, actions = env.reset(), []
    for _ in range(50):
      actions.append(actor.select_action(timestep.observation))
      timestep = env.step(actions[-1])
    ha = hashlib.sha256(np.asarray(actions).tobytes()).hexdigest()[:16]
    print(head, "state", h, "actions", ha, "leaves", len(leaves))


if __name__ == "__main__":
  main()
