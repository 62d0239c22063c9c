"""The README's quick start has exactly two commands, both Makefile targets, and CI runs the
test one (`make test`); the README names `make test-all` for the slow tests."""
import os
import re

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def read(name):
  with open(os.path.join(ROOT, name)) as f:
    return f.read()


def test_quick_start_commands_exist_and_ci_runs_the_test_command():
  quick_start = read("README.md").split("## Quick start", 1)[1].split("\n## ", 1)[0]
  block = re.search(r"```bash\n(.*?)```", quick_start, re.S).group(1)
  commands = [line.split("#")[0].strip() for line in block.splitlines() if line.strip()]
  assert commands == ["make train", "make test"]
  targets = re.findall(r"^([a-z-]+):", read("Makefile"), re.M)
  assert "train" in targets and "test" in targets
  train = read("Makefile").split("\ntrain:", 1)[1].split("\n\n", 1)[0]
  assert "bangbang-launch" in train and "--num_actors 2" in train  # the distributed program
  ci = [line.strip() for line in read(".ci/run").splitlines()
        if line.strip() and not line.startswith("#")]
  assert "make test" in ci and "make test-all" not in ci and "`make test-all`" in quick_start
  test_all = read("Makefile").split("\ntest-all:", 1)[1].split("\n\n", 1)[0]
  assert "pytest" in test_all and "--runslow" in test_all


def test_committed_results_and_fixtures_are_not_git_ignored():
  """What `--report` redraws from (docs/results/, tests/fixtures/) must reach a clean clone: an
  ignore rule such as a bare `runs/` once hid every run's CSV and config from git, and the
  report test passed here but failed in CI."""
  import subprocess
  ignored = subprocess.run(
      ["git", "ls-files", "--others", "--ignored", "--exclude-standard", "--",
       "docs/results", "tests/fixtures"], cwd=ROOT, capture_output=True, text=True, check=True)
  assert ignored.stdout.split() == []
