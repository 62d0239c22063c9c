"""Point-mass exploration tasks (paper: figure "Pointmass exploration tasks").

dm_control's point_mass model (a 0.3 kg mass on two damped slide joints, force 0.1 N per axis
at |u| = 1, arena [-0.3, 0.3]^2, 1000 steps of 0.02 s), with this project's tasks:

- `pointmass:explore`: no reward; every episode starts at rest at the centre.
- `pointmass:circles`: sparse rewards inside circles (`CIRCLES`, value per step) and no resets:
  an episode ends at the time limit, and the next starts where the last one left off.

The task records where the mass goes (`Visits`: cells of a `GRID` x `GRID` grid over the arena,
the control step each cell was first entered, a trail of every `TRAIL_EVERY`-th position).
Its `VisitsObserver`, an observer of the episode loop that the task hands out
(`episode_observers`, which the runners ask every task for without naming any), keeps it per
actor in `<run_dir>/visits/<actor>.npz`: restored when made for a resumed run, written after
each finished episode. A resumed `circles` run restarts at the centre.
"""
from __future__ import annotations

import collections
import functools
import io
import os

import numpy as np

ARENA = 0.3
GRID = 20
TRAIL_EVERY = 5
# (x, y, radius, reward per step). A small reward near the start, larger ones farther away.
CIRCLES = ((0.08, 0.0, 0.03, 0.1), (-0.15, 0.15, 0.03, 0.5), (0.2, -0.2, 0.03, 1.0))
TASKS = ("explore", "circles")
VISITS_DIR = "visits"


class Visits:
  """Cells visited over a run: counts, first-visit control step, and a sparse trail."""

  def __init__(self, grid: int = GRID):
    self.grid = grid
    self.steps = 0
    self.counts = np.zeros((grid, grid), np.int64)
    self.first = np.full((grid, grid), -1, np.int64)
    self.trail = []  # (step, x, y)

  def cell(self, position) -> tuple[int, int]:
    ij = np.floor((np.asarray(position) + ARENA) / (2 * ARENA) * self.grid).astype(int)
    i, j = np.clip(ij, 0, self.grid - 1)
    return int(i), int(j)

  def add(self, position):
    i, j = self.cell(position)
    self.counts[i, j] += 1
    if self.first[i, j] < 0:
      self.first[i, j] = self.steps
    if self.steps % TRAIL_EVERY == 0:
      self.trail.append((self.steps, float(position[0]), float(position[1])))
    self.steps += 1

  def coverage(self) -> float:
    return float(np.mean(self.counts > 0))

  def to_bytes(self) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, steps=self.steps, counts=self.counts, first=self.first,
             trail=np.asarray(self.trail, np.float64).reshape(-1, 3))
    return buffer.getvalue()

  @classmethod
  def load(cls, path: str) -> "Visits":
    with np.load(path) as data:
      visits = cls(int(data["counts"].shape[0]))
      visits.steps = int(data["steps"])
      visits.counts = data["counts"].copy()
      visits.first = data["first"].copy()
      visits.trail = [tuple(row) for row in data["trail"]]
    return visits


@functools.lru_cache(maxsize=None)
def _task_class():
  """The task class, defined on first use so that importing this module needs no dm_control."""
  from dm_control.suite import base

  class Exploration(base.Task):
    """Point mass in x-y; reward only inside `circles`; `continuing` keeps the state across
    episodes (the mass starts at the centre only once)."""

    def __init__(self, circles=(), continuing=False, random=None):
      self._circles = tuple(circles)
      self._continuing = continuing
      self._state = None
      self.visits = Visits()
      super().__init__(random=random)

    def initialize_episode(self, physics):
      if self._continuing and self._state is not None:
        physics.data.qpos[:], physics.data.qvel[:] = self._state
      else:
        physics.data.qpos[:] = 0.0
        physics.data.qvel[:] = 0.0
      super().initialize_episode(physics)

    def after_step(self, physics):
      position = physics.position()
      self.visits.add(position)
      if self._continuing:
        self._state = (position.copy(), physics.velocity().copy())

    def get_observation(self, physics):
      observation = collections.OrderedDict()
      observation["position"] = physics.position()
      observation["velocity"] = physics.velocity()
      return observation

    def get_reward(self, physics):
      x, y = physics.position()
      return float(sum(value for cx, cy, r, value in self._circles
                       if (x - cx) ** 2 + (y - cy) ** 2 <= r * r))

    def episode_observers(self, run_dir: str, label: str, resume: bool) -> list:
      return [VisitsObserver(self, run_dir, label, resume)]

  return Exploration


def load(name: str, random=None, time_limit: float = 20.0):
  """A `control.Environment` for 'explore' or 'circles'."""
  from dm_control.rl import control
  from dm_control.suite import point_mass

  if name not in TASKS:
    raise ValueError(f"unknown pointmass task {name!r}; valid: {', '.join(TASKS)}")
  physics = point_mass.Physics.from_xml_string(*point_mass.get_model_and_assets())
  task = _task_class()(circles=CIRCLES if name == "circles" else (),
                       continuing=name == "circles", random=random)
  return control.Environment(physics, task, time_limit=time_limit)


class VisitsObserver:
  """An observer of the episode loop (`loops.run_episode(observers=...)`): the task's `Visits`
  across stops, continued from `visits/<label>.npz` when made with `resume` (and the file
  exists), written there (atomically) after every finished episode."""

  def __init__(self, task, run_dir: str, label: str, resume: bool):
    self._task = task
    self._path = os.path.join(run_dir, VISITS_DIR, f"{label}.npz")
    if resume and os.path.exists(self._path):
      task.visits = Visits.load(self._path)

  def on_episode_end(self, episode):
    from bangbang_acme.run_dir import atomic_write
    atomic_write(self._path, self._task.visits.to_bytes(), mode="wb")  # makes the folder


def read_visits(run_dir: str) -> dict:
  """label -> `Visits` for every actor of a run."""
  directory = os.path.join(run_dir, VISITS_DIR)
  if not os.path.isdir(directory):
    return {}
  return {name[:-4]: Visits.load(os.path.join(directory, name))
          for name in sorted(os.listdir(directory)) if name.endswith(".npz")}
