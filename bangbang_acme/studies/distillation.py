"""`cloning`: Gaussian and Bernoulli students cloned from each trained Gaussian teacher (the
`heads` study's Gaussian runs), learning curves beside the teacher's return."""
from __future__ import annotations

import dataclasses
import json
import os

import numpy as np

from bangbang_acme import cloning, runs
from bangbang_acme.run_dir import atomic_write
from bangbang_acme.studies import base, learning_curves
from bangbang_acme.studies.base import HEAD_COLORS, HEAD_LABELS, RunSpec

STUDENTS = ("gaussian", "bang_bang")


def settings(options) -> cloning.CloningConfig:
  if options.smoke:
    return cloning.CloningConfig(iterations=2, sgd_steps=20, eval_episodes=1)
  return cloning.CloningConfig()


class Cloning:
  name = "cloning"
  doc = "Behavioural cloning from a Gaussian teacher"
  tasks = ("cartpole:swingup", "walker:walk")

  def runs(self, options):
    return [(RunSpec(task, "gaussian", seed), learning_curves.budget(options, task))
            for task in options.pick("tasks", self.tasks)
            for seed in options.pick("seeds", (0,) if options.smoke else (0, 1))]

  def _student(self, options, spec, head, out_dir, log):
    """One student's learning curve, cached in out_dir/students/ (a rerun reuses it)."""
    path = os.path.join(out_dir, "students", f"{spec.key}-student-{head.replace(':', '')}.json")
    if os.path.exists(path):
      with open(path) as f:
        return json.load(f)
    from bangbang_acme import builder
    teacher = runs.load_run(base.run_dir(options, spec))
    config = dataclasses.replace(teacher.config, policy=head)
    environment = teacher.make_environment()
    networks = builder.make_networks(config, environment)
    log(f"  cloning {spec.key} into a {head} student")
    rows = cloning.clone(runs.policy(teacher), networks,
                         lambda offset: teacher.make_environment(seed_offset=offset),
                         settings(options), seed=spec.seed, log=log)
    episodes = options.episodes or (1 if options.smoke else 5)
    teacher_returns = [t.episode_return for t in
                       runs.rollout(environment, runs.policy(teacher), episodes)]
    result = {"rows": rows, "teacher": teacher_returns,
              "settings": dataclasses.asdict(settings(options))}
    atomic_write(path, json.dumps(result))
    return result

  def analyse(self, options, specs, out_dir, log=print):
    plt = base.pyplot()
    students = options.pick("heads", STUDENTS)
    tasks = list(dict.fromkeys(s.task for s, _ in specs))
    figure, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 3.6), squeeze=False)
    results, rows = {}, []
    for ax, task in zip(axes.flat, tasks):
      teacher_returns = []
      for head in students:
        curves, finals = [], []
        for spec, _ in specs:
          if spec.task != task:
            continue
          student = self._student(options, spec, head, out_dir, log)
          results[f"{spec.key}/{head}"] = student
          teacher_returns += student["teacher"] if head == students[0] else []
          curves.append([r["return_mean"] for r in student["rows"]])
          finals.append(curves[-1][-1])
          steps = [r["labelled_steps"] for r in student["rows"]]
        returns = np.asarray(curves)
        mean, std = returns.mean(0), returns.std(0)
        ax.plot(steps, mean, color=HEAD_COLORS.get(head), label=f"{HEAD_LABELS.get(head)} student")
        ax.fill_between(steps, mean - std, mean + std, color=HEAD_COLORS.get(head), alpha=0.2)
        rows.append([task, HEAD_LABELS.get(head, head), len(finals), base.mean_std(finals),
                     base.mean_std(teacher_returns)])
      ax.axhline(np.mean(teacher_returns), color="k", ls="--", lw=0.8, label="Gaussian teacher")
      ax.set_title(task)
      ax.set_xlabel("labelled states (student's own visits)")
      ax.set_ylabel("student greedy return")
      ax.grid(alpha=0.3)
      ax.legend(fontsize=8)
    figure.suptitle(self.doc)
    figure.tight_layout()
    table = base.markdown_table(["task", "student", "teachers", "final student return",
                                 "teacher return"], rows)
    preamble = (base.budget_line(specs, options) + "Teachers: the Gaussian runs listed. DAgger "
                f"settings: {dataclasses.asdict(settings(options))}; one student per teacher, "
                "seeded like it.\n")
    base.write_outputs(out_dir, self.name, {self.name: figure}, table, results, preamble)
