"""Test options: `--runslow` also runs tests marked `slow` (left out of the default suite)."""
import pytest

from bangbang_acme import _quiet  # noqa: F401  (quiet logs and headless MuJoCo in every test)


def pytest_addoption(parser):
  parser.addoption("--runslow", action="store_true", help="also run tests marked slow")


def pytest_collection_modifyitems(config, items):
  if config.getoption("--runslow"):
    return
  deselected = [item for item in items if "slow" in item.keywords]
  if deselected:
    config.hook.pytest_deselected(items=deselected)
    items[:] = [item for item in items if "slow" not in item.keywords]
