"""How far a trained policy's actions sit at the bounds, its mean against its samples.

The `histograms` study bins the greedy policy's actions (the Gaussian's mean), as the issue
asks; the paper's figure does not say which. This probe rolls out one run's final policy both
ways over the same number of steps and prints the share within 0.1 of a bound and the 11-bin
counts of each (sampled actions clipped to the bounds, as the environment applies them):

  .venv/bin/python bench/sampled_actions.py RUN_DIR [--steps 1000] [--seed 0]
"""
import argparse

import numpy as np

from bangbang_acme import runs
from bangbang_acme.cli import HelpFormatter
from bangbang_acme.studies import behaviour


def main():
  parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                   formatter_class=HelpFormatter)
  parser.add_argument("run_dir", help="a finished run's folder (its config.json and checkpoint)")
  parser.add_argument("--steps", type=int, default=behaviour.HISTOGRAM_STEPS,
                      help="environment steps to roll out each way")
  parser.add_argument("--seed", type=int, default=0, help="seed of the rollouts")
  args = parser.parse_args()
  run = runs.load_run(args.run_dir)
  for greedy in (True, False):
    a, returns = behaviour.policy_actions(run, args.steps, greedy, args.seed)
    a = np.clip(a, -1.0, 1.0)
    print(f"{'greedy' if greedy else 'sampled':8s} returns {np.round(returns, 1).tolist()} "
          f"within 0.1 of a bound {behaviour.saturation(a):.2f} "
          f"counts {behaviour.histogram(a).tolist()}")


if __name__ == "__main__":
  main()
