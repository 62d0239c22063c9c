"""`pendulum`: pendulum swing-up under three action costs, value iteration against trained MPO
policies (paper: section on optimal control, appendix "Optimal policy under varying action cost").

Costs: none (minimum state, MS), c|u| (minimum fuel, MF) and c u² (minimum energy, ME), with
c = `COST_SCALE`, on the dense pendulum swing-up the paper's appendix names ("dense reward
function"): every step pays the pole's uprightness (1 + cos θ)/2 (`pendulum:swingup_dense`).

An earlier version of this study used dm_control's sparse reward (1 within 8 degrees of
upright) with c = 0.05: there the Gaussian never learnt to swing up under MF or ME. That is the
paper's own sparse-reward finding (with sparse rewards and an action cost only bang-bang
explores enough), not its pendulum experiment; docs/results/pendulum/README.md has both. The
paper gives no coefficient. With the dense reward, value iteration still swings up under every
cost at c = 0.5, and its maps separate into the three kinds (bang-bang under MS, bang-off-bang
under MF, smooth under ME), so c is 0.5.
"""
from __future__ import annotations

import os

import numpy as np

from bangbang_acme import pendulum, runs
from bangbang_acme.studies import base, folder, learning_curves
from bangbang_acme.studies.base import HEAD_LABELS, RunSpec

COST_SCALE = 0.5
TASK = "pendulum:swingup_dense"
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
            for seed in options.pick("seeds", (0,) if options.smoke else (0, 1, 2))]

  # The maps are stored as integers, action x MAP_SCALE (value iteration's 41 actions are
  # multiples of 1/20, so its maps are exact; the trained heads' are rounded to 0.05).
  MAP_SCALE = 20

  def grid(self, smoke: bool) -> pendulum.Grid:
    return (pendulum.Grid.make(41, 41, 10.0, 11) if smoke
            else pendulum.Grid.make(121, 121, 10.0, 41))

  def analyse(self, options, specs, out_dir):
    """Value iteration per cost, then every run's greedy map, into the study folder: per run
    `policy_map.json` (its shares, and the map itself for the first seed of each head and cost,
    which the figure shows), and `value_iteration.json`; `--report` redraws from them alone."""
    import json
    from dm_control import suite
    from bangbang_acme.run_dir import atomic_write
    physics = suite.load("pendulum", "swingup", task_kwargs={"random": 0}).physics  # same model
    dynamics = pendulum.Dynamics.from_physics(physics)
    grid = self.grid(options.smoke)
    tolerance = 1e-3
    episodes = options.episodes or (1 if options.smoke else 5)
    sign = orientation_sign(physics)
    first_seed = {}
    for spec, _ in specs:
      key = (spec.variant, spec.head)
      first_seed[key] = min(first_seed.get(key, spec.seed), spec.seed)

    def collect(spec, run_directory, data_directory):
      actions = pendulum.policy_map(runs.policy(runs.load_run(run_directory)).select_action,
                                    grid, physics)
      entry = {"shares": shares(actions)}
      if spec.seed == first_seed[(spec.variant, spec.head)]:
        entry["map"] = np.round(actions * self.MAP_SCALE).astype(int).tolist()
      atomic_write(os.path.join(data_directory, "policy_map.json"), json.dumps(entry))

    folder.export(options, specs, out_dir, collect=collect)
    solutions = {"dynamics": vars(dynamics), "tolerance": tolerance, "episodes": episodes,
                 "thetas": grid.thetas.tolist(), "omegas": grid.omegas.tolist(),
                 "num_actions": len(grid.actions), "map_scale": self.MAP_SCALE}
    for cost, (variant, _) in VARIANTS.items():
      solution = pendulum.value_iteration(dynamics, grid, cost, discount=0.99, scale=COST_SCALE,
                                          tolerance=tolerance, repeat=REPEAT, dense=True)
      run = next(s for s, _ in specs if s.variant == variant)
      environment = runs.load_run(base.run_dir(options, run)).make_environment()
      returns = [t.episode_return for t in
                 runs.rollout(environment, GridPolicy(solution, sign), episodes)]
      solutions[cost] = {"residual": solution.residual, "iterations": solution.iterations,
                         "returns": returns, "shares": shares(solution.policy),
                         "map": np.round(solution.policy * self.MAP_SCALE).astype(int).tolist()}
    atomic_write(os.path.join(out_dir, "value_iteration.json"), json.dumps(solutions))
    self.draw(out_dir)

  def report(self, out_dir):
    self.draw(out_dir)

  def draw(self, out_dir):
    import json
    specs, manifest = folder.read_manifest(out_dir)
    path = os.path.join(out_dir, "value_iteration.json")
    if not os.path.exists(path):
      raise ValueError(f"{out_dir} holds no value_iteration.json (a pendulum folder from before "
                       "the study kept its data): run the study without --report to remake it")
    with open(path) as f:
      solutions = json.load(f)
    maps_of = {}
    for spec, _ in specs:
      with open(os.path.join(folder.data_dir(out_dir, spec), "policy_map.json")) as f:
        maps_of[spec.key] = json.load(f)
    plt = base.pyplot()
    heads = list(dict.fromkeys(s.head for s, _ in specs))
    figure, axes = plt.subplots(len(VARIANTS), len(heads) + 2,
                                figsize=(3.2 * (len(heads) + 2), 2.8 * len(VARIANTS)),
                                squeeze=False)
    omegas, scale = solutions["omegas"], solutions["map_scale"]
    extent = [omegas[0], omegas[-1], -np.pi, np.pi]
    results, rows = {"tolerance": solutions["tolerance"], "dynamics": solutions["dynamics"]}, []
    for row, (cost, (variant, _)) in enumerate(VARIANTS.items()):
      vi = solutions[cost]
      groups = {h: [s for s, _ in specs if s.variant == variant and s.head == h] for h in heads}
      maps = {"VI": np.asarray(vi["map"]) / scale}
      for head, group in groups.items():
        first = min(group, key=lambda s: s.seed)
        maps[head] = np.asarray(maps_of[first.key]["map"]) / scale
      directories = {h: [folder.data_dir(out_dir, s) for s in g] for h, g in groups.items()}
      results[cost] = {
          "residual": vi["residual"], "iterations": vi["iterations"], "vi_return": vi["returns"],
          "shares": {"VI": vi["shares"], **{h: maps_of[min(g, key=lambda s: s.seed).key]["shares"]
                                              for h, g in groups.items()}},
          "shares_per_seed": {h: [maps_of[s.key]["shares"] for s in g]
                              for h, g in groups.items()},
          "final": {h: learning_curves.final_returns(d) for h, d in directories.items()}}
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
      axes[row, -1].axhline(np.mean(vi["returns"]), color="k", ls="--", lw=0.8,
                            label="value iteration")
      for label in maps:
        share = results[cost]["shares"][label]
        rows.append([cost, "value iteration" if label == "VI" else HEAD_LABELS.get(label, label),
                     f"{share['extreme']:.2f}", f"{share['zero']:.2f}",
                     f"{share['interior']:.2f}",
                     base.mean_std(vi["returns"]) if label == "VI"
                     else base.mean_std(results[cost]["final"][label])])
    # One legend for the learning curves, below the panels, never over a curve.
    handles, labels = axes[0, -1].get_legend_handles_labels()
    figure.legend(handles, labels, loc="lower center", ncol=max(1, len(labels)), fontsize=7,
                  frameon=False)
    figure.suptitle(self.doc, fontsize=10)
    figure.tight_layout(rect=(0, 0.04, 1, 1))
    folder.stamp_smoke(figure, manifest)
    table = base.markdown_table(
        ["cost", "policy", "map at bounds", "map near 0", "map in between", "return"], rows)
    residuals = ", ".join(f"{c}: {solutions[c]['residual']:.1e}" for c in VARIANTS)
    preamble = (folder.manifest_line(manifest) +
                f"Dense reward (1 + cos θ)/2 per physics step; action cost scale c = "
                f"{COST_SCALE}; value iteration on a {len(solutions['thetas'])} x {len(omegas)} "
                f"(angle x velocity) grid with {solutions['num_actions']} actions, each action "
                f"held for {REPEAT} physics steps (as the agents' action repeat), discount 0.99 "
                f"per decision, to a Bellman residual below {solutions['tolerance']} "
                f"({residuals}). Maps of the trained heads are of the first seed's greedy "
                f"policy (the shares of every seed are in results.json); returns of value "
                f"iteration are {solutions['episodes']} episode(s) of its policy in the task.\n")
    base.write_outputs(out_dir, self.name, {self.name: figure}, table, results, preamble)
