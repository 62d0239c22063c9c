"""Studies that compare heads by their learning curves: `heads`, `penalties`, `sparse`."""
from __future__ import annotations

import numpy as np

from bangbang_acme import runs
from bangbang_acme.studies import base
from bangbang_acme.studies.base import HEAD_COLORS, HEAD_LABELS, RunSpec

# Budgets per task (env steps) that this project's 2-core machine allows for a sweep; the paper
# trained for far longer (its figures run to 1-5 M steps).
BUDGETS = {"cartpole:swingup": 100_000, "cartpole:swingup_sparse": 100_000,
           "pendulum:swingup": 100_000, "walker:walk": 300_000}
DEFAULT_BUDGET = 200_000


def budget(options, task: str) -> int:
  return options.budget(task, BUDGETS.get(task, DEFAULT_BUDGET))


def plot_curves(ax, groups: dict, title: str):
  """groups: head -> run directories; one line per head, shaded ± std over seeds."""
  for head, directories in groups.items():
    steps, returns = base.curves(directories)
    if not steps.size:
      continue
    mean, std = returns.mean(0), returns.std(0)
    ax.plot(steps, mean, color=HEAD_COLORS.get(head), label=HEAD_LABELS.get(head, head))
    ax.fill_between(steps, mean - std, mean + std, color=HEAD_COLORS.get(head), alpha=0.2)
  ax.set_title(title)
  ax.set_xlabel("env steps")
  ax.set_ylabel("evaluation return")
  ax.grid(alpha=0.3)


def final_returns(directories) -> list:
  """Each run's last evaluation."""
  return [float(log["return_mean"][-1]) for log in map(runs.read_log, directories) if log]


class _CurveStudy:
  """A grid of panels (one per (task, variant)) with one learning curve per head."""
  name = ""
  doc = ""
  tasks = ()

  def variants(self, task: str) -> list:
    """[(panel label, RunSpec task, variant, overrides)] for one task."""
    return [(task, task, "base", ())]

  def runs(self, options):
    specs = []
    for task in options.pick("tasks", self.tasks):
      for _, run_task, variant, overrides in self.variants(task):
        for head in options.pick("heads", base.HEADS):
          for seed in options.pick("seeds", (0,) if options.smoke else (0, 1)):
            specs.append((RunSpec(run_task, head, seed, variant, tuple(overrides)),
                          budget(options, run_task)))
    return specs

  def analyse(self, options, specs, out_dir):
    plt = base.pyplot()
    panels = []
    for task in options.pick("tasks", self.tasks):
      for label, run_task, variant, _ in self.variants(task):
        groups = {}
        for spec, _ in specs:
          if spec.task == run_task and spec.variant == variant:
            groups.setdefault(spec.head, []).append(base.run_dir(options, spec))
        panels.append((label, groups))
    columns = min(len(panels), 3)
    rows_n = -(-len(panels) // columns)
    figure, axes = plt.subplots(rows_n, columns, figsize=(4.6 * columns, 3.6 * rows_n),
                                squeeze=False)
    rows, results = [], {}
    for ax, (label, groups) in zip(axes.flat, panels):
      plot_curves(ax, groups, label)
      for head, directories in groups.items():
        final = final_returns(directories)
        best = [float(np.max(log["return_mean"])) for log in map(runs.read_log, directories)
                if log]
        results[f"{label}/{head}"] = {"final": final, "best": best}
        rows.append([label, HEAD_LABELS.get(head, head), len(final), base.mean_std(final),
                     base.mean_std(best)])
    for ax in list(axes.flat)[len(panels):]:
      ax.axis("off")
    axes.flat[0].legend()
    figure.suptitle(self.doc)
    figure.tight_layout()
    table = base.markdown_table(["panel", "head", "seeds", "final return", "best evaluation"],
                                rows)
    base.write_outputs(out_dir, self.name, {self.name: figure}, table, results,
                       base.budget_line(specs, options))


class Heads(_CurveStudy):
  name = "heads"
  doc = "Learning curves of Gaussian, Bang-Bang and Bang-Off-Bang MPO"
  tasks = ("cartpole:swingup", "cartpole:swingup_sparse", "pendulum:swingup", "walker:walk")


class Penalties(_CurveStudy):
  """Training with a quadratic action penalty r - 0.5 Σa²/|A|, an action-difference penalty
  r - 0.5 Σ(a - a_prev)²/|A| (previous action in the observation), and both. The curves show
  the penalised objective; the table adds the nominal return and saturation of greedy rollouts."""
  name = "penalties"
  doc = "Training under action penalties (return on the penalised objective)"
  tasks = ("cartpole:swingup", "walker:walk")
  PENALTIES = {
      "none": (),
      "quadratic": ("environment.action_penalty=0.5",),
      "difference": ("environment.action_difference_penalty=0.5",),
      "both": ("environment.action_penalty=0.5", "environment.action_difference_penalty=0.5"),
  }

  def variants(self, task):
    return [(f"{task} {name}", task, "base" if name == "none" else f"pen-{name}", overrides)
            for name, overrides in self.PENALTIES.items()]

  def analyse(self, options, specs, out_dir):
    super().analyse(options, specs, out_dir)
    # The nominal (unpenalised) return and the saturation of each run's greedy rollouts.
    from bangbang_acme.studies import behaviour
    episodes = options.episodes or (1 if options.smoke else 3)
    rows, results = [], {}
    for spec, _ in specs:
      run = runs.load_run(base.run_dir(options, spec))
      trajectories = runs.rollout(run.make_environment(), runs.policy(run), episodes)
      penalised = [t.episode_return for t in trajectories]
      nominal = [t.episode_return + penalty(run.config.environment, t.actions)
                 for t in trajectories]
      actions = np.concatenate([t.actions for t in trajectories])
      results[spec.key] = {"penalised": penalised, "nominal": nominal,
                           "saturated": behaviour.saturation(actions)}
      rows.append([spec.task, spec.variant, HEAD_LABELS.get(spec.head, spec.head), spec.seed,
                   f"{np.mean(penalised):.1f}", f"{np.mean(nominal):.1f}",
                   f"{behaviour.saturation(actions):.2f}"])
    table = base.markdown_table(["task", "variant", "head", "seed", "penalised return",
                                 "nominal return", "share \\|a\\| > 0.9"], rows)
    import json
    import os
    from bangbang_acme.run_dir import atomic_write
    with open(os.path.join(out_dir, "table.md")) as f:
      curves_table = f.read()
    atomic_write(os.path.join(out_dir, "table.md"), curves_table +
                 f"\nGreedy rollouts ({episodes} episode(s) per run):\n\n{table}")
    atomic_write(os.path.join(out_dir, "rollouts.json"), json.dumps(results, indent=2))


def penalty(options, actions: np.ndarray) -> float:
  """The total penalty that the environment's penalty wrappers took from an episode of
  `actions` ([T, |A|], one per agent step), so penalised return + this = nominal return.
  Exact for action_repeat 1 (the quadratic penalty acts per physics step, inside repeat)."""
  a = np.clip(np.asarray(actions, np.float64), -1.0, 1.0)
  cost = np.abs(a) ** options.action_penalty_power
  total = options.action_penalty * float(np.sum(np.mean(cost, axis=1))) * options.action_repeat
  if options.action_difference_penalty:
    previous = np.concatenate([np.zeros_like(a[:1]), a[:-1]])
    total += options.action_difference_penalty * float(np.sum(np.mean((a - previous) ** 2, 1)))
  return total


class Sparse(_CurveStudy):
  """Dense, sparse and sparse-with-action-cost versions of each task (paper, appendix "Sparse
  environments"). Cartpole's sparse versions are dm_control's swingup_sparse; walker's threshold
  the reward at 0.5. The paper's dense cartpole also removed swingup's control and velocity
  terms; ours is cartpole:swingup as dm_control defines it."""
  name = "sparse"
  doc = "Dense, sparse and sparse + action cost"
  tasks = ("cartpole:swingup", "walker:walk")
  COST = "environment.action_penalty=0.5"

  def variants(self, task):
    if task.startswith("cartpole:"):
      return [("cartpole dense", "cartpole:swingup", "base", ()),
              ("cartpole sparse", "cartpole:swingup_sparse", "base", ()),
              ("cartpole sparse + cost", "cartpole:swingup_sparse", "cost", (self.COST,))]
    sparse = "environment.sparse_reward=True"
    return [(f"{task} dense", task, "base", ()),
            (f"{task} sparse", task, "sparse", (sparse,)),
            (f"{task} sparse + cost", task, "sparse-cost", (sparse, self.COST))]
