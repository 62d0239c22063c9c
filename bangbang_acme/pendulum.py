"""dm_control's pendulum swing-up as equations, and value iteration on an (angle, velocity) grid.

The equations are read off the MuJoCo model (inertia, gravity torque, damping, time step) and
reproduce MuJoCo's step: its Euler integrator treats joint damping implicitly, so

    acc = (k sin(theta) + u - b omega) / (I + h b),   omega' = omega + h acc,
    theta' = theta + h omega'

(`tests/test_pendulum.py` checks this against `physics.step()` to 1e-9). theta = 0 is upright;
the task's reward is 1 while cos(theta') >= cos(8 deg), else 0 (dm_control's swing-up); the
dense reward is uprightness (1 + cos(theta'))/2, dm_control's cartpole shaping term and the
paper's dense pendulum (`pendulum:swingup_dense`). An action cost c |u|^p is subtracted: none is the minimum-state (MS) problem, p = 1 minimum fuel (MF), p = 2 minimum energy
(ME).
"""
from __future__ import annotations

import dataclasses

import numpy as np

COSINE_BOUND = np.cos(np.deg2rad(8.0))   # dm_control's pendulum: reward 1 within 8 degrees
COSTS = {"MS": 0, "MF": 1, "ME": 2}      # name -> exponent p of the action cost (0: no cost)


@dataclasses.dataclass(frozen=True)
class Dynamics:
  inertia: float        # joint-space inertia I
  gravity: float        # k: gravity torque k sin(theta)
  damping: float        # b
  timestep: float       # h
  gear: float = 1.0

  @classmethod
  def from_physics(cls, physics) -> "Dynamics":
    """Constants read from the MuJoCo model of dm_control's pendulum."""
    gear = float(physics.model.actuator_gear[0, 0])

    def acceleration(theta, u):  # at rest, so damping does not act
      with physics.reset_context():
        physics.data.qpos[0] = theta
        physics.data.qvel[0] = 0.0
        physics.data.ctrl[0] = u
      physics.forward()  # the context's own forward leaves actuation out of qacc
      return float(physics.data.qacc[0])

    inertia = gear / acceleration(0.0, 1.0)      # upright: no gravity torque
    gravity = acceleration(np.pi / 2, 0.0) * inertia
    return cls(inertia=inertia, gravity=gravity, damping=float(physics.model.dof_damping[0]),
               timestep=float(physics.model.opt.timestep), gear=gear)

  def step(self, theta, omega, u):
    """The next (theta, omega), wrapped to [-pi, pi); broadcasts."""
    h, b = self.timestep, self.damping
    u = np.clip(u, -1.0, 1.0)
    acc = (self.gravity * np.sin(theta) + self.gear * u - b * omega) / (self.inertia + h * b)
    omega = omega + h * acc
    theta = theta + h * omega
    return wrap(theta), omega


def wrap(theta):
  return (np.asarray(theta) + np.pi) % (2 * np.pi) - np.pi


def reward(theta_next, u, cost: str = "MS", scale: float = 0.5, dense: bool = False):
  """The task's reward at the next state (sparse, or `dense`) minus the action cost
  `scale * |u|^p`."""
  cosine = np.cos(theta_next)
  r = (1 + cosine) / 2 if dense else (cosine >= COSINE_BOUND).astype(np.float64)
  p = COSTS[cost]
  return r - scale * np.abs(np.clip(u, -1, 1)) ** p if p else r


@dataclasses.dataclass
class Grid:
  thetas: np.ndarray    # [A], periodic over [-pi, pi)
  omegas: np.ndarray    # [W], clipped at its ends
  actions: np.ndarray   # [U]

  @classmethod
  def make(cls, num_thetas=181, num_omegas=161, max_omega=10.0, num_actions=41) -> "Grid":
    return cls(np.linspace(-np.pi, np.pi, num_thetas, endpoint=False),
               np.linspace(-max_omega, max_omega, num_omegas), np.linspace(-1, 1, num_actions))


def _interpolation(grid: Grid, theta, omega):
  """Indices and weights of bilinear interpolation (periodic in theta, clipped in omega)."""
  a, w = len(grid.thetas), len(grid.omegas)
  dtheta = 2 * np.pi / a
  x = (wrap(theta) + np.pi) / dtheta
  i0 = np.floor(x).astype(np.int64) % a
  fx = x - np.floor(x)
  i1 = (i0 + 1) % a
  dw = grid.omegas[1] - grid.omegas[0]
  y = np.clip((omega - grid.omegas[0]) / dw, 0, w - 1)
  j0 = np.minimum(np.floor(y).astype(np.int64), w - 2)
  fy = y - j0
  j1 = j0 + 1
  index = np.stack([i0 * w + j0, i0 * w + j1, i1 * w + j0, i1 * w + j1])
  weight = np.stack([(1 - fx) * (1 - fy), (1 - fx) * fy, fx * (1 - fy), fx * fy])
  return index, weight


@dataclasses.dataclass
class Solution:
  grid: Grid
  values: np.ndarray        # [A, W]
  policy: np.ndarray        # [A, W] the greedy action
  residual: float           # max |T V - V| at the end
  iterations: int
  cost: str


def value_iteration(dynamics: Dynamics, grid: Grid, cost: str = "MS", discount: float = 0.99,
                    scale: float = 0.5, tolerance: float = 1e-4, max_iterations: int = 5000,
                    repeat: int = 1, dense: bool = False) -> Solution:
  """V(s) = max_u r(s, u) + discount V(f(s, u)) on `grid`, until the Bellman residual (max norm)
  is below `tolerance`. Ties between actions go to the smallest |u| (the grid of actions is
  searched from 0 outwards), so a bang-bang map is not an artefact of tie-breaking.

  With `repeat` > 1 a decision holds u for that many physics steps, and r sums their rewards
  (the environment's action repeat); `discount` is per decision. `dense` picks the dense reward."""
  theta, omega, u = np.meshgrid(grid.thetas, grid.omegas, grid.actions, indexing="ij")
  theta_next, omega_next, rewards = theta, omega, 0.0
  for _ in range(repeat):
    theta_next, omega_next = dynamics.step(theta_next, omega_next, u)
    rewards = rewards + reward(theta_next, u, cost, scale, dense)  # [A, W, U]
  index, weight = _interpolation(grid, theta_next, omega_next)    # [4, A, W, U]
  order = np.argsort(np.abs(grid.actions), kind="stable")         # 0 first, then outwards
  values = np.zeros((len(grid.thetas), len(grid.omegas)))
  residual = np.inf
  for iteration in range(1, max_iterations + 1):
    q = rewards + discount * np.sum(weight * values.reshape(-1)[index], axis=0)
    new = q.max(axis=-1)
    residual = float(np.max(np.abs(new - values)))
    values = new
    if residual < tolerance:
      break
  q = rewards + discount * np.sum(weight * values.reshape(-1)[index], axis=0)
  best = order[np.argmax(q[..., order] >= q.max(-1, keepdims=True) - 1e-9, axis=-1)]
  return Solution(grid, values, grid.actions[best], residual, iteration, cost)


def policy_map(act, grid: Grid, physics) -> np.ndarray:
  """[A, W] actions of `act(observation)` at each grid state, with the observation made by the
  task itself (pole orientation, angular velocity) so it is exactly what an agent sees."""
  out = np.zeros((len(grid.thetas), len(grid.omegas)))
  for i, theta in enumerate(grid.thetas):
    with physics.reset_context():
      physics.data.qpos[0] = theta
    orientation = np.asarray(physics.named.data.xmat["pole", ["zz", "xz"]], np.float32)
    for j, omega in enumerate(grid.omegas):
      observation = np.concatenate([orientation, [omega]]).astype(np.float32)
      out[i, j] = float(np.clip(np.asarray(act(observation)).reshape(-1)[0], -1, 1))
  return out
