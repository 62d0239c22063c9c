"""Distributed training on this machine: `python launch/run_distributed.py --config
configs/cartpole_swingup.toml --num_actors 2`. Same as the `bangbang-launch` console script; see
--help. Each node is a process with its log in <run_dir>/nodes/<group>/<index>."""
import sys

from bangbang_acme.cli import main_distributed

if __name__ == "__main__":
  sys.exit(main_distributed())
