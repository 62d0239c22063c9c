"""The install declares what the package imports: every third-party module that
bangbang_acme/ (or tests/) imports belongs to a distribution that setup.py lists, in the core
or the extra that part needs, and the core lists nothing the core does not import."""
import ast
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# Import name -> distribution name, for every third-party import of the package and tests.
DISTRIBUTION = {
    "numpy": "numpy", "jax": "jax", "haiku": "dm-haiku", "optax": "optax", "dm_env": "dm-env",
    "dm_control": "dm_control", "absl": "absl-py", "tomli": "tomli", "reverb": "dm-reverb",
    "launchpad": "dm-launchpad", "acme": "dm-acme", "tensorflow": "tensorflow-cpu",
    "tensorboard": "tensorboard", "tqdm": "tqdm", "matplotlib": "matplotlib", "PIL": "pillow", "imageio": "imageio",
    "pytest": "pytest", "rlax": "rlax", "chex": "chex", "psutil": "psutil",
    "courier": "dm-launchpad", "ray": "ray", "tree": "dm-tree",
}
# Modules that run only with the distributed stack, or only for figures and videos.
DISTRIBUTED_MODULES = {"replay", "nodes", "launcher", "distributed", "local", "builder",
                       "acting", "stopping", "loops", "run_dir", "services"}
STUDY_MODULES = {"video", "studies"}


# The project's own modules: the package, and the helpers that tests/ and bench/ import
# from beside them (tests/study_commands.py, bench/learning.py, ...).
LOCAL = {"bangbang_acme", "tomllib"} | {
    name.removesuffix(".py") for folder in ("tests", "bench")
    for name in os.listdir(os.path.join(ROOT, folder)) if name.endswith(".py")}


def declared():
  tree = ast.parse(open(os.path.join(ROOT, "setup.py")).read())
  lists = {}
  for node in tree.body:
    if isinstance(node, ast.Assign) and isinstance(node.value, ast.List):
      lists[node.targets[0].id] = [ast.literal_eval(e).split(";")[0] for e in node.value.elts]
  name = lambda r: r.split(">")[0].split("=")[0].split("<")[0].strip().lower()
  return {k: {name(r) for r in v} for k, v in lists.items()}


def imports(path):
  found = set()
  for node in ast.walk(ast.parse(open(path).read())):
    if isinstance(node, ast.Import):
      found |= {a.name.split(".")[0] for a in node.names}
    elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
      found.add(node.module.split(".")[0])
  return {m for m in found if m not in sys.stdlib_module_names and m not in LOCAL}


def python_files(folder):
  for directory, _, names in os.walk(os.path.join(ROOT, folder)):
    for name in names:
      if name.endswith(".py"):
        yield os.path.join(directory, name)


def test_setup_declares_what_the_package_and_tests_import():
  lists = declared()
  core = lists["CORE"]
  extras = lists["STUDIES"] | lists["TEST"] | lists["DISTRIBUTED"] | lists["CLUSTER"]
  core_imported = set()
  for path in python_files("bangbang_acme"):
    relative = os.path.relpath(path, os.path.join(ROOT, "bangbang_acme"))
    module = relative.split(os.sep)[0].removesuffix(".py")  # a top-level module or package
    for name in imports(path):
      assert name in DISTRIBUTION, f"{path} imports {name}: add it to setup.py and this table"
      distribution = DISTRIBUTION[name].lower()
      if module in STUDY_MODULES:  # the studies on a Ray cluster too (studies/cluster.py)
        allowed = core | lists["STUDIES"] | lists["DISTRIBUTED"] | lists["CLUSTER"]
      elif module in DISTRIBUTED_MODULES:
        allowed = core | lists["DISTRIBUTED"]
      else:
        allowed = core | lists["DISTRIBUTED"]  # lazy imports of the stack, behind a check
        if distribution not in lists["DISTRIBUTED"]:
          core_imported.add(distribution)
      assert distribution in allowed, f"{path} imports {name} ({distribution}), not declared"
  # The core declares only what the core imports (rlax and chex are test needs).
  assert core - core_imported <= {"tomli"}, f"declared in CORE but not imported by the core: {sorted(core - core_imported)}"
  assert {"rlax", "chex"} <= lists["TEST"] and not {"rlax", "chex"} & core
  assert {"matplotlib", "pillow"} <= lists["STUDIES"]
  for path in python_files("tests"):
    for name in imports(path):
      assert name in DISTRIBUTION and DISTRIBUTION[name].lower() in core | extras, (
          f"{path} imports {name}, which setup.py does not declare")


@pytest.mark.slow  # ~2 min (a fresh venv from the pip cache); make test-all runs it
def test_pip_install_of_the_studies_extra_runs_a_study_smoke(tmp_path):
  """scripts/check_install.sh: the stack from the lock, then `pip install .[studies]` resolved
  as setup.py declares it, then a study smoke from that install (not this checkout)."""
  import subprocess
  done = subprocess.run(["bash", os.path.join(ROOT, "scripts", "check_install.sh"),
                         str(tmp_path)], capture_output=True, text=True, timeout=1500)
  assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
  assert "ran a study smoke" in done.stdout
  assert os.path.exists(tmp_path / "out" / "heads" / "heads.png")
