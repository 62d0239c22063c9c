"""`pendulum`: pendulum swing-up under three action costs, value iteration against trained MPO
policies (paper: section on optimal control, appendix "Optimal policy under varying action cost").

Costs: none (minimum state, MS), c|u| (minimum fuel, MF) and c u² (minimum energy, ME), with
c = `COST_SCALE`, on dm_control's pendulum:swingup reward (1 within 8 degrees of upright). The
paper gives no coefficient; at c = 0.5 (its quadratic penalty elsewhere) value iteration finds
that swinging up does not pay under MF (the optimal policy is to do nothing), so c is 0.05, where
it still pays under every cost.
"""
from __future__ import annotations

import numpy as np

from bangbang_acme import pendulum, runs
from bangbang_acme.studies import base, learning_curves
from bangbang_acme.studies.base import HEAD_COLORS, HEAD_LABELS, RunSpec

COST_SCALE = 0.05
TASK = "pendulum:swingup"
# Every action is held for REPEAT physics steps of 0.02 s (episodes stay 1000 physics steps,
# 250 decisions), for the agents and for value iteration alike. The paper used no repeat; at
# repeat 1 and 40k env steps (seed 0) neither the Gaussian (0 at 40k) nor Bang-Bang (44) had
# learnt to swing up, and the study's 18 runs would take ~4 h here; at repeat 4 Bang-Bang
# returned 858 at 20k decisions.
REPEAT = 4
_REPEAT = (f"environment.action_repeat={REPEAT}",)
VARIANTS = {"MS": ("r4", _REPEAT),
            "MF": ("r4-MF", _REPEAT + (f"environment.action_penalty={COST_SCALE}",
                                       "environment.action_penalty_power=1")),
            "ME": ("r4-ME", _REPEAT + (f"environment.action_penalty={COST_SCALE}",
                                       "environment.action_penalty_power=2"))}
BUDGET = 40_000  # env steps (decisions) = 160k physics steps


def shares(actions) -> dict:
  """Fractions of a policy map at the bounds (|u| > 0.9), near zero (|u| < 0.1), in between."""
  a = np.abs(np.asarray(actions))
  return {"extreme": float(np.mean(a > 0.9)), "zero": float(np.mean(a < 0.1)),
          "interior": float(np.mean((a >= 0.1) & (a <= 0.9)))}


class GridPolicy:
  """The value-iteration policy as an actor: the action of the nearest grid state."""

  def __init__(self, solution: pendulum.Solution, sign: float):
    self._solution = solution
    self._sign = sign  # observation's second entry is sign * sin(theta)

  def select_action(self, observation):
    grid = self._solution.grid
    theta = np.arctan2(self._sign * observation[1], observation[0])
    i = int(np.round((pendulum.wrap(theta) + np.pi) / (2 * np.pi) * len(grid.thetas))) % len(
        grid.thetas)
    j = int(np.argmin(np.abs(grid.omegas - observation[2])))
    return np.asarray([self._solution.policy[i, j]], np.float32)


def orientation_sign(physics) -> float:
  with physics.reset_context():
    physics.data.qpos[0] = np.pi / 2
  return float(np.sign(physics.named.data.xmat["pole", "xz"]))


class Pendulum:
  name = "pendulum"
  doc = "Pendulum swing-up: value iteration vs trained policies under MS, MF and ME costs"

  def runs(self, options):
    if options.tasks and tuple(options.tasks) != (TASK,):
      raise ValueError(f"the pendulum study runs on {TASK} only")
    return [(RunSpec(TASK, head, seed, variant, overrides), options.budget(TASK, BUDGET))
            for variant, overrides in VARIANTS.values()
            for head in options.pick("heads", base.HEADS)
            for seed in options.pick("seeds", (0,) if options.smoke else (0, 1))]

  def analyse(self, options, specs, out_dir):
    from dm_control import suite
    plt = base.pyplot()
    physics = suite.load("pendulum", "swingup", task_kwargs={"random": 0}).physics
    dynamics = pendulum.Dynamics.from_physics(physics)
    grid = (pendulum.Grid.make(41, 41, 10.0, 11) if options.smoke
            else pendulum.Grid.make(121, 121, 10.0, 41))
    tolerance = 1e-3
    heads = list(dict.fromkeys(s.head for s, _ in specs))
    episodes = options.episodes or (1 if options.smoke else 5)
    figure, axes = plt.subplots(len(VARIANTS), len(heads) + 2,
                                figsize=(3.2 * (len(heads) + 2), 2.8 * len(VARIANTS)),
                                squeeze=False)
    extent = [grid.omegas[0], grid.omegas[-1], -np.pi, np.pi]
    results, rows = {"dynamics": vars(dynamics), "tolerance": tolerance}, []
    sign = orientation_sign(physics)
    for row, (cost, (variant, _)) in enumerate(VARIANTS.items()):
      solution = pendulum.value_iteration(dynamics, grid, cost, discount=0.99, scale=COST_SCALE,
                                          tolerance=tolerance, repeat=REPEAT)
      maps = {"VI": solution.policy}
      directories = {h: [base.run_dir(options, s) for s, _ in specs
                         if s.variant == variant and s.head == h] for h in heads}
      any_run = runs.load_run(directories[heads[0]][0])
      environment = any_run.make_environment()
      vi_returns = [t.episode_return for t in
                    runs.rollout(environment, GridPolicy(solution, sign), episodes)]
      for head in heads:
        run = runs.load_run(directories[head][0])  # the first seed's map
        maps[head] = pendulum.policy_map(runs.policy(run).select_action, grid, physics)
      results[cost] = {"residual": solution.residual, "iterations": solution.iterations,
                       "vi_return": vi_returns, "shares": {k: shares(v) for k, v in maps.items()},
                       "final": {h: learning_curves.final_returns(d)
                                 for h, d in directories.items()}}
      for column, (label, actions) in enumerate(maps.items()):
        ax = axes[row, column]
        image = ax.imshow(actions, origin="lower", aspect="auto", extent=extent,
                          cmap="coolwarm", vmin=-1, vmax=1)
        title = "value iteration" if label == "VI" else HEAD_LABELS.get(label, label)
        ax.set_title(f"{cost}: {title}", fontsize=9)
        ax.set_xlabel("angular velocity")
        ax.set_ylabel("angle (0 = upright)")
      figure.colorbar(image, ax=axes[row, len(maps) - 1], label="action")
      learning_curves.plot_curves(axes[row, -1], directories, f"{cost}: learning")
      axes[row, -1].axhline(np.mean(vi_returns), color="k", ls="--", lw=0.8,
                            label="value iteration")
      for label in maps:
        s = results[cost]["shares"][label]
        rows.append([cost, "value iteration" if label == "VI" else HEAD_LABELS.get(label, label),
                     f"{s['extreme']:.2f}", f"{s['zero']:.2f}", f"{s['interior']:.2f}",
                     base.mean_std(vi_returns) if label == "VI"
                     else base.mean_std(results[cost]["final"][label])])
    # One legend for the learning curves, below the panels, never over a curve.
    handles, labels = axes[0, -1].get_legend_handles_labels()
    figure.legend(handles, labels, loc="lower center", ncol=max(1, len(labels)), fontsize=7,
                  frameon=False)
    figure.suptitle(self.doc, fontsize=10)
    figure.tight_layout(rect=(0, 0.04, 1, 1))
    table = base.markdown_table(
        ["cost", "policy", "map at bounds", "map near 0", "map in between", "return"], rows)
    residuals = ", ".join(f"{c}: {results[c]['residual']:.1e}" for c in VARIANTS)
    preamble = (base.budget_line(specs, options) +
                f"Action cost scale c = {COST_SCALE}; value iteration on a {len(grid.thetas)} x "
                f"{len(grid.omegas)} (angle x velocity) grid with {len(grid.actions)} actions, "
                f"each action held for {REPEAT} physics steps (as the agents' action repeat), "
                f"discount 0.99 per decision, to a Bellman residual below {tolerance} "
                f"({residuals}). "
                "Maps of the trained heads are of the first seed's greedy policy; returns of "
                f"value iteration are {episodes} episode(s) of its policy in the task.\n")
    base.write_outputs(out_dir, self.name, {self.name: figure}, table, results, preamble)
