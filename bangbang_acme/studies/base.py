"""What every study shares: the runs it needs, training the missing ones, and writing figures and
tables.

A study names its runs as `RunSpec`s (task x head x seed x variant). Runs live in
`<out>/runs/<key>/`, shared between studies: the `histograms` and `disturbances` studies analyse
the runs that `heads` trained. A run that is complete is reused; one that was interrupted is
resumed; one with a shorter budget is continued to the new one. What a study writes and
commits of its runs (its folder, `--report`, `--committed`) is `folder.py`.
"""
from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import threading
import time
from typing import Optional, Sequence

import numpy as np

from bangbang_acme import agents, runs, stopping
from bangbang_acme.experiment import CONFIGS, ExperimentConfig, load_config
from bangbang_acme.run_dir import atomic_write

HEADS = ("gaussian", "bang_bang", "bang_off_bang")
HEAD_LABELS = {"gaussian": "Gaussian", "bang_bang": "Bang-Bang", "bang_off_bang": "Bang-Off-Bang"}
# One colour and one marker per head in every figure of the project.
HEAD_COLORS = {"gaussian": "tab:blue", "bang_bang": "tab:red", "bang_off_bang": "tab:green"}
HEAD_MARKERS = {"gaussian": "o", "bang_bang": "s", "bang_off_bang": "^"}


def head_order(heads) -> list:
  """`heads` in the project's order (HEADS), any others (categorical:K) after them by name."""
  return sorted(heads, key=lambda h: (HEADS.index(h) if h in HEADS else len(HEADS), h))


def head_style(head: str) -> dict:
  """{"color", "marker", "label"} of a head (categorical:K heads share purple and a diamond)."""
  return {"color": HEAD_COLORS.get(head, "tab:purple"), "marker": HEAD_MARKERS.get(head, "D"),
          "label": HEAD_LABELS.get(head, head)}


# --smoke: tiny networks, action repeat 4 and one 250-step episode of training per run.
SMOKE = ["network.policy_layer_sizes=[16,16]", "network.critic_layer_sizes=[16,16]",
         *agents.smoke_overrides(), "replay.min_replay_size=50", "replay.samples_per_insert=4.0",
         "eval_episodes=1",
         "environment.action_repeat=4"]
SMOKE_STEPS = 250
EVALUATIONS = 40  # per run; a run's final return is the mean of its last 10 % (4) of them


class StudyInterrupted(RuntimeError):
  pass


@dataclasses.dataclass(frozen=True)
class RunSpec:
  task: str
  head: str
  seed: int
  variant: str = "base"          # a short label; runs of different variants are different runs
  overrides: tuple = ()          # config overrides ('environment.action_penalty=0.5', ...)

  @property
  def key(self) -> str:
    return (f"{self.task.replace(':', '_')}-{self.head.replace(':', '')}-{self.variant}"
            f"-s{self.seed}")


@dataclasses.dataclass
class Options:
  out: str = "studies"
  smoke: bool = False
  seeds: Optional[Sequence[int]] = None
  tasks: Optional[Sequence[str]] = None
  heads: Optional[Sequence[str]] = None
  num_env_steps: Optional[int] = None
  runner: str = "local"
  parallel: int = 1
  num_actors: int = 2
  episodes: Optional[int] = None   # evaluation episodes per run in the analyses
  runs_dir: Optional[str] = None   # where the runs live (default <out>/runs)
  no_train: bool = False           # analyse the complete runs only, train nothing
  checkpoint_minutes: Optional[float] = None  # the runs' learner checkpoints (None: the runner's)
  ray: Optional[str] = None        # a Ray cluster's address ('auto'): the runs are its tasks
  ray_cpus: float = 1.0            # CPUs that one run's task asks Ray for
  ray_retries: int = 3             # times Ray runs a task again whose node was lost
  agents: Optional[Sequence[str]] = None  # the algorithms study's agents (None: all of them)
  committed: Optional[str] = None  # a results folder (docs/results) whose complete runs are done
  until: Optional[float] = None    # epoch seconds: start no run expected to end after it

  def pick(self, name: str, default):
    value = getattr(self, name)
    return tuple(value) if value else tuple(default)

  def budget(self, task: str, default: int) -> int:
    if self.num_env_steps:
      return self.num_env_steps
    return SMOKE_STEPS if self.smoke else default


def run_config(spec: RunSpec, options: Options, num_env_steps: int) -> ExperimentConfig:
  """The task's config file (if there is one), the spec's head, seed and overrides; in smoke
  mode tiny networks and budgets."""
  path = os.path.join(CONFIGS, spec.task.replace(":", "_") + ".toml")
  overrides = list(spec.overrides) + (SMOKE if options.smoke else [])
  eval_every = max(1, num_env_steps // EVALUATIONS) if not options.smoke else num_env_steps
  return load_config(path if os.path.exists(path) else None, overrides, task=spec.task,
                     policy=spec.head, seed=spec.seed, num_env_steps=num_env_steps,
                     eval_every=eval_every)


def runs_root(options: Options) -> str:
  return options.runs_dir or os.path.join(options.out, "runs")


def run_dir(options: Options, spec: RunSpec) -> str:
  return os.path.join(runs_root(options), spec.key)


def run_command(options: Options, config: ExperimentConfig, directory: str, resume: bool) -> list:
  """The command line that trains (or resumes) one run of a study in a process of its own."""
  entry = "main" if options.runner == "local" else "main_distributed"
  command = [sys.executable, "-c",
             f"import sys; from bangbang_acme import cli; sys.exit(cli.{entry}(sys.argv[1:]))",
             "--run_dir", directory]
  if options.runner == "distributed":
    command += ["--num_actors", str(options.num_actors)]
  if options.checkpoint_minutes is not None:
    command += ["--checkpoint_minutes", str(options.checkpoint_minutes)]
  if resume:
    return command + ["--resume", "--num_env_steps", str(config.num_env_steps),
                      "--eval_every", str(config.eval_every)]
  spec_file = os.path.join(runs_root(options), ".configs", os.path.basename(directory) + ".json")
  atomic_write(spec_file, json.dumps(config.to_dict()))
  return command + ["--config", spec_file]


def train(specs_and_budgets, options: Options, log=print, done=()):
  """Trains every run that is not complete (nor in `done`, keys): as tasks on a Ray cluster (`options.ray`), in this
  process one after another (single-process runner, --parallel 1), else as child processes,
  --parallel at a time."""
  todo = []
  for spec, budget in specs_and_budgets:
    directory = run_dir(options, spec)
    if spec.key in done or runs.is_complete(directory, budget):
      continue
    todo.append((spec, run_config(spec, options, budget), directory))
  if not todo:
    return
  fits = _fits_until(specs_and_budgets, options, done, log)
  if options.ray:
    if options.until is not None:
      raise ValueError("--until decides which runs this machine starts; with --ray the cluster "
                       "schedules them: drop one of the two")
    log(f"training {len(todo)} run(s) with the {options.runner} runner as tasks on the Ray "
        f"cluster at {options.ray}, into {runs_root(options)}")
    from bangbang_acme.studies import cluster
    cluster.train(todo, options, log)
    return
  log(f"training {len(todo)} run(s) with the {options.runner} runner "
      f"({options.parallel} at a time) into {runs_root(options)}")
  if options.runner == "local" and options.parallel == 1:
    from bangbang_acme import local
    for index, (spec, config, directory) in enumerate(todo):
      if not fits(spec, config.num_env_steps):
        continue
      resume = os.path.exists(os.path.join(directory, "config.json"))
      log(f"[{index + 1}/{len(todo)}] {spec.key}: {config.num_env_steps} env steps"
          + (" (resuming)" if resume else ""))
      result = local.run(config, directory, resume=resume, quiet=True, tensorboard=False)
      if result["stopped_early"]:
        raise StudyInterrupted("stopped; run the same command again to continue where it "
                               "stopped")
      log(f"    return {result['eval_return_mean']:.1f} after {result['wall_seconds']:.0f} s")
    return
  _train_in_processes(todo, options, log, fits)


def _fits_until(specs_and_budgets, options: Options, committed, log):
  """`fits(spec, budget)`, asked as each run is about to start: with `options.until`, whether
  the run is expected to end before then, at its task's and agent's env steps/s
  (`progress.task_rate`); one with no rate known does not start (a run cut at the deadline
  would be lost). A run not started keeps what it has (a partial one resumes next time)."""
  if options.until is None:
    return lambda spec, budget: True
  from bangbang_acme.studies import progress
  probed = progress.probed_rates()

  def fits(spec, budget) -> bool:  # rates read again at each start: the runs just ended count
    measured = progress.measured_rates(options, specs_and_budgets, committed)
    key = progress.cost_key(options, spec, budget)
    rate, note = progress.task_rate(key, measured, probed), ""
    seconds, left = progress.seconds_left(options, spec, budget, rate), options.until - time.time()
    idle = progress.task_rate(key, measured, {}) is None or key in measured.from_probes
    if seconds is not None and seconds <= left and idle:
      # An idle machine's probe: what else runs now slows this run (measured rates already
      # hold the load they ran under), so the share free now is measured (2 s) where the idle
      # rate would fit. 2026-12-17: a cheetah run started on the probe's 64 min with 97 left
      # ran at a fifth of it beside three other processes and was cut.
      share, factor = progress.machine_share(), measured.machine_factor
      rate, seconds = rate * share, seconds / share
      for_machine = f" × {factor:.2f} for this machine" if factor != 1 else ""
      note = f" (the idle probe's rate{for_machine} × {share:.2f}, the share free now)"
    if seconds is not None and seconds <= left:
      return True
    log(f"not starting {spec.key}: " + (f"about {seconds / 60:.0f} min at {rate:.0f} env steps/s"
        + note if seconds is not None else "no rate known (train one of its task without --until)")
        + f", {max(0.0, left) / 60:.0f} min left before --until")
    return False
  return fits


def _train_in_processes(todo, options: Options, log, fits=lambda spec, budget: True):
  running, failed, stopped = [], [], []
  budgets = {spec.key: config.num_env_steps for spec, config, _ in todo}
  pending = list(todo)
  previous_sigterm = None
  if threading.current_thread() is threading.main_thread():  # a SIGTERM stops the runs too
    previous_sigterm = signal.signal(signal.SIGTERM, stopping.raise_keyboard_interrupt)
  try:
    while pending or running:
      if stopped:  # a run was stopped from outside: start nothing more, let the others stop
        pending.clear()
      while pending and len(running) < options.parallel:
        spec, config, directory = pending.pop(0)
        if not fits(spec, config.num_env_steps):
          continue
        resume = os.path.exists(os.path.join(directory, "config.json"))
        os.makedirs(os.path.dirname(directory), exist_ok=True)
        log_path = directory + ".log"
        out = open(log_path, "a")
        process = subprocess.Popen(run_command(options, config, directory, resume), stdout=out,
                                   stderr=subprocess.STDOUT)
        log(f"started {spec.key} (log {log_path})")
        running.append((spec, process, out, log_path, time.time()))
      time.sleep(1.0)
      for item in list(running):
        spec, process, out, log_path, started = item
        if process.poll() is None:
          continue
        running.remove(item)
        out.close()
        directory = run_dir(options, spec)
        if process.returncode == 0 and not runs.is_complete(directory, budgets[spec.key]):
          # The run was stopped (its launcher exits 0 after a clean stop): so is the study,
          # rather than going on to the next run.
          stopped.append(spec.key)
        elif process.returncode == 0:
          log(f"finished {spec.key} in {time.time() - started:.0f} s")
        else:
          failed.append(f"{spec.key} exited with code {process.returncode}; see {log_path}")
  except KeyboardInterrupt:
    stopping.stop_child_processes([process for _, process, _, _, _ in running])
    raise StudyInterrupted("stopped; run the same command again to continue where it stopped")
  finally:
    if previous_sigterm is not None:
      signal.signal(signal.SIGTERM, previous_sigterm)
  if failed:
    raise RuntimeError("runs failed:\n  " + "\n  ".join(failed))
  if stopped:
    raise StudyInterrupted(f"stopped ({', '.join(stopped)} ended before its budget); run the "
                           "same command again to continue where it stopped")


# ----------------------------------------------------------------------------- analysis helpers

def curves(directories: Sequence[str]):
  """(env_steps, returns [seeds, evaluations]) of the evaluator logs. Runs evaluated at the same
  steps keep them; otherwise (a run continued to a larger budget evaluates on another grid) the
  returns are interpolated linearly onto every step at which some run was evaluated, within the
  range that all runs cover."""
  logs = [runs.read_log(d) for d in directories]
  logs = [log for log in logs if log and len(log["env_steps"])]
  if not logs:
    return np.zeros(0), np.zeros((0, 0))
  grids = [np.asarray(log["env_steps"], np.float64) for log in logs]
  if all(len(g) == len(grids[0]) and np.array_equal(g, grids[0]) for g in grids):
    return grids[0], np.stack([np.asarray(log["return_mean"], np.float64) for log in logs])
  low, high = max(g[0] for g in grids), min(g[-1] for g in grids)
  steps = np.unique(np.concatenate(grids))
  steps = steps[(steps >= low) & (steps <= high)]
  return steps, np.stack([np.interp(steps, g, log["return_mean"]) for g, log in zip(grids, logs)])


def mean_std(values) -> str:
  """'mean ± std' over seeds; one seed is its value alone (a std of 0.0 would read as none)."""
  values = np.asarray(values, np.float64)
  if values.size == 0:
    return "–"
  if values.size == 1:
    return f"{values[0]:.1f}"
  return f"{np.mean(values):.1f} ± {np.std(values):.1f}"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence]) -> str:
  lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
  lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
  return "\n".join(lines) + "\n"


def write_outputs(directory: str, name: str, figures: dict, table: str, results: dict,
                  preamble: str = ""):
  """Figures (name -> matplotlib figure) as PNGs, the table as `table.md`, the numbers as
  `results.json`; all written atomically."""
  import io
  import matplotlib.pyplot as plt
  os.makedirs(directory, exist_ok=True)
  for figure_name, figure in figures.items():
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110, bbox_inches="tight")
    plt.close(figure)
    atomic_write(os.path.join(directory, f"{figure_name}.png"), buffer.getvalue(), mode="wb")
  atomic_write(os.path.join(directory, "table.md"), f"# Study `{name}`\n\n{preamble}\n{table}")
  atomic_write(os.path.join(directory, "results.json"),
               json.dumps(results, indent=2, sort_keys=True, default=float))


def pyplot():
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  return plt
