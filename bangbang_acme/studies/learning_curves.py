"""Studies that compare heads by their learning curves: `heads`, `sparse`, `physics` (and the
base of `algorithms` and `penalties`)."""
from __future__ import annotations

import numpy as np

from bangbang_acme import runs
from bangbang_acme.studies import base, folder, protocol
from bangbang_acme.studies.base import RunSpec

PROTOCOL = protocol.load()


def budget(options, task: str) -> int:
  """The task's budget in the protocol (configs/protocol.toml), unless --num_env_steps or
  --smoke says otherwise."""
  return options.budget(task, PROTOCOL.budget(task))


def seeds(options, task: str) -> tuple:
  return options.pick("seeds", (0,) if options.smoke else PROTOCOL.seeds(task))


def heads(options, task: str, default=base.HEADS) -> tuple:
  return options.pick("heads", PROTOCOL.heads(task, default))


def plot_curve(ax, directories, style: dict, label: str, linestyle: str = "-",
               alpha: float = 0.2, marks: int = 10):
  """One line: the mean return of `directories` over env steps, shaded ± std over seeds."""
  steps, returns = base.curves(directories)
  if not steps.size:
    return
  mean, std = returns.mean(0), returns.std(0)
  ax.plot(steps, mean, color=style["color"], marker=style["marker"], linestyle=linestyle,
          markevery=max(1, len(steps) // marks), markersize=4, label=f"{label} ({len(returns)})")
  ax.fill_between(steps, mean - std, mean + std, color=style["color"], alpha=alpha)


def label_axes(ax, title: str):
  ax.set_title(title)
  ax.set_xlabel("env steps")
  ax.set_ylabel("evaluation return")
  ax.grid(alpha=0.3)


def plot_curves(ax, groups: dict, title: str):
  """groups: head -> run directories; one line per head, shaded ± std over seeds."""
  for head, directories in groups.items():
    style = base.head_style(head)
    plot_curve(ax, directories, style, style["label"])
  label_axes(ax, title)


def summary(directories) -> dict:
  """{"final", "best", "env_steps"}: per run with a log, its final return (final_return), its
  best evaluation and its last evaluation's env steps."""
  logs = [log for log in map(runs.read_log, directories) if log]
  return {"final": [final_return(log) for log in logs],
          "best": [float(np.max(log["return_mean"])) for log in logs],
          "env_steps": [int(log["env_steps"][-1]) for log in logs]}


def final_return(log: dict) -> float:
  """A run's final return: the mean of its last 10 % of evaluations (at least one)."""
  returns = np.asarray(log["return_mean"], np.float64)
  tail = max(1, int(round(0.1 * len(returns))))
  return float(np.mean(returns[-tail:]))


def final_returns(directories) -> list:
  """Each run's final return (mean over its last 10 % of evaluations)."""
  return [final_return(log) for log in map(runs.read_log, directories) if log]


def ordered(specs, options) -> list:
  """The protocol's sweep order: every task's first two seeds of every head, cheapest (smallest
  budget) task first, before any third seed."""
  items = [(s.task, s.head, s.seed, s.variant, (s, b)) for s, b in specs]
  return [item[-1] for item in protocol.sweep_order(
      items, task_cost=lambda task: budget(options, task))]


class _CurveStudy:
  """A grid of panels (one per (task, variant)) with one learning curve per head. Its figure and
  table are drawn from the study folder alone (`draw`), so `--report` redraws them."""
  name = ""
  doc = ""
  tasks = ()
  head_defaults = base.HEADS
  per_run_analysis = False  # drawn from the runs' evaluator logs alone (folder.committed_runs)
  rows_share_y = False  # one y range per row of the figure (its panels compared side by side)

  def default_tasks(self) -> tuple:
    return self.tasks

  def variants(self, task: str) -> list:
    """[(panel label, RunSpec task, variant, overrides)] for one task."""
    return [(task, task, "base", ())]

  def runs(self, options):
    specs = []
    for task in options.pick("tasks", self.default_tasks()):
      for _, run_task, variant, overrides in self.variants(task):
        for head in self.study_heads(options, task):
          for seed in self.study_seeds(options, task):
            specs.append((RunSpec(run_task, head, seed, variant, tuple(overrides)),
                          budget(options, run_task)))
    return ordered(specs, options)

  def study_heads(self, options, task) -> tuple:
    return heads(options, task, self.head_defaults)

  def study_seeds(self, options, task) -> tuple:
    return seeds(options, task)

  def analyse(self, options, specs, out_dir):
    folder.export(options, specs, out_dir)
    self.draw(out_dir)

  def panels(self, specs) -> list:
    """[(label, {head: [data directories]})] in the order of the tasks and variants."""
    tasks = list(dict.fromkeys(self.panel_task(spec) for spec, _ in specs))
    panels = []
    for task in tasks:
      for label, run_task, variant, _ in self.variants(task):
        groups = {}
        for spec, _ in specs:
          if spec.task == run_task and spec.variant == variant:
            groups.setdefault(spec.head, []).append(spec)
        if groups:
          panels.append((label, groups))
    return panels

  def panel_task(self, spec) -> str:
    """The --tasks entry a run belongs to (a variant may train another task, e.g. sparse)."""
    for task in self.default_tasks() + (spec.task,):
      if any(v[1] == spec.task and v[2] == spec.variant for v in self.variants(task)):
        return task
    return spec.task

  def draw(self, out_dir):
    """The figure, table.md and results.json from `out_dir` (its manifest and run data)."""
    specs, manifest = folder.read_manifest(out_dir)
    plt = base.pyplot()
    grid = self.grid(self.panels(specs))
    columns = max(len(row) for row in grid)
    figure, axes = plt.subplots(len(grid), columns, figsize=(4.6 * columns, 3.6 * len(grid)),
                                squeeze=False)
    placed = [(axes[r][c], panel) for r, row in enumerate(grid) for c, panel in enumerate(row)]
    rows, results = [], {}
    for ax, (label, groups) in placed:
      directories = {h: [folder.data_dir(out_dir, s) for s in group] for h, group in groups.items()}
      plot_curves(ax, directories, label)
      # Below the panel, never over a curve (each panel counts its own seeds).
      ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=3,
                frameon=False)
      for head, dirs in directories.items():
        entry = summary(dirs)
        final, best, steps = entry["final"], entry["best"], entry["env_steps"]
        results[f"{label}/{head}"] = {**entry, "seeds": [s.seed for s in groups[head]]}
        rows.append([label, base.head_style(head)["label"], len(final), base.mean_std(final),
                     base.mean_std(best), f"{min(steps, default=0):,}"])
    for row_axes, row in zip(axes, grid):
      if self.rows_share_y:
        lows, highs = zip(*(ax.get_ylim() for ax in row_axes[:len(row)]))
        for ax in row_axes[:len(row)]:
          ax.set_ylim(min(lows), max(highs))
      for ax in row_axes[len(row):]:
        ax.axis("off")
    figure.suptitle(self.doc + (" (SMOKE)" if manifest.get("smoke") else ""))
    figure.tight_layout()
    folder.stamp_smoke(figure, manifest)
    table = base.markdown_table(
        ["panel", "head", "seeds", "final return (last 10 % of evaluations)",
         "best evaluation", "env steps (fewest)"], rows) + self.notes(results)
    base.write_outputs(out_dir, self.name, {self.name: figure}, table, results,
                       folder.manifest_line(manifest) + self.preamble(specs))

  def grid(self, panels) -> list:
    """The figure's rows of panels: three to a row, in order."""
    return [panels[i:i + 3] for i in range(0, len(panels), 3)]

  def preamble(self, specs) -> str:
    return ""

  def notes(self, results: dict) -> str:
    """Markdown after the table (e.g. the budget check against published levels)."""
    return ""

  def report(self, out_dir):
    self.draw(out_dir)


class Heads(_CurveStudy):
  name = "heads"
  doc = "MPO per policy head: evaluation return (greedy), mean ± std over seeds"

  def default_tasks(self):
    """The protocol's machine-scale tasks; cluster-scale ones (humanoid, dog) when named."""
    return PROTOCOL.machine_tasks()

  def notes(self, results: dict) -> str:
    """The protocol's budget check: our Gaussian's final return against 80 % of a published
    level at the same env steps (configs/protocol.toml, `reference`)."""
    rows = []
    for task, plan in PROTOCOL.tasks.items():
      entry = results.get(f"{task}/gaussian")
      if entry is None:
        continue
      reference = plan.reference
      final = entry["final"]
      complete = min(entry["env_steps"], default=0) >= plan.num_env_steps
      if reference is None:
        rows.append([task, f"{plan.num_env_steps:,}", "none found", "–",
                     base.mean_std(final), "–"])
        continue
      target = 0.8 * reference["level"]
      verdict = ("yes" if np.mean(final) >= target else "no") if complete else "not yet"
      rows.append([task, f"{plan.num_env_steps:,}", f"{reference['level']} "
                   f"({reference['source']})", f"{target:.0f}",
                   f"{base.mean_std(final)} ({len(final)} seed{'s' if len(final) != 1 else ''})", verdict])
    if not rows:
      return ""
    return ("\nBudget check: is each budget long enough for our Gaussian to reach 80 % of a "
            "published level at that many env steps?\n\n" + base.markdown_table(
                ["task", "budget", "published level", "80 %", "our Gaussian (final)",
                 "long enough"], rows))


class Sparse(_CurveStudy):
  """Dense, sparse and sparse-with-action-cost versions of each task (paper, appendix "Sparse
  environments"), Gaussian and bang-bang. Cartpole's sparse versions are dm_control's
  swingup_sparse, its dense one the paper's: swing-up without the action and velocity terms of
  its reward (cartpole:swingup_dense). Walker's and quadruped's sparse versions threshold the
  reward at 0.5 and rescale it to [0, 1]. The action cost is the quadratic 0.5 Σa²/|A|."""
  name = "sparse"
  doc = "Dense, sparse and sparse + action cost"
  tasks = ("cartpole:swingup", "walker:walk")
  head_defaults = ("gaussian", "bang_bang")
  COST = "environment.action_penalty=0.5"

  def study_heads(self, options, task):
    return options.pick("heads", self.head_defaults)

  def study_seeds(self, options, task):
    return options.pick("seeds", (0,) if options.smoke else protocol.DEFAULT_SEEDS)

  def variants(self, task):
    if task.startswith("cartpole:"):
      return [("cartpole dense", "cartpole:swingup_dense", "base", ()),
              ("cartpole sparse", "cartpole:swingup_sparse", "base", ()),
              ("cartpole sparse + cost", "cartpole:swingup_sparse", "cost", (self.COST,))]
    sparse = "environment.sparse_reward=True"
    return [(f"{task} dense", task, "base", ()),
            (f"{task} sparse", task, "sparse", (sparse,)),
            (f"{task} sparse + cost", task, "sparse-cost", (sparse, self.COST))]


class Physics(_CurveStudy):
  """The paper's robustness experiment: training under each perturbed model (a mass, a limb
  length, damping, friction: environments/perturbations.py) beside the nominal model, one
  panel per task and model, Gaussian and bang-bang. The nominal runs are the `heads` study's."""
  name = "physics"
  doc = "Training under perturbed physics (return on the perturbed model)"
  tasks = ("cartpole:swingup", "walker:walk", "quadruped:run")
  head_defaults = ("gaussian", "bang_bang")
  rows_share_y = True

  def study_heads(self, options, task):
    return options.pick("heads", self.head_defaults)

  def study_seeds(self, options, task):
    return options.pick("seeds", (0,) if options.smoke else protocol.DEFAULT_SEEDS)

  def grid(self, panels):
    """A row per task: its nominal model, then each perturbed one."""
    rows = {}
    for panel in panels:
      first_run = next(iter(panel[1].values()))[0]
      rows.setdefault(self.panel_task(first_run), []).append(panel)
    return list(rows.values())

  def variants(self, task):
    from bangbang_acme.environments import perturbations
    found = [(f"{task} nominal", task, "base", ())]
    for setting in perturbations.settings(task.split(":")[0]):
      found.append((f"{task} {setting}", task, f"phys-{setting}",
                    (f"environment.physics={setting}",)))
    return found

