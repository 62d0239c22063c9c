"""bangbang-acme: MPO with Gaussian, Bang-Bang, Bang-Off-Bang and K-bin categorical policies.

Importing the package is cheap and pulls in no TensorFlow, Reverb or Launchpad; those are imported
only by the replay and distributed layers.
"""
from bangbang_acme import _quiet  # noqa: F401  (sets log-silencing defaults before any import)

__version__ = "0.1.0"
