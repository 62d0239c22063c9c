"""The benchmark protocol (configs/protocol.toml) and the sweep's order."""
import os

import pytest

from bangbang_acme.environments import parse_task
from bangbang_acme.studies import base, learning_curves, progress, protocol


def test_protocol_file_names_real_tasks_heads_and_config_files():
  plan = protocol.load()
  assert set(plan.machine_tasks()) == {"cartpole:swingup", "cartpole:swingup_sparse",
                                       "finger:spin", "walker:walk", "cheetah:run",
                                       "quadruped:run"}
  assert {t for t, p in plan.tasks.items() if p.scale == "cluster"} == {"humanoid:walk",
                                                                       "dog:walk"}
  for task, entry in plan.tasks.items():
    parse_task(task)
    assert os.path.exists(os.path.join(base.CONFIGS, task.replace(":", "_") + ".toml"))
    assert {"gaussian", "bang_bang"} <= set(entry.heads) and len(entry.seeds) >= 3
  for task in ("finger:spin", "walker:walk"):
    assert "bang_off_bang" in plan.tasks[task].heads


def test_protocol_errors_name_the_key(tmp_path):
  path = tmp_path / "p.toml"
  path.write_text('[tasks."walker:walk"]\nnum_env_steps = 10\nheads = ["gaussian"]\n'
                  'seeds = [0]\nbudget = 3\n')
  with pytest.raises(ValueError, match="unknown key.*budget"):
    protocol.load(str(path))
  path.write_text('[tasks."walker:walk"]\nnum_env_steps = 10\nheads = ["gausian"]\nseeds = [0]\n')
  with pytest.raises(ValueError, match="gausian"):
    protocol.load(str(path))


def test_sweep_order_finishes_two_seeds_of_everything_before_a_third():
  options = base.Options()
  specs = learning_curves.Heads().runs(options)
  order = [(s.task, s.head, s.seed) for s, _ in specs]
  plan = protocol.load()
  expected = sum(len(p.heads) * len(p.seeds) for p in plan.tasks.values() if p.scale == "machine")
  assert len(order) == len(set(order)) == expected
  first_late = min(i for i, (task, _, seed) in enumerate(order)
                   if seed not in plan.tasks[task].seeds[:2])
  early = order[:first_late]
  assert len(early) == sum(len(p.heads) * 2 for p in plan.tasks.values()
                           if p.scale == "machine")
  # Within the first round, the cheapest task (smallest budget) first.
  budgets = [plan.tasks[task].num_env_steps for task, _, _ in early]
  assert budgets == sorted(budgets)
  # A cluster-scale task is trained only when named, with its full budget.
  named = learning_curves.Heads().runs(base.Options(tasks=["humanoid:walk"]))
  assert {b for _, b in named} == {plan.tasks["humanoid:walk"].num_env_steps}


def test_status_lists_missing_and_partial_runs(tmp_path):
  from bangbang_acme import runs
  options = base.Options(runs_dir=str(tmp_path), tasks=["walker:walk"], heads=["gaussian"],
                         seeds=[0, 1])
  specs = learning_curves.Heads().runs(options)
  partial = base.run_dir(options, specs[0][0])
  config = base.run_config(specs[0][0], options, specs[0][1])
  runs.prepare_run_dir(config, partial, resume=False)
  # Two episodes logged 10 s apart: 1000 env steps in 10 s.
  os.makedirs(os.path.join(partial, "logs"))
  with open(os.path.join(partial, "logs", "actor_0.csv"), "w") as f:
    f.write("env_steps,time\n1000,100.0\n2000,110.0\n")
  text = progress.status(options, specs)
  assert "partial 0/300,000 env steps" in text and "missing" in text
  assert "0/2 runs done" in text and "walker:walk 100 env steps/s" in text
  assert "about 1.7 h left" in text  # 600k env steps at its own 100/s
  # The second run done in committed results (a folder with its evaluator log alone, 200 env
  # steps/s): counted done, and its rate counts too.
  committed = str(tmp_path / "results")
  logs = os.path.join(committed, "runs", specs[1][0].key, "logs")
  os.makedirs(logs)
  with open(os.path.join(logs, "evaluator.csv"), "w") as f:
    f.write("env_steps,learner_steps,return_mean,return_std,time\n1000,0,1,0,100\n"
            "3000,0,1,0,110\n")
  import shutil  # trained on this machine (a run from elsewhere would give way to the partial's)
  shutil.copy(os.path.join(partial, "provenance.json"), os.path.dirname(logs))
  text = progress.status(options, specs, {specs[1][0].key: {"folder": committed}})
  assert "1/2 runs done" in text and "done (committed)" in text
  assert "walker:walk 150 env steps/s" in text and "about 0.6 h left" in text
  with open(os.path.join(partial, "provenance.json")) as f:
    assert "commit" in f.read()


def test_rates_come_from_every_run_the_study_can_see(tmp_path):
  """An agent that a study has not yet run on any of its tasks takes its ratio to MPO from
  other studies' runs: those of the runs folder and of the committed study folders, each run
  counted once."""
  import shutil
  from bangbang_acme import runs
  committed = str(tmp_path / "results")
  options = base.Options(runs_dir=str(tmp_path / "runs"), committed=committed)
  ppo = base.RunSpec("cartpole:swingup", "gaussian", 0, "ppo", ("agent=ppo",))
  mpo = base.RunSpec("cartpole:swingup", "gaussian", 0)
  finger = base.RunSpec("finger:spin", "gaussian", 0)

  def logged(directory, spec, steps_in_10_s):
    runs.prepare_run_dir(base.run_config(spec, options, 1000), directory, resume=False)
    os.makedirs(os.path.join(directory, "logs"))
    with open(os.path.join(directory, "logs", "actor_0.csv"), "w") as f:
      f.write(f"env_steps,time\n1000,100.0\n{1000 + steps_in_10_s},110.0\n")
  logged(base.run_dir(options, ppo), ppo, 10_000)                  # 1000/s, runs folder
  logged(os.path.join(committed, "heads", "runs", mpo.key), mpo, 1000)   # 100/s, committed
  logged(base.run_dir(options, finger), finger, 500)                # 50/s
  shutil.copytree(base.run_dir(options, ppo),                       # the same run, committed
                  os.path.join(committed, "algorithms", "runs", ppo.key))
  finger_ppo = base.RunSpec("finger:spin", "gaussian", 0, "ppo", ("agent=ppo",))
  measured = progress.measured_rates(options, [(finger_ppo, 1000)])
  assert measured == {("cartpole:swingup", "ppo"): [1000.0], ("cartpole:swingup", "mpo"): [100.0],
                      ("finger:spin", "mpo"): [50.0]}
  assert progress.task_rate(("finger:spin", "ppo"), measured, {}) == 500.0
  assert "about 0.0 h left" in progress.status(options, [(finger_ppo, 1000)])
  assert "no rate measured" not in progress.status(options, [(finger_ppo, 1000)])


def test_a_run_records_the_machine_it_ran_on(tmp_path):
  """Each stretch's provenance names the machine: CPU model, BogoMIPS (to 100), AVX-512, cores."""
  from bangbang_acme import runs
  cpuinfo = tmp_path / "cpuinfo"
  cpuinfo.write_text("processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: fpu avx2 avx512f\n"
                     "bogomips\t: 3992.50\n\nprocessor\t: 1\nmodel name\t: AMD EPYC\n")
  assert runs.machine(str(cpuinfo)) == {"cpu": "AMD EPYC", "bogomips": 4000.0, "avx512": True,
                                         "cores": os.cpu_count()}
  assert runs.machine(str(tmp_path / "none")) == {}
  options = base.Options(runs_dir=str(tmp_path / "runs"))
  spec = base.RunSpec("cartpole:swingup", "gaussian", 0)
  runs.prepare_run_dir(base.run_config(spec, options, 1000), base.run_dir(options, spec),
                       resume=False)
  assert [s["machine"] for s in runs.read_provenance(base.run_dir(options, spec))] == \
      [runs.machine()]


def test_rates_measured_here_speak_for_this_machine(tmp_path):
  """A key's rates from this machine's runs replace those from elsewhere; a key measured only
  elsewhere (and the idle probes) is scaled by this machine's ratio where both measured one.
  2026-12-19: on a 2 GHz machine, rates from an earlier one let --until start 1M-step PPO runs
  it expected to take 19 min; they took ~45."""
  import json
  from bangbang_acme import runs
  options = base.Options(runs_dir=str(tmp_path / "runs"))
  here_ppo = base.RunSpec("cartpole:swingup", "gaussian", 0, "ppo", ("agent=ppo",))
  there_ppo = base.RunSpec("cartpole:swingup", "bang_bang", 0, "ppo", ("agent=ppo",))
  there_mpo = base.RunSpec("finger:spin", "gaussian", 0)

  def logged(spec, steps_in_10_s, elsewhere):
    directory = base.run_dir(options, spec)
    runs.prepare_run_dir(base.run_config(spec, options, 1000), directory, resume=False)
    if elsewhere:  # as a run made before provenance named its machine, or on another one
      path = os.path.join(directory, "provenance.json")
      stretches = json.load(open(path))
      json.dump([{**s, "machine": {**s["machine"], "bogomips": 9000.0}} for s in stretches],
                open(path, "w"))
    os.makedirs(os.path.join(directory, "logs"))
    with open(os.path.join(directory, "logs", "actor_0.csv"), "w") as f:
      f.write(f"env_steps,time\n1000,100.0\n{1000 + steps_in_10_s},110.0\n")
  logged(here_ppo, 4000, elsewhere=False)     # 400/s here
  logged(there_ppo, 10_000, elsewhere=True)   # 1000/s elsewhere: the same key, replaced
  logged(there_mpo, 1000, elsewhere=True)     # 100/s elsewhere, only there: × 0.4
  measured = progress.measured_rates(options, [], probed={})  # (with probes: their rate × 0.4)
  assert measured == {("cartpole:swingup", "ppo"): [400.0],
                      ("finger:spin", "mpo"): [pytest.approx(40.0)]}
  assert measured.machine_factor == pytest.approx(0.4)
  probed = {("walker:walk", "gaussian"): 50.0}
  assert progress.task_rate(("walker:walk", "mpo"), measured, probed) == pytest.approx(20.0)
  assert progress.combine_machines({}, {("a", "mpo"): [3.0]}) == {("a", "mpo"): [3.0]}
  assert progress.combine_machines({}, {}).machine_factor == 1.0


def test_a_keys_rate_here_is_its_latest_runs(tmp_path):
  """The median of a key's latest RECENT_RUNS runs on this machine (by when they started), not of
  all of them: older idle runs at 200 env steps/s must not speak for this session's 100-120."""
  import json
  from bangbang_acme import runs
  options = base.Options(runs_dir=str(tmp_path / "runs"))
  for seed, (started, steps_in_10_s) in enumerate([
      ("2026-12-25T05:00:00Z", 1000), ("2026-12-22T11:00:00Z", 2000),
      ("2026-12-25T06:00:00Z", 1200), ("2026-12-22T12:00:00Z", 2000),
      ("2026-12-25T04:00:00Z", 1100), ("2026-12-22T13:00:00Z", 1900)]):
    spec = base.RunSpec("cartpole:swingup", "gaussian", seed)
    directory = base.run_dir(options, spec)
    runs.prepare_run_dir(base.run_config(spec, options, 1000), directory, resume=False)
    path = os.path.join(directory, "provenance.json")
    json.dump([{**s, "time": started} for s in json.load(open(path))], open(path, "w"))
    os.makedirs(os.path.join(directory, "logs"))
    with open(os.path.join(directory, "logs", "actor_0.csv"), "w") as f:
      f.write(f"env_steps,time\n1000,100.0\n{1000 + steps_in_10_s},110.0\n")
  assert progress.RECENT_RUNS == 3
  measured = progress.measured_rates(options, [], probed={})
  assert measured == {("cartpole:swingup", "mpo"): [110.0, 100.0, 120.0]}
  assert progress.task_rate(("cartpole:swingup", "mpo"), measured, {}) == 110.0


def test_mpos_machine_factor_is_against_the_idle_probes():
  """A committed run's rate holds what ran beside it: against walker's loaded seed 0 (50 env
  steps/s) a machine at 42 looked 0.84x as fast and let the sweep expect cheetah at 110 env
  steps/s where the idle probes say ~0.3x. MPO's factor is against the probes; each other
  agent's against its own runs elsewhere; MPO's is the default."""
  here = {("walker:walk", "mpo"): [42.0], ("cartpole:swingup", "ppo"): [500.0]}
  elsewhere = {("walker:walk", "mpo"): [50.0], ("cartpole:swingup", "ppo"): [400.0],
               ("finger:spin", "ppo"): [300.0], ("cheetah:run", "mpo"): [120.0],
               ("cartpole:swingup", "sac"): [60.0]}
  probed = {("walker:walk", "gaussian"): 150.0, ("walker:walk", "bang_bang"): 130.0,
            ("cheetah:run", "gaussian"): 130.0}
  rates = progress.combine_machines(here, elsewhere, probed)
  assert rates.machine_factor == pytest.approx(0.3)               # 42 / 140, not 42 / 50
  assert rates[("walker:walk", "mpo")] == [42.0]
  assert rates[("finger:spin", "ppo")] == [pytest.approx(375.0)]  # PPO's own 500 / 400
  assert rates[("cheetah:run", "mpo")] == [pytest.approx(39.0)]   # the idle 130 × MPO's 0.3
  assert rates.from_probes == {("cheetah:run", "mpo")}  # (--until then weighs the load now)
  assert rates[("cartpole:swingup", "sac")] == [pytest.approx(18.0)]  # no SAC here: MPO's
  assert progress.task_rate(("quadruped:run", "mpo"), rates,
                            {("quadruped:run", "gaussian"): 100.0}) == pytest.approx(30.0)
  # Without probes MPO's factor is against its runs elsewhere, as before, and so are its rates.
  loaded = progress.combine_machines(here, elsewhere)
  assert loaded.machine_factor == pytest.approx(0.84)
  assert loaded[("cheetah:run", "mpo")] == [pytest.approx(100.8)]


def test_rates_are_per_task_and_agent():
  """PPO's env steps/s are several times MPO's on one task: an agent's unmeasured rate is its
  task's MPO rate times the agent's measured ratio to MPO elsewhere."""
  measured = {("cartpole:swingup", "ppo"): [1400.0], ("cartpole:swingup", "mpo"): [100.0],
              ("finger:spin", "mpo"): [40.0, 50.0, 60.0]}
  probed = {("walker:walk", "gaussian"): 120.0}
  assert progress.task_rate(("finger:spin", "mpo"), measured, probed) == 50.0
  assert progress.task_rate(("finger:spin", "ppo"), measured, probed) == 700.0
  assert progress.task_rate(("walker:walk", "mpo"), measured, probed) == 120.0
  assert progress.task_rate(("walker:walk", "ppo"), measured, probed) == 1680.0
  assert progress.task_rate(("walker:walk", "sac"), measured, probed) is None
  assert progress.task_rate(("cartpole:swingup_dense", "mpo"), measured, probed) == 100.0
  assert progress.task_rate(("cheetah:run", "mpo"), measured, probed) is None
  options = base.Options()
  spec = base.RunSpec("cartpole:swingup", "gaussian", 0, "ppo", ("agent=ppo",))
  assert progress.cost_key(options, spec, 1000) == ("cartpole:swingup", "ppo")
  assert progress.label(("cartpole:swingup", "ppo")) == "cartpole:swingup PPO"

