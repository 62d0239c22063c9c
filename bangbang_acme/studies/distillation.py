"""`cloning`: Gaussian and Bernoulli students cloned from each trained Gaussian teacher (the
`heads` study's Gaussian runs), learning curves beside the teacher's return."""
from __future__ import annotations

import dataclasses
import json
import os

import numpy as np

from bangbang_acme import cloning, runs
from bangbang_acme.run_dir import atomic_write
from bangbang_acme.studies import base, folder, learning_curves
from bangbang_acme.studies.base import RunSpec

STUDENTS = ("gaussian", "bang_bang")
# DAgger iterations (1000 labelled states each) where the default 20 is too few for a student to
# settle. Walker, teacher seed 1: the bang-bang student is at the teacher's ~960 from iteration
# 7, the Gaussian one at 477 after 20 and ~950 from 42 on (measured over 60, 2026-12-20).
ITERATIONS = {"walker:walk": 60}


def settings(options, task: str) -> cloning.CloningConfig:
  if options.smoke:
    return cloning.CloningConfig(iterations=2, sgd_steps=20, eval_episodes=1)
  return cloning.CloningConfig(iterations=ITERATIONS.get(task, cloning.CloningConfig.iterations))


def cached(path: str, config: cloning.CloningConfig) -> bool:
  """Whether the student file at `path` exists and was cloned with `config` (else it is cloned
  again: a changed setting never mixes with students of the old one; so is one that is not
  readable JSON, which can only be a cache file damaged after its atomic write)."""
  try:
    with open(path) as f:
      return json.load(f).get("settings") == dataclasses.asdict(config)
  except (FileNotFoundError, ValueError):
    return False


class Cloning:
  """One student per teacher and student head, seeded like its teacher; per teacher run, each
  student's curve and the teacher's return in `student-<head>.json` of the study folder (the
  cache a rerun reuses, and what `--report` redraws from)."""
  name = "cloning"
  doc = "Behavioural cloning from a Gaussian teacher"
  tasks = ("cartpole:swingup", "walker:walk")

  def runs(self, options):
    return [(RunSpec(task, "gaussian", seed), learning_curves.budget(options, task))
            for task in options.pick("tasks", self.tasks)
            for seed in learning_curves.seeds(options, task)]

  @staticmethod
  def student_file(head: str) -> str:
    return f"student-{head.replace(':', '')}.json"

  def collect(self, options, spec, run_directory, data_directory, log):
    """Each student of the teacher at `run_directory`, unless the folder has it already."""
    from bangbang_acme import builder
    config = settings(options, spec.task)
    missing = [head for head in options.pick("heads", STUDENTS)
               if not cached(os.path.join(data_directory, self.student_file(head)), config)]
    if not missing:
      return
    # The teacher and its own return once for all its students (the same seeds each time).
    teacher = runs.load_run(run_directory)
    environment = teacher.make_environment()
    episodes = options.episodes or (1 if options.smoke else 5)
    teacher_returns = [t.episode_return for t in
                       runs.rollout(environment, runs.policy(teacher), episodes)]
    for head in missing:
      path = os.path.join(data_directory, self.student_file(head))
      networks = builder.make_networks(dataclasses.replace(teacher.config, policy=head),
                                       environment)
      log(f"  cloning {spec.key} into a {head} student ({config.iterations} iterations)")
      rows = cloning.clone(runs.policy(teacher), networks,
                           lambda offset: teacher.make_environment(seed_offset=offset),
                           config, seed=spec.seed, log=log)
      atomic_write(path, json.dumps({"head": head, "rows": rows, "teacher": teacher_returns,
                                     "settings": dataclasses.asdict(config)}))

  def analyse(self, options, specs, out_dir, log=print):
    folder.export(options, specs, out_dir, collect=lambda spec, source, target: self.collect(
        options, spec, source, target, log))
    self.draw(out_dir)

  def report(self, out_dir):
    self.draw(out_dir)

  def draw(self, out_dir):
    specs, manifest = folder.read_manifest(out_dir)
    plt = base.pyplot()
    tasks = list(dict.fromkeys(s.task for s, _ in specs))
    figure, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 3.9), squeeze=False)
    results, rows, settings_seen = {}, [], []
    for ax, task in zip(axes.flat, tasks):
      students, teacher_returns = {}, []
      for spec, _ in specs:
        if spec.task != task:
          continue
        directory = folder.data_dir(out_dir, spec)
        files = [n for n in sorted(os.listdir(directory))
                 if n.startswith("student-") and n.endswith(".json")]
        for name in files:
          with open(os.path.join(directory, name)) as f:
            student = json.load(f)
          students.setdefault(student["head"], []).append(student)
          results[f"{spec.key}/{student['head']}"] = student
          settings_seen.append(student["settings"])
        if files:  # the teacher's own return, once per teacher (each student file has it)
          teacher_returns.append(float(np.mean(student["teacher"])))
      for head in base.head_order(students):
        group, style = students[head], base.head_style(head)
        steps = [r["labelled_steps"] for r in group[0]["rows"]]
        returns = np.asarray([[r["return_mean"] for r in s["rows"]] for s in group])
        mean, std = returns.mean(0), returns.std(0)
        ax.plot(steps, mean, color=style["color"], marker=style["marker"], markersize=4,
                label=f"{style['label']} student ({len(group)})")
        ax.fill_between(steps, mean - std, mean + std, color=style["color"], alpha=0.2)
        finals = [learning_curves.final_return({"return_mean": r}) for r in returns]
        rows.append([task, style["label"], len(group), f"{steps[-1]:,}", base.mean_std(finals),
                     base.mean_std(teacher_returns)])
      if teacher_returns:
        ax.axhline(np.mean(teacher_returns), color="k", ls="--", lw=0.8,
                   label=f"Gaussian teacher ({len(teacher_returns)})")
      ax.set_title(task)
      ax.set_xlabel("labelled states (student's own visits)")
      ax.set_ylabel("student greedy return")
      ax.grid(alpha=0.3)
      ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=3,
                frameon=False)  # below the panel, never over a curve
    figure.suptitle(self.doc + (" (SMOKE)" if manifest.get("smoke") else ""))
    figure.tight_layout()
    folder.stamp_smoke(figure, manifest)
    table = base.markdown_table(["task", "student", "teachers", "labelled states",
                                 "final student return (last 10 % of iterations)",
                                 "teacher return (mean per teacher)"], rows)
    distinct = [json.loads(t) for t in dict.fromkeys(json.dumps(s, sort_keys=True)
                                                     for s in settings_seen)]
    preamble = (folder.manifest_line(manifest) + "Teachers: the Gaussian runs listed. DAgger "
                f"settings: {'; '.join(map(str, distinct))}; one student per teacher, "
                "seeded like it.\n")
    base.write_outputs(out_dir, self.name, {self.name: figure}, table, results, preamble)
