"""How far a study's runs have got: `--status` (done / partial / missing per run) and the time
left, from each task's measured env steps per second."""
from __future__ import annotations

import json
import os
import time
from typing import Optional

import numpy as np

from bangbang_acme import agents, runs
from bangbang_acme.experiment import CONFIGS
from bangbang_acme.studies.base import Options, run_config, run_dir, runs_root
from bangbang_acme.studies.folder import data_dir, env_steps_done, latest_checkpoint

# The agent bench/task_cost.py probes (the default one); other agents' rates are scaled from its.
REFERENCE = agents.DEFAULT
PROBES = os.path.join(os.path.dirname(CONFIGS), "docs", "results", "task-cost", "probes.jsonl")
# (a checkout's; an installed package has none, and --status then estimates from its runs only)
# A key's rate here is the median of its latest runs on this machine, not of all of them: machines
# of one signature differ, and so does the load. 2026-12-25 05:25: --status put cartpole's MPO
# runs here at 192 env steps/s, older idle ones (154-233) among them, where that session's ran at
# 107-144; --until expected 17 min for runs that took 26.
RECENT_RUNS = 3


def probed_rates(path: str = PROBES) -> dict:
  """(task, head) -> env steps/s that bench/task_cost.py measured on an idle machine."""
  rates = {}
  try:
    with open(path) as f:
      for line in f:
        if line.strip():
          entry = json.loads(line)
          rates[(entry["task"], entry["head"])] = float(entry["env_steps_per_second"])
  except (OSError, ValueError, KeyError):
    pass
  return rates


def env_steps_per_second(directory: str) -> Optional[float]:
  """The run's own env steps per wall-clock second, from its actor logs, else its evaluator log
  (all a committed run keeps); each stretch between a start and a stop counted apart, so the
  time between sessions is not."""
  logs = os.path.join(directory, "logs")
  if not os.path.isdir(logs):
    return None
  rows = []
  sources = sorted(name[:-4] for name in os.listdir(logs)
                   if name.startswith("actor") and name.endswith(".csv"))
  for source in sources or ["evaluator"]:
    log = runs.read_log(directory, source)
    if log and "time" in log:
      rows.append(np.stack([log["time"], log["env_steps"]], 1))
  if not rows:
    return None
  data = np.concatenate(rows)
  data = data[np.argsort(data[:, 0])]
  gaps = np.diff(data[:, 0])
  steps = np.diff(data[:, 1])
  keep = (gaps > 0) & (gaps < 600)  # a gap of over 10 min between episodes is a stop
  seconds = float(gaps[keep].sum())
  return float(steps[keep].sum()) / seconds if seconds > 0 else None


def cost_key(options: Options, spec, budget: int) -> tuple:
  """What sets a run's env steps/s: its task and its agent (PPO's step is a fraction of MPO's,
  on the same task)."""
  return spec.task, run_config(spec, options, budget).agent


class Rates(dict):
  """(task, agent) -> [env steps/s] (`measured_rates`), with `machine_factor`: this machine's
  speed over that of the machines the other rates came from (1 where no key was measured on
  both); `task_rate` scales the idle probes' rates by it, as they were measured elsewhere.
  `from_probes`: the keys whose rate is an idle probe's (scaled), not a run's."""
  machine_factor = 1.0
  from_probes = frozenset()


def measured_rates(options: Options, specs_and_budgets, committed=None, probed=None) -> Rates:
  """(task, agent) -> [env steps/s] of each of the specs' runs that logged any (a committed
  run's from its committed evaluator log), and of every other run in the runs folder or in a
  study folder of `options.committed` (a run counted once, by its name): a study that has not
  yet run an agent on any of its tasks still gets its ratio to MPO from other studies' runs.
  Runs trained on this machine (`runs.machine()`, in each stretch's provenance) speak for their
  key alone, the latest `RECENT_RUNS` of them (by their last stretch's start); a key measured
  only elsewhere is scaled by this machine's speed ratio (`combine_machines`, against the idle
  probes for MPO): a 2 GHz machine ran ~0.3× an earlier one's idle rates. `probed`: the idle
  rates (default: `probed_rates()`)."""
  here, elsewhere, committed, seen = {}, {}, committed or {}, set()
  this = runs.machine()

  def add(key, directory):
    rate = env_steps_per_second(directory)
    if rate:
      stretches = runs.read_provenance(directory)
      mine = bool(this and stretches) and all(s.get("machine") == this for s in stretches)
      if mine:
        here.setdefault(key, []).append((max(str(s.get("time", "")) for s in stretches), rate))
      else:
        elsewhere.setdefault(key, []).append(rate)

  for spec, budget in specs_and_budgets:
    directory = run_dir(options, spec)
    if spec.key in committed:
      directory = data_dir(committed[spec.key]["folder"], spec)
    seen.add(os.path.basename(os.path.normpath(directory)))
    add(cost_key(options, spec, budget), directory)
  for directory in _other_runs(options):
    name = os.path.basename(directory)
    if name in seen:
      continue
    seen.add(name)
    try:
      config = runs.read_config(directory)
    except (FileNotFoundError, ValueError):
      continue
    add((config.task, config.agent), directory)
  here = {key: [rate for _, rate in sorted(timed, key=lambda t: t[0])[-RECENT_RUNS:]]
          for key, timed in here.items()}
  return combine_machines(here, elsewhere, probed_rates() if probed is None else probed)


def combine_machines(here: dict, elsewhere: dict, probed: Optional[dict] = None) -> Rates:
  """One rate table from this machine's runs (`here`) and other machines' (`elsewhere`): a key's own
  rates from here where it has any, else its rates elsewhere (for MPO the idle probes' where they
  have the task) times its agent's factor, the median over that agent's keys measured both here and
  elsewhere of here's median over elsewhere's. For MPO, elsewhere is `probed` (bench/task_cost.py's
  idle rates) where it has the task: a committed run's rate holds whatever ran beside it, and
  against walker's bang-bang seed 0 (50 env steps/s beside a PPO study and CI; 138 idle) a 2 GHz
  machine at 42 looked 0.84x as fast, so cheetah was expected at 110 env steps/s (2026-12-20). An
  agent measured both ways nowhere takes MPO's factor, else the median of all; `machine_factor` is
  that default (it scales the idle probes)."""
  idle = {}  # task -> the median of its heads' idle MPO rates
  for (task, _), rate in (probed or {}).items():
    idle.setdefault(task, []).append(rate)
  idle = {task: float(np.median(r)) for task, r in idle.items()}

  def idle_reference(key):
    return idle.get(key[0]) if key[1] == REFERENCE else None

  def reference(key):
    idle_rate = idle_reference(key)
    if idle_rate or key not in elsewhere:
      return idle_rate
    return float(np.median(elsewhere[key]))

  ratios = {}
  for key in here:
    if reference(key):
      ratios.setdefault(key[1], []).append(float(np.median(here[key])) / reference(key))
  factors = {agent: float(np.median(r)) for agent, r in ratios.items()}
  every = [r for agent_ratios in ratios.values() for r in agent_ratios]
  rates, from_probes = Rates(), set()
  rates.machine_factor = factors.get(REFERENCE, float(np.median(every)) if every else 1.0)
  for key in list(elsewhere) + [k for k in here if k not in elsewhere]:
    factor = factors.get(key[1], rates.machine_factor)
    if key in here:
      rates[key] = here[key]
    elif idle_reference(key):  # the idle rate, not the loaded runs', times the idle ratio
      rates[key] = [idle_reference(key) * factor]
      from_probes.add(key)
    else:
      rates[key] = [r * factor for r in elsewhere[key]]
  rates.from_probes = frozenset(from_probes)
  return rates


def _other_runs(options: Options):
  """Every run directory (one with a config.json) in the runs folder and in the `runs/` of each
  study folder of `options.committed`."""
  parents = [runs_root(options)]
  if options.committed and os.path.isdir(options.committed):
    parents += [os.path.join(options.committed, study, "runs")
                for study in sorted(os.listdir(options.committed))]
  for parent in parents:
    if not os.path.isdir(parent):
      continue
    for name in sorted(os.listdir(parent)):
      directory = os.path.join(parent, name)
      if os.path.isfile(os.path.join(directory, "config.json")):
        yield directory


def task_rate(key: tuple, measured: dict, probed: dict) -> Optional[float]:
  """The env steps/s of (task, agent): the median its runs measured, else for MPO
  bench/task_cost.py's (idle, scaled by `measured.machine_factor`); else the same of the task's
  domain (cartpole:swingup_dense takes cartpole:swingup's); else the task's MPO rate times the
  agent's ratio to MPO on the tasks where both were measured; else None."""
  task, agent = key
  domain = task.split(":")[0]
  for match in (lambda t: t == task, lambda t: t.split(":")[0] == domain):
    rates = [r for (t, a), runs_ in measured.items() if a == agent and match(t) for r in runs_]
    if not rates and agent == REFERENCE:
      factor = getattr(measured, "machine_factor", 1.0)
      rates = [r * factor for (t, _), r in probed.items() if match(t)]
    if rates:
      return float(np.median(rates))
  if agent == REFERENCE:
    return None
  ratios = [np.median(measured[(t, a)]) / np.median(measured[(t, REFERENCE)])
            for t, a in measured if a == agent and (t, REFERENCE) in measured]
  reference = task_rate((task, REFERENCE), measured, probed)
  return float(reference * np.median(ratios)) if ratios and reference else None


def status(options: Options, specs_and_budgets, committed=None) -> str:
  """One line per run (done / partial with its env steps / missing) and an estimate of the
  time left, from each task's own measured env steps per second. `committed`: the runs done
  in the committed results (`folder.committed_runs`), whose logs give rates too."""
  committed = committed or {}
  rates, lines, left = measured_rates(options, specs_and_budgets, committed), [], {}
  done = 0
  for spec, budget in specs_and_budgets:
    directory = run_dir(options, spec)
    steps = env_steps_done(directory, latest_checkpoint(directory))
    if runs.is_complete(directory, budget):
      state, done = "done", done + 1
    elif spec.key in committed:
      state, done = "done (committed)", done + 1
    elif os.path.exists(os.path.join(directory, "config.json")):
      state = f"partial {steps:,}/{budget:,} env steps"
    else:
      state = "missing"
    if not state.startswith("done"):
      key = cost_key(options, spec, budget)
      left[key] = left.get(key, 0) + budget - steps
    lines.append(f"  {spec.key:<52} {state}")
  total, unknown, probed = 0.0, [], probed_rates()
  for key, steps in left.items():
    rate = task_rate(key, rates, probed)
    if rate:
      total += steps / rate
    else:
      unknown.append(label(key))
  summary = (f"{done}/{len(specs_and_budgets)} runs done; about {total / 3600:.1f} h left at "
             "the rates its runs measured (else bench/task_cost.py's, idle; another agent's scaled by "
             "its measured ratio to MPO's)")
  if unknown:
    summary += f" (plus {', '.join(unknown)}: no rate measured yet)"
  rate_line = "; ".join(f"{label(k)} {np.median(r):.0f} env steps/s" for k, r in rates.items())
  return "\n".join(lines + [summary] + ([f"measured: {rate_line}"] if rate_line else []))


def label(key: tuple) -> str:
  """'walker:walk' for MPO (every study's agent but algorithms'), 'walker:walk PPO' else."""
  task, agent = key
  return task if agent == REFERENCE else f"{task} {agent.upper()}"


def cpu_busy(before: str, after: str) -> float:
  """The busy fraction of all cores between two readings of /proc/stat's first ("cpu") line."""
  first, second = ([int(v) for v in line.split()[1:]] for line in (before, after))
  delta = [b - a for a, b in zip(first, second)]
  idle = delta[3] + (delta[4] if len(delta) > 4 else 0)  # idle + iowait
  return min(1.0, max(0.0, 1.0 - idle / sum(delta))) if sum(delta) > 0 else 0.0


def machine_share(seconds: float = 2.0, stat: str = "/proc/stat") -> float:
  """The share of this machine a new run can expect, from what the rest of it uses now (over
  `seconds`): 1 when idle, 1/2 beside one process that keeps every core busy (the scheduler
  shares the cores fairly between sessions). 1 where /proc/stat is not there."""
  try:
    with open(stat) as f:
      before = f.readline()
    time.sleep(seconds)
    with open(stat) as f:
      after = f.readline()
    return 1.0 / (1.0 + cpu_busy(before, after))
  except (OSError, ValueError, IndexError):
    return 1.0


def seconds_left(options: Options, spec, budget: int, rate: Optional[float]) -> Optional[float]:
  """The expected wall-clock seconds to the end of one run at `rate` (None: no rate known)."""
  if not rate:
    return None
  directory = run_dir(options, spec)
  return max(0, budget - env_steps_done(directory, latest_checkpoint(directory))) / rate
