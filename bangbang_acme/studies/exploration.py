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

import numpy as np

from bangbang_acme import runs
from bangbang_acme.environments import pointmass
from bangbang_acme.studies import base
from bangbang_acme.studies.base import HEAD_COLORS, HEAD_LABELS, RunSpec

TASKS = ("pointmass:explore", "pointmass:circles")
BUDGETS = {"pointmass:explore": 30_000, "pointmass:circles": 60_000}
PENALTIES = {"none": ("base", ()),
             "quadratic": ("cost", ("environment.action_penalty=0.5",
                                    "environment.action_penalty_power=2"))}
LAST = 0.25     # circles: where the mass was in the last quarter of training
POINTS = 50     # coverage curve resolution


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
            for seed in options.pick("seeds", (0,) if options.smoke else (0, 1))]

  def analyse(self, options, specs, out_dir):
    plt = base.pyplot()
    tasks = list(dict.fromkeys(s.task for s, _ in specs))
    heads = list(dict.fromkeys(s.head for s, _ in specs))
    edges = np.linspace(-pointmass.ARENA, pointmass.ARENA, pointmass.GRID + 1)
    extent = [edges[0], edges[-1], edges[0], edges[-1]]
    figures, results, rows = {}, {}, []
    for task in tasks:
      figure, axes = plt.subplots(len(PENALTIES), len(heads) + 1,
                                  figsize=(3.0 * (len(heads) + 1), 2.9 * len(PENALTIES)),
                                  squeeze=False)
      for row, (penalty, (variant, _)) in enumerate(PENALTIES.items()):
        curve_ax = axes[row, -1]
        for column, head in enumerate(heads):
          group = [(s, b) for s, b in specs
                   if s.task == task and s.variant == variant and s.head == head]
          merged = [visits_of(base.run_dir(options, s)) for s, _ in group]
          budget = group[0][1]
          steps = np.linspace(0, budget, POINTS + 1)
          curves = np.stack([coverage(m["first"], steps) for m in merged])
          if task == "pointmass:circles":  # where it ends up: the last quarter of training
            trails = [m["trail"][m["trail"][:, 0] >= (1 - LAST) * m["steps"]] for m in merged]
            points = np.concatenate(trails)
            density = np.histogram2d(points[:, 1], points[:, 2], [edges, edges])[0]
            shares = np.mean([circle_shares(t) for t in trails], 0).tolist()
          else:
            density, shares = sum(m["counts"] for m in merged).astype(np.float64), []
          finals = [runs.read_log(base.run_dir(options, s))["return_mean"][-1] for s, _ in group]
          results[f"{task}/{penalty}/{head}"] = {
              "coverage_steps": steps.tolist(), "coverage": curves.tolist(),
              "final_return": finals, "circle_shares": shares,
              "visits": [int(m["counts"].sum()) for m in merged]}
          ax = axes[row, column]
          image = ax.imshow(np.log1p(density).T, origin="lower", extent=extent,
                            cmap="magma")
          if task == "pointmass:circles":
            for cx, cy, r, value in pointmass.CIRCLES:
              ax.add_patch(plt.Circle((cx, cy), r, fill=False, color="cyan", lw=1))
              ax.text(cx, cy, f"{value:g}", color="cyan", fontsize=7, ha="center",
                      va="center")
          ax.set_title(f"cost {penalty}: {HEAD_LABELS.get(head, head)}\ncoverage "
                       f"{curves[:, -1].mean():.2f}", fontsize=9)
          ax.set_xlabel("x position", fontsize=8)
          ax.set_ylabel("y position", fontsize=8)
          ax.tick_params(labelsize=7)
          figure.colorbar(image, ax=ax, fraction=0.046, pad=0.04).set_label(
              "log(1 + visits)", fontsize=7)
          mean, std = curves.mean(0), curves.std(0)
          curve_ax.plot(steps, mean, color=HEAD_COLORS.get(head),
                        label=HEAD_LABELS.get(head, head))
          curve_ax.fill_between(steps, mean - std, mean + std, color=HEAD_COLORS.get(head),
                                alpha=0.2)
          rows.append([task, penalty, HEAD_LABELS.get(head, head), len(group),
                       base.mean_std(curves[:, -1] * 100), base.mean_std(finals)]
                      + ([" / ".join(f"{s:.2f}" for s in shares)] if shares else ["–"]))
        curve_ax.set_title(f"cost {penalty}: coverage", fontsize=9)
        curve_ax.set_xlabel("env steps")
        curve_ax.set_ylabel("share of cells entered")
        curve_ax.set_ylim(0, 1)
        curve_ax.legend(fontsize=7)
      what = ("visits over training (log)" if task == "pointmass:explore" else
              f"where the mass was in the last {LAST:.0%} of training (log); circles: reward "
              "per step")
      figure.suptitle(f"{task}: {what}", fontsize=10)
      figure.tight_layout()
      figures[f"{self.name}-{task.split(':')[1]}"] = figure
    circles = ", ".join(f"({x:g}, {y:g}) r {r:g}: {v:g}" for x, y, r, v in pointmass.CIRCLES)
    table = base.markdown_table(
        ["task", "action cost", "head", "seeds", "coverage at the end (%)",
         "final greedy return", f"share of the last {LAST:.0%} in each circle"], rows)
    base.write_outputs(out_dir, self.name, figures, table, results,
                       base.budget_line(specs, options) +
                       f"Coverage: share of a {pointmass.GRID} x {pointmass.GRID} grid over the "
                       f"arena entered by the training actors. Circles (centre, radius: reward "
                       f"per step): {circles}.\n")
