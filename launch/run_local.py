"""Single-process training run: `python launch/run_local.py --config configs/cartpole_swingup.toml`.

Same as the `bangbang-train` console script; see --help.
"""
import sys

from bangbang_acme.cli import main

if __name__ == "__main__":
  sys.exit(main())
