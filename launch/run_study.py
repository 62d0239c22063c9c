"""One of the paper's studies: `python launch/run_study.py histograms --smoke`.

Same as the `bangbang-study` console script; see --help.
"""
import sys

from bangbang_acme.studies import main

if __name__ == "__main__":
  sys.exit(main())
