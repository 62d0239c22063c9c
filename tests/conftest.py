"""Test options: `--runslow` also runs tests marked `slow` (left out of the default suite);
`--docker` runs the tests marked `docker` (they build the image and need a Docker daemon and
root: `make test-docker`); the `tmpfs` fixture (small or read-only filesystems)."""
import pytest

from bangbang_acme import _quiet  # noqa: F401  (quiet logs and headless MuJoCo in every test)


def pytest_addoption(parser):
  parser.addoption("--runslow", action="store_true", help="also run tests marked slow")
  parser.addoption("--docker", action="store_true",
                   help="also run tests marked docker (build the image, run compose)")


def pytest_collection_modifyitems(config, items):
  left_out = {marker for marker, option in (("slow", "--runslow"), ("docker", "--docker"))
              if not config.getoption(option)}
  deselected = [item for item in items if left_out & set(item.keywords)]
  if deselected:
    config.hook.pytest_deselected(items=deselected)
    items[:] = [item for item in items if not left_out & set(item.keywords)]


@pytest.fixture
def tmpfs(tmp_path):
  """`tmpfs("96m")` or `tmpfs("1m", read_only=True)`: a fresh filesystem of that size under
  tmp_path, unmounted afterwards. Mounting needs root (CI runs as root; root also ignores file
  modes, so a chmod could not stand in for a read-only or full filesystem)."""
  import os
  import subprocess
  mounted = []

  def mount(size: str, read_only: bool = False):
    if os.geteuid() != 0:
      pytest.skip("mounting a small filesystem needs root")
    path = tmp_path / f"fs{len(mounted)}"
    path.mkdir()
    options = f"size={size}" + (",ro" if read_only else "")
    subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], check=True)
    mounted.append(path)
    return path

  yield mount
  for path in mounted:
    subprocess.run(["umount", "-l", str(path)], check=False)


@pytest.fixture
def interrupted():
  """`interrupted(command, csv_path, rows)`: starts `command`, sends SIGINT once `csv_path`
  has `rows` data rows, and returns (returncode, stdout, stderr)."""
  import os
  import signal
  import subprocess
  import time

  def run(command, csv_path, rows, timeout=240):
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    deadline = time.time() + timeout
    while not (os.path.exists(csv_path) and len(open(csv_path).readlines()) > rows):
      assert process.poll() is None and time.time() < deadline, process.communicate()
      time.sleep(0.2)
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=60)
    return process.returncode, stdout, stderr

  return run


@pytest.fixture(scope="session")
def heads_smoke(tmp_path_factory):
  """The heads study's smoke runs, trained once for the session (tests/test_studies.py,
  tests/test_committed_runs.py): every test that analyses them depends on this fixture, not on
  another test having run first. -> (out, first command's result)."""
  from study_commands import SMOKE, study
  out = str(tmp_path_factory.mktemp("studies"))
  return out, study("heads", *SMOKE, "--out", out)


@pytest.fixture(scope="session")
def out(heads_smoke):
  return heads_smoke[0]
