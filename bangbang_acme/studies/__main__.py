"""`python -m bangbang_acme.studies NAME ...`: the same as `bangbang-study`."""
import sys

from bangbang_acme.studies import main

sys.exit(main())
