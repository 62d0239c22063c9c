"""bangbang-acme: bang-bang (Bernoulli) policies for continuous control with MPO, Acme-style.

The supported install is `make setup` (or any `make` target): a Python 3.10 venv with the exact,
verified set in requirements/lock.txt installed with --no-deps. `pip install .` alone gives the
pure-JAX algorithm core; `studies` adds what the figures and videos need, `test` what the tests
need. The `distributed` extra lists the 2022 DeepMind stack (Python 3.10 only) but pip cannot
resolve it: dm-acme 0.4.0 pins dm-launchpad 0.5.0 and the stack runs 0.5.2 (the lock installs it
with --no-deps; requirements/accepted-conflicts.txt).
"""
import setuptools

# What the algorithm core and the environments import (no TensorFlow, Reverb or Launchpad);
# tests/test_install.py checks these lists against the package's imports.
CORE = [
    "numpy>=1.24",
    "jax>=0.4.30",
    "dm-haiku>=0.0.12",
    "optax>=0.2",
    "dm-env>=1.6",
    "dm_control>=1.0.16",
    'tomli>=2; python_version < "3.11"',
]

# bangbang-study's figures and bangbang-video's MP4s and GIFs.
STUDIES = [
    "matplotlib>=3.5",
    "pillow>=9",
    "imageio>=2.20",
    "imageio-ffmpeg>=0.4",
]

# The test suite: rlax and chex check the losses against a second implementation.
TEST = [
    "pytest>=7",
    "pytest-timeout>=2",
    "psutil",
    "rlax>=0.1.6",
    "chex>=0.1.86",
]

# Replay, actors and the Launchpad program. Pinned as in requirements/lock.txt (why: docs/development.md).
# Ray, for studies on a cluster (bangbang_acme/studies/cluster.py): the newest Ray that installs
# beside the lock (requirements/cluster.txt says why).
CLUSTER = ["ray==2.48.0"]
DISTRIBUTED = [
    "dm-acme==0.4.0",
    "dm-reverb==0.7.0",
    "dm-launchpad==0.5.2",
    "tensorflow-cpu==2.8.4",
    "tensorboard==2.8.0",
    "tqdm",
    "absl-py",
    "dm-tree",  # replay.QueueIterator rebuilds PPO's batches with tree.unflatten_as
]

setuptools.setup(
    name="bangbang-acme",
    version="0.1.0",
    description="Bang-bang (Bernoulli) and Gaussian MPO for continuous control, Acme-style.",
    long_description=__doc__,
    # configs/ (task files, the paper's settings, the benchmark protocol) travels with an
    # installed package as bangbang_acme/configs; a checkout reads its own (experiment.CONFIGS).
    packages=setuptools.find_packages(include=["bangbang_acme", "bangbang_acme.*"])
    + ["bangbang_acme.configs"],
    package_dir={"bangbang_acme.configs": "configs"},
    package_data={"bangbang_acme": ["loopback.c"],  # built at launch (bangbang_acme/loopback.py)
                  "bangbang_acme.configs": ["*.toml"]},
    python_requires=">=3.10",
    license="Apache-2.0",
    install_requires=CORE,
    extras_require={"distributed": [f'{r}; python_version == "3.10"' for r in DISTRIBUTED],
                    "studies": STUDIES, "test": TEST,
                    "cluster": CLUSTER},
    entry_points={"console_scripts": ["bangbang-train = bangbang_acme.cli:main",
                                      "bangbang-launch = bangbang_acme.cli:main_distributed",
                                      "bangbang-node = bangbang_acme.services:main",
                                      "bangbang-study = bangbang_acme.studies:main",
                                      "bangbang-video = bangbang_acme.video:main"]},
    classifiers=[
        "Programming Language :: Python :: 3.10",
        "Topic :: Scientific/Engineering :: Artificial Intelligence",
    ],
)
