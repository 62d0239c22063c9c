"""The study command as the tests run it (`launch/run_study.py` in a subprocess) and readers of
what a study writes; shared by tests/test_studies.py and tests/test_study_mechanics.py."""
import json
import os
import subprocess
import sys

STUDY = [sys.executable, "launch/run_study.py"]
SMOKE = ["--smoke", "--tasks", "cartpole:swingup"]


def study(*args, check=True, timeout=300):
  result = subprocess.run(STUDY + list(args), capture_output=True, text=True, timeout=timeout)
  if check and result.returncode != 0:
    raise AssertionError(f"exit {result.returncode}\n{result.stdout}\n{result.stderr[-3000:]}")
  return result


def outputs(out, name):
  directory = os.path.join(out, name)
  with open(os.path.join(directory, "results.json")) as f:
    results = json.load(f)
  with open(os.path.join(directory, "table.md")) as f:
    table = f.read()
  return directory, results, table


def assert_png(path):
  import matplotlib.image
  image = matplotlib.image.imread(path)
  assert image.ndim == 3 and image.shape[0] > 200 and image.shape[1] > 300
  assert image[..., :3].std() > 0.05  # not a blank canvas
