"""`pointmass`: passive exploration of a point mass controlled in x-y (paper: figure "Pointmass
exploration tasks"), on this project's tasks of `environments/pointmass.py`:

- `pointmass:explore`: no reward, a reset to the centre every episode;
- `pointmass:circles`: sparse rewards in circles, no resets.

Each with no action cost and with the paper's quadratic cost (r - 0.5 Σa²/|A|). The training
actors' visits are what is measured: the share of a 20 x 20 grid of the arena entered so far
(coverage, against env steps) and where the mass was (heat maps). With several actors, actor
k's i-th step counts as env step i x (number of actors): their steps interleave.
"""
from __future__ import annotations

import os

import numpy as np

from bangbang_acme import runs
from bangbang_acme.environments import pointmass
from bangbang_acme.studies import base, folder, learning_curves
from bangbang_acme.studies.base import RunSpec

TASKS = ("pointmass:explore", "pointmass:circles")
BUDGETS = {"pointmass:explore": 30_000, "pointmass:circles": 60_000}
PENALTIES = {"none": ("base", ()),
             "quadratic": ("cost", ("environment.action_penalty=0.5",
                                    "environment.action_penalty_power=2"))}
LAST = 0.25     # circles: where the mass was in the last quarter of training
POINTS = 50     # coverage curve resolution
VISITS_FILE = "visits.json"  # per run in the study folder: what the figure is drawn from


def visits_of(directory: str) -> dict:
  """Actors' visits of one run merged, on the env-step axis: first entry of each cell
  (inf = never), counts, and the trail [step, x, y] (steps in env steps)."""
  config = runs.read_config(directory)
  found = pointmass.read_visits(directory)
  if not found:
    raise ValueError(f"{directory} has no visits/: it was trained before runs recorded visits. "
                     "Delete that run directory and run the study again to retrain it.")
  scale = len(found) / config.environment.action_repeat  # control steps -> env steps
  first = np.min([np.where(v.first >= 0, v.first * scale, np.inf) for v in found.values()], 0)
  trail = np.concatenate([np.asarray(v.trail, np.float64).reshape(-1, 3) * [scale, 1, 1]
                          for v in found.values()])
  return {"first": first, "counts": sum(v.counts for v in found.values()), "trail": trail,
          "steps": max(v.steps for v in found.values()) * scale}


def coverage(first: np.ndarray, steps) -> np.ndarray:
  """Share of cells entered at or before each of `steps`: in [0, 1], non-decreasing."""
  times = np.sort(first[np.isfinite(first)])
  return np.searchsorted(times, np.asarray(steps, np.float64), side="right") / first.size


def circle_shares(trail: np.ndarray) -> list:
  """Share of trail points inside each of `pointmass.CIRCLES`."""
  if not len(trail):
    return [0.0] * len(pointmass.CIRCLES)
  x, y = trail[:, 1], trail[:, 2]
  return [float(np.mean((x - cx) ** 2 + (y - cy) ** 2 <= r * r))
          for cx, cy, r, _ in pointmass.CIRCLES]


class Pointmass:
  name = "pointmass"
  doc = "Point-mass exploration: coverage without reward, sparse circles without resets"

  def runs(self, options):
    tasks = options.pick("tasks", TASKS)
    unknown = sorted(set(tasks) - set(TASKS))
    if unknown:
      raise ValueError(f"the pointmass study runs on {', '.join(TASKS)}; not {unknown}")
    # Without reward an evaluation measures nothing but the action cost: one episode will do.
    quiet = {"pointmass:explore": ("eval_episodes=1",), "pointmass:circles": ()}
    return [(RunSpec(task, head, seed, variant, overrides + quiet[task]),
             options.budget(task, BUDGETS[task]))
            for task in tasks
            for variant, overrides in PENALTIES.values()
            for head in options.pick("heads", base.HEADS)
            for seed in options.pick("seeds", (0,) if options.smoke else (0, 1, 2))]

  def analyse(self, options, specs, out_dir):
    """Each run's visits, reduced to the grids the figure needs, into the study folder
    (`visits.json` per run: first entry and counts per cell, and for circles the density and
    circle shares of the last `LAST` of training); `--report` redraws from them alone."""
    import json
    from bangbang_acme.run_dir import atomic_write
    edges = np.linspace(-pointmass.ARENA, pointmass.ARENA, pointmass.GRID + 1)

    def collect(spec, run_directory, data_directory):
      merged = visits_of(run_directory)
      entry = {"steps": float(merged["steps"]),
               "first": np.where(np.isfinite(merged["first"]), merged["first"], -1).tolist(),
               "counts": merged["counts"].astype(int).tolist()}
      if spec.task == "pointmass:circles":  # where it ends up: the last quarter of training
        trail = merged["trail"]
        late = trail[trail[:, 0] >= (1 - LAST) * merged["steps"]]
        entry["late_density"] = np.histogram2d(late[:, 1], late[:, 2], [edges, edges])[
            0].astype(int).tolist()
        entry["circle_shares"] = circle_shares(late)
      atomic_write(os.path.join(data_directory, VISITS_FILE), json.dumps(entry))

    folder.export(options, specs, out_dir, collect=collect)
    self.draw(out_dir)

  def report(self, out_dir):
    self.draw(out_dir)

  def draw(self, out_dir):
    specs, manifest = folder.read_manifest(out_dir)
    visits = {}
    for spec, _ in specs:
      entry = folder.read_run_data(out_dir, spec, VISITS_FILE)
      first = np.asarray(entry["first"], np.float64)
      visits[spec.key] = {**entry, "first": np.where(first < 0, np.inf, first)}
    plt = base.pyplot()
    tasks = list(dict.fromkeys(s.task for s, _ in specs))
    heads = list(dict.fromkeys(s.head for s, _ in specs))
    extent = [-pointmass.ARENA, pointmass.ARENA, -pointmass.ARENA, pointmass.ARENA]
    figures, results, rows = {}, {}, []
    for task in tasks:
      circles = task == "pointmass:circles"
      penalties = [(p, v) for p, (v, _) in PENALTIES.items()
                   if any(s.task == task and s.variant == v for s, _ in specs)]
      extra = 2 if circles else 1  # coverage, and for circles the return
      figure, axes = plt.subplots(len(penalties), len(heads) + extra,
                                  figsize=(3.0 * (len(heads) + extra), 2.9 * len(penalties)),
                                  squeeze=False)
      for row, (penalty, variant) in enumerate(penalties):
        coverage_ax = axes[row, len(heads)]
        returns = {}
        for column, head in enumerate(heads):
          group = [(s, b) for s, b in specs
                   if s.task == task and s.variant == variant and s.head == head]
          if not group:
            axes[row, column].axis("off")
            continue
          merged = [visits[s.key] for s, _ in group]
          steps = np.linspace(0, group[0][1], POINTS + 1)
          curves = np.stack([coverage(m["first"], steps) for m in merged])
          if circles:
            density = sum(np.asarray(m["late_density"], np.float64) for m in merged)
            shares = np.mean([m["circle_shares"] for m in merged], 0).tolist()
          else:
            density, shares = sum(np.asarray(m["counts"], np.float64) for m in merged), []
          directories = [folder.data_dir(out_dir, s) for s, _ in group]
          returns[head] = directories
          finals = learning_curves.final_returns(directories)
          results[f"{task}/{penalty}/{head}"] = {
              "seeds": [s.seed for s, _ in group], "coverage_steps": steps.tolist(),
              "coverage": curves.tolist(), "final_return": finals, "circle_shares": shares,
              "visits": [int(np.sum(m["counts"])) for m in merged]}
          ax = axes[row, column]
          image = ax.imshow(np.log1p(density).T, origin="lower", extent=extent, cmap="magma")
          if circles:
            for cx, cy, r, value in pointmass.CIRCLES:
              ax.add_patch(plt.Circle((cx, cy), r, fill=False, color="cyan", lw=1))
              ax.text(cx, cy, f"{value:g}", color="cyan", fontsize=7, ha="center",
                      va="center")
          style = base.head_style(head)
          ax.set_title(f"cost {penalty}: {style['label']} ({len(group)})\ncoverage "
                       f"{curves[:, -1].mean():.2f}", fontsize=9)
          ax.set_xlabel("x position", fontsize=8)
          ax.set_ylabel("y position", fontsize=8)
          ax.tick_params(labelsize=7)
          figure.colorbar(image, ax=ax, fraction=0.046, pad=0.04).set_label(
              "log(1 + visits)", fontsize=7)
          mean, std = curves.mean(0), curves.std(0)
          coverage_ax.plot(steps, mean, color=style["color"], marker=style["marker"],
                           markevery=POINTS // 5, label=style["label"])
          coverage_ax.fill_between(steps, mean - std, mean + std, color=style["color"],
                                   alpha=0.2)
          rows.append([task, penalty, style["label"], len(group),
                       base.mean_std(curves[:, -1] * 100), base.mean_std(finals)]
                      + ([" / ".join(f"{s:.2f}" for s in shares)] if shares else ["–"]))
        coverage_ax.set_title(f"cost {penalty}: coverage", fontsize=9)
        coverage_ax.set_xlabel("env steps")
        coverage_ax.set_ylabel("share of cells entered")
        coverage_ax.set_ylim(0, 1)
        coverage_ax.grid(alpha=0.3)
        if circles:
          learning_curves.plot_curves(axes[row, -1], returns, f"cost {penalty}: learning")
          axes[row, -1].title.set_fontsize(9)
      what = ("visits over training (log)" if not circles else
              f"where the mass was in the last {LAST:.0%} of training (log); circles: reward "
              "per step")
      figure.suptitle(f"{task}: {what}" + (" (SMOKE)" if manifest.get("smoke") else ""),
                      fontsize=10)
      # One legend, below the panels, never over a curve.
      handles, labels = axes[0, len(heads)].get_legend_handles_labels()
      figure.legend(handles, labels, loc="lower center", ncol=max(1, len(labels)), fontsize=8,
                    frameon=False)
      figure.tight_layout(rect=(0, 0.05, 1, 1))
      folder.stamp_smoke(figure, manifest)
      figures[f"{self.name}-{task.split(':')[1]}"] = figure
    circles_line = ", ".join(f"({x:g}, {y:g}) r {r:g}: {v:g}" for x, y, r, v in pointmass.CIRCLES)
    table = base.markdown_table(
        ["task", "action cost", "head", "seeds", "coverage at the end (%)",
         "final greedy return (last 10 % of evaluations)",
         f"share of the last {LAST:.0%} in each circle"], rows)
    base.write_outputs(out_dir, self.name, figures, table, results,
                       folder.manifest_line(manifest) +
                       f"Coverage: share of a {pointmass.GRID} x {pointmass.GRID} grid over the "
                       f"arena entered by the training actors. Circles (centre, radius: reward "
                       f"per step): {circles_line}. Heat maps pool the seeds of a cell.\n")
