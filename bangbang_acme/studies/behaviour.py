"""Studies of what trained policies do: `histograms` (action distributions) and `disturbances`
(transfer to the paper's disturbances). Both analyse the runs of `heads`."""
from __future__ import annotations

import os

import numpy as np

from bangbang_acme import runs
from bangbang_acme.environments import PAPER_ACTION_REPEAT, PAPER_DISTURBANCES
from bangbang_acme.studies import base, folder, learning_curves
from bangbang_acme.studies.base import RunSpec

BINS = 11                  # per action dimension over [-1, 1] (the paper's figure)
HISTOGRAM_STEPS = 1000     # greedy steps aggregated per run
SATURATED = 0.9            # "at a bound": |a| >= 0.9, within 0.1 of it
# The paper's claim (its action-distribution figure): a trained Gaussian's greedy actions sit at
# the bounds on these domains. It holds here for a task when at least this share of the
# Gaussian's action components lies within 0.1 of a bound, pooled over seeds.
CLAIM_DOMAINS = ("finger", "walker", "quadruped")
CLAIM_SHARE = 0.5
TRAJECTORIES = 20  # per transfer estimate: the paper's 4 seeds x 5 episodes


def saturation(actions) -> float:
  """Fraction of action components within 0.1 of a bound (|a| >= 0.9, after clipping)."""
  a = np.clip(np.asarray(actions, np.float64), -1.0, 1.0)
  return float(np.mean(np.abs(a) >= SATURATED)) if a.size else float("nan")


def histogram(actions) -> np.ndarray:
  """Counts of clipped action components in `BINS` equal bins over [-1, 1]."""
  a = np.clip(np.asarray(actions, np.float64).reshape(-1), -1.0, 1.0)
  return np.histogram(a, bins=BINS, range=(-1.0, 1.0))[0]


def greedy_actions(run, steps: int) -> np.ndarray:
  """[steps, |A|] actions of the greedy policy over as many episodes as it takes."""
  return policy_actions(run, steps)[0]


def policy_actions(run, steps: int, greedy: bool = True, seed: int = 0):
  """([steps, |A|] actions of the policy, as chosen, and the returns of the episodes they took)."""
  environment, actor = run.make_environment(), runs.policy(run, greedy=greedy, seed=seed)
  chunks, returns, total = [], [], 0
  while total < steps:
    trajectory, = runs.rollout(environment, actor, 1)
    chunks.append(trajectory.actions)
    returns.append(trajectory.episode_return)
    total += len(trajectory.actions)
  return np.concatenate(chunks)[:steps], returns


class _OnHeadRuns:
  """Analyses the `heads` study's runs (same keys, so they are shared)."""
  tasks = ("cartpole:swingup", "walker:walk")

  def default_tasks(self):
    return self.tasks

  def runs(self, options):
    specs = [(RunSpec(task, head, seed), learning_curves.budget(options, task))
             for task in options.pick("tasks", self.default_tasks())
             for head in learning_curves.heads(options, task)
             for seed in learning_curves.seeds(options, task)]
    return learning_curves.ordered(specs, options)


class Histograms(_OnHeadRuns):
  """11 bins per action dimension over 1000 greedy steps of each run's final policy; per run
  `histogram.json` in the study folder, so `--report` redraws without the checkpoints."""
  name = "histograms"
  doc = "Distribution of greedy actions"

  def default_tasks(self):
    return learning_curves.PROTOCOL.machine_tasks()

  def analyse(self, options, specs, out_dir):
    folder.export(options, specs, out_dir, collect=self.collect)
    self.draw(out_dir)

  def collect(self, spec, run_directory, data_directory):
    import json
    from bangbang_acme.run_dir import atomic_write
    actions = greedy_actions(runs.load_run(run_directory), HISTOGRAM_STEPS)
    per_dim = [histogram(actions[:, d]).tolist() for d in range(actions.shape[1])]
    atomic_write(os.path.join(data_directory, "histogram.json"), json.dumps({
        "counts": histogram(actions).tolist(), "counts_per_dimension": per_dim,
        "saturated": saturation(actions), "steps": len(actions),
        "action_dims": int(actions.shape[1])}))

  def report(self, out_dir):
    self.draw(out_dir)

  def draw(self, out_dir):
    specs, manifest = folder.read_manifest(out_dir)
    plt = base.pyplot()
    tasks = list(dict.fromkeys(s.task for s, _ in specs))
    heads = list(dict.fromkeys(s.head for s, _ in specs))
    figure, axes = plt.subplots(len(tasks), len(heads), figsize=(3.4 * len(heads),
                                                                 2.6 * len(tasks)), squeeze=False)
    centres = np.linspace(-1, 1, 2 * BINS + 1)[1::2]
    rows, results = [], {}
    for i, task in enumerate(tasks):
      for j, head in enumerate(heads):
        counts, fractions, seeds = np.zeros(BINS, np.int64), [], []
        for spec, _ in specs:
          if spec.task == task and spec.head == head:
            entry = folder.read_run_data(out_dir, spec, "histogram.json")
            counts += np.asarray(entry["counts"], np.int64)
            fractions.append(entry["saturated"])
            seeds.append(spec.seed)
            results[spec.key] = entry
        ax = axes[i, j]
        if not fractions:
          ax.axis("off")
          continue
        style = base.head_style(head)
        ax.bar(centres, counts / max(counts.sum(), 1), width=2 / BINS * 0.9,
               color=style["color"])
        ax.set_title(f"{task}\n{style['label']}: |a|≥0.9 {np.mean(fractions):.2f} "
                     f"({len(seeds)} seed{'s' if len(seeds) != 1 else ''})", fontsize=9)
        ax.set_xlabel("action")
        ax.set_ylabel("fraction of steps")
        ax.set_xlim(-1.1, 1.1)
        ax.set_ylim(0, 1)
        claim = "–"
        if head == "gaussian":
          at_bounds = float(np.mean(fractions)) >= CLAIM_SHARE
          paper = ("yes" if task.split(":")[0] in CLAIM_DOMAINS else
                   "no" if task == "cartpole:swingup" else None)
          claim = ("yes" if at_bounds else "no") + (f" (paper: {paper})" if paper else "")
        rows.append([task, style["label"], len(fractions),
                     ratio(fractions), claim,
                     " ".join(str(int(c)) for c in counts)])
    figure.suptitle(f"Greedy actions, {HISTOGRAM_STEPS} steps per run, {BINS} bins per "
                    "dimension, seeds and dimensions pooled"
                    + (" (SMOKE)" if manifest.get("smoke") else ""))
    figure.tight_layout()
    folder.stamp_smoke(figure, manifest)
    table = base.markdown_table(
        ["task", "head", "seeds", "share within 0.1 of a bound", "at the bounds?",
         f"counts ({BINS} bins over [-1, 1], seeds and dims pooled)"], rows)
    preamble = (f"'At the bounds?' (Gaussian rows): at least {CLAIM_SHARE:.0%} of its greedy "
                "action components within 0.1 of a bound; the paper finds this on finger, "
                "walker and quadruped and not on cartpole:swingup.\n")
    base.write_outputs(out_dir, self.name, {self.name: figure}, table, results,
                       folder.manifest_line(manifest) + preamble)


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


def ratio(values) -> str:
  """'mean ± std' of ratios over seeds at 2 decimals; one seed is its value alone."""
  if not len(values):
    return "–"
  return f"{values[0]:.2f}" if len(values) == 1 else f"{np.mean(values):.2f} ± {np.std(values):.2f}"


def transfer_episodes(options, specs, task: str) -> int:
  """Greedy episodes per run and condition: `TRAJECTORIES` per estimate over the task's seeds
  (rounded up: 7 each for 3 seeds), unless --episodes (or --smoke: 1) says otherwise."""
  if options.episodes:
    return options.episodes
  if options.smoke:
    return 1
  seeds = {spec.seed for spec, _ in specs if spec.task == task}
  return -(-TRAJECTORIES // max(1, len(seeds)))


class Disturbances(_OnHeadRuns):
  """Transfer of each run's final greedy policy to the paper's disturbances (its table
  "Disturbances", per domain), `TRAJECTORIES` episodes per estimate; per run `transfer.json`
  in the study folder, so `--report` redraws."""
  name = "disturbances"
  doc = "Transfer to disturbances: return relative to undisturbed"
  ylabel = "return / undisturbed return"
  conditions = staticmethod(conditions)
  DATA = "transfer.json"

  def analyse(self, options, specs, out_dir):
    episodes = {task: transfer_episodes(options, specs, task)
                for task in {spec.task for spec, _ in specs}}
    folder.export(options, specs, out_dir, collect=lambda spec, source, target: self.collect(
        spec, source, target, episodes[spec.task]))
    self.draw(out_dir)

  def collect(self, spec, run_directory, data_directory, episodes: int):
    import json
    from bangbang_acme.run_dir import atomic_write
    path = os.path.join(data_directory, self.DATA)
    source, current = folder.analysed(path, run_directory, episodes=episodes)
    if current:
      return
    run = runs.load_run(run_directory)
    # The same seeds for every condition: 'none' repeats the baseline exactly.
    returns = {name: [float(t.episode_return) for t in runs.rollout(
        run.make_environment(**changes), runs.policy(run), episodes)]
        for name, changes in self.conditions(spec.task).items()}
    atomic_write(path, json.dumps({"episodes": episodes, "returns": returns, "source": source}))

  def report(self, out_dir):
    self.draw(out_dir)

  def draw(self, out_dir):
    specs, manifest = folder.read_manifest(out_dir)
    plt = base.pyplot()
    results, rows, episodes = {}, [], set()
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
          entry = folder.read_run_data(out_dir, spec, self.DATA)
          returns, baseline = entry["returns"], float(np.mean(entry["returns"]["none"]))
          episodes.add(entry["episodes"])
          results[spec.key] = {"returns": returns, "baseline": baseline}
          for name in names:
            relative[name].append(float(np.mean(returns[name])) / baseline if baseline else
                                  float("nan"))
        if not any(relative.values()):
          continue
        style = base.head_style(head)
        means = [np.mean(relative[n]) if relative[n] else np.nan for n in names]
        stds = [np.std(relative[n]) if relative[n] else np.nan for n in names]
        ax.bar(np.arange(len(names)) + (j - (len(heads) - 1) / 2) * width, means, width,
               yerr=stds, color=style["color"], label=style["label"])
        cells = {n: ratio(relative[n]) for n in names}
        rows.append((task, style["label"], len(relative["none"]), cells))
        results[f"{task}/{head}/relative"] = relative
      ax.set_xticks(np.arange(len(names)))
      ax.set_xticklabels(names, rotation=20, fontsize=8)
      ax.set_ylabel(self.ylabel)
      ax.set_title(task)
      ax.axhline(1.0, color="k", lw=0.6)
      ax.grid(alpha=0.3, axis="y")
    axes.flat[-1].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # off the bars
    per_seed = ", ".join(map(str, sorted(episodes)))
    figure.suptitle(f"{self.doc} ({per_seed} greedy episodes per seed and condition)"
                    + (" (SMOKE)" if manifest.get("smoke") else ""))
    figure.tight_layout()
    folder.stamp_smoke(figure, manifest)
    columns = list(dict.fromkeys(n for task in tasks for n in self.conditions(task)))
    table = base.markdown_table(["task", "head", "seeds"] + columns, [
        [task, head, seeds] + [cells.get(n, "–") for n in columns]
        for task, head, seeds, cells in rows])
    base.write_outputs(out_dir, self.name, {self.name: figure}, table, results,
                       folder.manifest_line(manifest) +
                       f"{per_seed} greedy episodes per seed and condition (the paper's "
                       f"{TRAJECTORIES} trajectories per estimate over the seeds); the same "
                       "environment seeds for every condition.\n")


class PhysicsTransfer(Disturbances):
  """Transfer of the nominally trained policies to perturbed physics (masses, a limb length,
  damping, friction: environments/perturbations.py). Not the paper's experiment, which trains
  under each perturbed model: that is the `physics` study."""
  name = "physics_transfer"
  doc = "Transfer (not training) to perturbed physics: return relative to nominal"
  ylabel = "return / nominal return"
  conditions = staticmethod(physics_conditions)
