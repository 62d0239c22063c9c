"""Studies of what trained policies do: `histograms` (action distributions) and `disturbances`
(transfer to the paper's disturbances). Both analyse the runs of `heads`."""
from __future__ import annotations

import numpy as np

from bangbang_acme import runs
from bangbang_acme.environments import PAPER_ACTION_REPEAT, PAPER_DISTURBANCES
from bangbang_acme.studies import base, learning_curves
from bangbang_acme.studies.base import HEAD_COLORS, HEAD_LABELS, RunSpec

BINS = 11                  # per action dimension over [-1, 1] (the paper's figure)
HISTOGRAM_STEPS = 1000     # greedy steps aggregated per run
SATURATED = 0.9


def saturation(actions) -> float:
  """Fraction of action components with |a| > 0.9 (after the environment's clipping)."""
  a = np.clip(np.asarray(actions, np.float64), -1.0, 1.0)
  return float(np.mean(np.abs(a) > SATURATED)) if a.size else float("nan")


def histogram(actions) -> np.ndarray:
  """Counts of clipped action components in `BINS` equal bins over [-1, 1]."""
  a = np.clip(np.asarray(actions, np.float64).reshape(-1), -1.0, 1.0)
  return np.histogram(a, bins=BINS, range=(-1.0, 1.0))[0]


def greedy_actions(run, steps: int) -> np.ndarray:
  """[steps, |A|] actions of the greedy policy over as many episodes as it takes."""
  environment, actor = run.make_environment(), runs.policy(run)
  chunks, total = [], 0
  while total < steps:
    trajectory, = runs.rollout(environment, actor, 1)
    chunks.append(trajectory.actions)
    total += len(trajectory.actions)
  return np.concatenate(chunks)[:steps]


class _OnHeadRuns:
  """Analyses the `heads` study's runs (same keys, so they are shared)."""
  tasks = ("cartpole:swingup", "walker:walk")

  def runs(self, options):
    return [(RunSpec(task, head, seed), learning_curves.budget(options, task))
            for task in options.pick("tasks", self.tasks)
            for head in options.pick("heads", base.HEADS)
            for seed in options.pick("seeds", (0,) if options.smoke else (0, 1))]


class Histograms(_OnHeadRuns):
  name = "histograms"
  doc = "Distribution of greedy actions"

  def analyse(self, options, specs, out_dir):
    plt = base.pyplot()
    steps = HISTOGRAM_STEPS
    tasks = list(dict.fromkeys(s.task for s, _ in specs))
    heads = list(dict.fromkeys(s.head for s, _ in specs))
    figure, axes = plt.subplots(len(tasks), len(heads), figsize=(3.4 * len(heads),
                                                                 2.6 * len(tasks)), squeeze=False)
    centres = np.linspace(-1, 1, 2 * BINS + 1)[1::2]
    rows, results = [], {}
    for i, task in enumerate(tasks):
      for j, head in enumerate(heads):
        counts, fractions = np.zeros(BINS, np.int64), []
        for spec, _ in specs:
          if spec.task == task and spec.head == head:
            actions = greedy_actions(runs.load_run(base.run_dir(options, spec)), steps)
            counts += histogram(actions)
            fractions.append(saturation(actions))
            results[spec.key] = {"counts": histogram(actions).tolist(),
                                 "saturated": saturation(actions), "steps": len(actions),
                                 "action_dims": int(actions.shape[1])}
        ax = axes[i, j]
        ax.bar(centres, counts / max(counts.sum(), 1), width=2 / BINS * 0.9,
               color=HEAD_COLORS.get(head))
        ax.set_title(f"{task}\n{HEAD_LABELS.get(head, head)}: |a|>0.9 "
                     f"{np.mean(fractions):.2f}", fontsize=9)
        ax.set_xlabel("action")
        ax.set_ylabel("fraction of steps")
        ax.set_xlim(-1.1, 1.1)
        rows.append([task, HEAD_LABELS.get(head, head), len(fractions),
                     f"{np.mean(fractions):.2f} ± {np.std(fractions):.2f}",
                     " ".join(str(int(c)) for c in counts)])
    figure.suptitle(f"Greedy actions, {steps} steps per run, {BINS} bins per dimension, "
                    "seeds pooled")
    figure.tight_layout()
    table = base.markdown_table(["task", "head", "seeds", "share \\|a\\| > 0.9",
                                 f"counts ({BINS} bins over [-1, 1], seeds and dims pooled)"],
                                rows)
    base.write_outputs(out_dir, self.name, {self.name: figure}, table, results,
                       base.budget_line(specs, options))


def conditions(task: str) -> dict:
  """The paper's disturbances (table "Disturbances") as environment options, plus 'none'."""
  found = {"none": {}}
  domain = task.split(":")[0]
  if domain in PAPER_ACTION_REPEAT:
    found["control frequency"] = {"action_repeat": PAPER_ACTION_REPEAT[domain]}
  found.update(PAPER_DISTURBANCES)
  return found


def physics_conditions(task: str) -> dict:
  """Nominal physics and each perturbed model of the task's domain."""
  from bangbang_acme.environments import perturbations
  return {"none": {}, **{s: {"physics": s} for s in perturbations.settings(task.split(":")[0])}}


class Disturbances(_OnHeadRuns):
  name = "disturbances"
  doc = "Transfer to disturbances: return relative to undisturbed"
  ylabel = "return / undisturbed return"
  conditions = staticmethod(conditions)

  def analyse(self, options, specs, out_dir):
    plt = base.pyplot()
    episodes = options.episodes or (1 if options.smoke else 5)
    results, rows = {}, []
    tasks = list(dict.fromkeys(s.task for s, _ in specs))
    heads = list(dict.fromkeys(s.head for s, _ in specs))
    figure, axes = plt.subplots(1, len(tasks), figsize=(6.5 * len(tasks), 3.6), squeeze=False)
    for ax, task in zip(axes.flat, tasks):
      names = list(self.conditions(task))
      width = 0.8 / len(heads)
      for j, head in enumerate(heads):
        relative = {name: [] for name in names}
        for spec, _ in specs:
          if spec.task != task or spec.head != head:
            continue
          run = runs.load_run(base.run_dir(options, spec))
          returns = {}
          for name, changes in self.conditions(task).items():
            # The same seeds for every condition: 'none' repeats the baseline exactly.
            environment = run.make_environment(**changes)
            returns[name] = [t.episode_return for t in
                             runs.rollout(environment, runs.policy(run), episodes)]
          baseline = float(np.mean(returns["none"]))
          results[spec.key] = {"returns": returns, "baseline": baseline}
          for name in names:
            relative[name].append(float(np.mean(returns[name])) / baseline if baseline else
                                  float("nan"))
        means = [np.mean(relative[n]) if relative[n] else np.nan for n in names]
        stds = [np.std(relative[n]) if relative[n] else np.nan for n in names]
        ax.bar(np.arange(len(names)) + (j - (len(heads) - 1) / 2) * width, means, width,
               yerr=stds, color=HEAD_COLORS.get(head), label=HEAD_LABELS.get(head, head))
        cells = {n: f"{m:.2f} ± {s:.2f}" for n, m, s in zip(names, means, stds)}
        rows.append((task, HEAD_LABELS.get(head, head), cells))
        results[f"{task}/{head}/relative"] = relative
      ax.set_xticks(np.arange(len(names)))
      ax.set_xticklabels(names, rotation=20, fontsize=8)
      ax.set_ylabel(self.ylabel)
      ax.set_title(task)
      ax.axhline(1.0, color="k", lw=0.6)
      ax.grid(alpha=0.3, axis="y")
    axes.flat[-1].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # off the bars
    figure.suptitle(f"{self.doc} ({episodes} greedy episodes per seed and condition)")
    figure.tight_layout()
    columns = list(dict.fromkeys(n for task in tasks for n in self.conditions(task)))
    table = base.markdown_table(["task", "head"] + columns, [
        [task, head] + [cells.get(n, "–") for n in columns] for task, head, cells in rows])
    base.write_outputs(out_dir, self.name, {self.name: figure}, table, results,
                       base.budget_line(specs, options) +
                       f"{episodes} greedy episodes per seed and condition; the same "
                       "environment seeds for every condition.\n")


class Physics(Disturbances):
  """Transfer of the nominally trained policies to perturbed physics (masses, a limb length,
  damping, friction: environments/perturbations.py)."""
  name = "physics"
  doc = "Transfer to perturbed physics: return relative to nominal"
  ylabel = "return / nominal return"
  conditions = staticmethod(physics_conditions)
