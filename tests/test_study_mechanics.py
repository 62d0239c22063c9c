"""The studies' machinery without the shared smoke runs: --report from committed folders and its
errors, run selection and configs, curves of runs evaluated on different steps, the cluster-scale
tasks, and how the study command stops."""
import dataclasses
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from bangbang_acme import runs
from bangbang_acme.studies import STUDIES, base, penalties
from study_commands import assert_png, outputs, study


def test_report_of_the_committed_fixture(tmp_path):
  """tests/fixtures/results: a small committed heads + histograms folder (two smoke seeds)."""
  import shutil
  fixture = os.path.join(os.path.dirname(__file__), "fixtures", "results")
  shutil.copytree(fixture, tmp_path / "results")
  for name in ("heads", "histograms"):
    study(name, "--report", "--out", str(tmp_path / "results"))
    directory, results, table = outputs(str(tmp_path / "results"), name)
    assert_png(os.path.join(directory, f"{name}.png"))
  _, heads, table = outputs(str(tmp_path / "results"), "heads")
  logs = [runs.read_log(str(tmp_path / "results" / "heads" / "runs" / base.RunSpec(
      "cartpole:swingup", "gaussian", seed).key)) for seed in (0, 1)]
  assert heads["cartpole:swingup/gaussian"]["final"] == [log["return_mean"][-1] for log in logs]
  assert "| cartpole:swingup | Gaussian | 2 |" in table
  _, histograms, table = outputs(str(tmp_path / "results"), "histograms")
  assert "at the bounds?" in table


def test_report_errors_say_what_to_do(tmp_path):
  result = study("heads", "--report", "--out", str(tmp_path), check=False)
  assert result.returncode == 2 and "holds no manifest.json" in result.stderr
  # A pointmass folder from before the study kept its grids: says how to remake it.
  import json
  folder = tmp_path / "pointmass"
  folder.mkdir()
  run = {"task": "pointmass:circles", "head": "bang_bang", "seed": 0, "variant": "base",
         "overrides": [], "budget": 250}
  (folder / "manifest.json").write_text(json.dumps({"smoke": True, "runs": [run]}))
  result = study("pointmass", "--report", "--out", str(tmp_path), check=False)
  assert result.returncode == 2 and "visits.json is missing" in result.stderr
  assert "without --report" in result.stderr


def test_algorithms_agents_selects_the_runs_and_other_studies_refuse_it(capsys):
  """--agents ppo sac: only their runs (so a study can share a runs folder with a sweep that
  trains MPO's); any other study refuses the flag before anything trains."""
  from bangbang_acme import studies
  specs = STUDIES["algorithms"].runs(base.Options(tasks=["cartpole:swingup"],
                                                  agents=["ppo", "sac"]))
  assert {spec.variant for spec, _ in specs} == {"ppo", "sac"} and len(specs) == 2 * 2 * 3
  everything = STUDIES["algorithms"].runs(base.Options(tasks=["cartpole:swingup"]))
  assert {spec.variant for spec, _ in everything} == {"ppo", "sac", "base"}
  assert studies.main(["heads", "--agents", "ppo", "--status"]) == 2
  assert "--agents selects the algorithms study's agents" in capsys.readouterr().err


def test_the_algorithms_studys_ppo_runs_are_configs_ppo_toml():
  from bangbang_acme.experiment import load_config
  study_ppo, = [spec for spec, _ in STUDIES["algorithms"].runs(base.Options(
      tasks=["cartpole:swingup"], agents=["ppo"], heads=["bang_bang"], seeds=[0]))]
  from_study = base.run_config(study_ppo, base.Options(), 1000)
  from_file = load_config(["configs/cartpole_swingup.toml", "configs/ppo.toml"], [],
                          policy="bang_bang", seed=0, num_env_steps=1000,
                          eval_every=from_study.eval_every)
  assert from_study.agent == "ppo" and tuple(from_study.network.policy_layer_sizes) == (64, 64)
  assert from_study.to_dict() == from_file.to_dict()


def test_penalty_bookkeeping_matches_the_wrappers():
  from bangbang_acme.environments import EnvironmentOptions, make_environment
  options = EnvironmentOptions(action_penalty=0.5, action_difference_penalty=0.3)
  penalised = make_environment("cartpole:swingup", seed=3, options=options)
  nominal = make_environment("cartpole:swingup", seed=3)
  penalised.reset(), nominal.reset()
  actions = np.random.default_rng(0).uniform(-1.5, 1.5, (40, 1))
  loss = sum(nominal.step(a).reward - penalised.step(a).reward for a in actions)
  assert loss == pytest.approx(penalties.penalty(options, actions))


def test_cloning_labels_are_the_nearest_atoms():
  from bangbang_acme import cloning, networks as networks_lib
  from bangbang_acme.heads import PolicyHead
  teacher = np.asarray([[0.4, -0.2], [0.6, 0.9], [-2.0, 0.05]])
  for head, expected in (("bang_off_bang", [[0, 0], [1, 1], [-1, 0]]),
                         ("bang_bang", [[1, -1], [1, 1], [-1, 1]]),
                         ("gaussian", [[0.4, -0.2], [0.6, 0.9], [-1.0, 0.05]])):
    networks = networks_lib.make_networks(-np.ones(2), np.ones(2), 3, PolicyHead.parse(head),
                                          policy_layer_sizes=(4,), critic_layer_sizes=(4,))
    np.testing.assert_allclose(cloning.labels(teacher, networks), expected, rtol=1e-6)


def test_a_student_cloned_with_other_settings_is_cloned_again(tmp_path):
  """Walker's students take more DAgger iterations than the default: a cached student of the
  old setting must not be reused (nor drawn beside the new ones)."""
  from bangbang_acme.studies import distillation
  options = type("Options", (), {"smoke": False})()
  walker = distillation.settings(options, "walker:walk")
  cartpole = distillation.settings(options, "cartpole:swingup")
  assert walker.iterations == 60 and cartpole.iterations == 20
  path = str(tmp_path / "student-gaussian.json")
  assert not distillation.cached(path, walker)
  with open(path, "w") as f:
    json.dump({"head": "gaussian", "rows": [], "settings": dataclasses.asdict(cartpole)}, f)
  assert distillation.cached(path, cartpole) and not distillation.cached(path, walker)
  with open(path, "w") as f:
    f.write('{"head": "gauss')  # damaged: cloned again, not a traceback
  assert not distillation.cached(path, cartpole)


def test_curves_of_runs_evaluated_on_different_steps(tmp_path):
  """A run continued to a larger budget evaluates on another grid; seeds are then compared at
  the same env steps (interpolated), never index by index."""
  def run(name, steps, returns):
    os.makedirs(tmp_path / name / "logs")
    rows = "".join(f"{s},{r}\n" for s, r in zip(steps, returns))
    (tmp_path / name / "logs" / "evaluator.csv").write_text("env_steps,return_mean\n" + rows)
    return str(tmp_path / name)

  same = [run("a", [10, 20], [1.0, 2.0]), run("b", [10, 20], [3.0, 4.0])]
  steps, returns = base.curves(same)
  np.testing.assert_array_equal(steps, [10, 20])
  np.testing.assert_array_equal(returns, [[1, 2], [3, 4]])
  other = run("c", [5, 15, 25], [0.0, 10.0, 20.0])
  steps, returns = base.curves([same[0], other])
  np.testing.assert_array_equal(steps, [10, 15, 20])
  np.testing.assert_allclose(returns, [[1.0, 1.5, 2.0], [5.0, 10.0, 15.0]])


def test_the_physics_figure_has_a_row_per_task_nominal_first():
  """Each task's perturbed models sit in its row beside its nominal model; other curve studies
  keep three panels to a row."""
  physics = STUDIES["physics"]
  specs = [base.RunSpec(task, "bang_bang", 0, variant) for task, variant in (
      ("cartpole:swingup", "base"), ("cartpole:swingup", "phys-pole_mass"),
      ("walker:walk", "base"), ("walker:walk", "phys-torso_mass"), ("walker:walk", "phys-friction"),
      ("quadruped:run", "base"), ("quadruped:run", "phys-toe_friction"))]
  rows = physics.grid(physics.panels([(spec, None) for spec in specs]))
  assert [[label for label, _ in row] for row in rows] == [
      ["cartpole:swingup nominal", "cartpole:swingup pole_mass"],
      ["walker:walk nominal", "walker:walk torso_mass", "walker:walk friction"],
      ["quadruped:run nominal", "quadruped:run toe_friction"]]
  panels = STUDIES["heads"].panels([(base.RunSpec(task, "gaussian", 0), None) for task in (
      "cartpole:swingup", "finger:spin", "walker:walk", "quadruped:run")])
  assert [len(row) for row in STUDIES["heads"].grid(panels)] == [3, 1]


@pytest.mark.slow  # ~1-2 min; make test-all runs it
def test_cluster_scale_tasks_smoke(tmp_path):
  """humanoid:walk and dog:walk are one flag away: the protocol's cluster-scale budgets, here in
  smoke mode (tiny networks, 250 steps), through the study command with real MuJoCo."""
  out = str(tmp_path)
  study("heads", "--smoke", "--tasks", "humanoid:walk", "dog:walk", "--heads", "bang_bang",
        "--out", out, timeout=600)
  directory, results, table = outputs(out, "heads")
  assert sorted(results) == ["dog:walk/bang_bang", "humanoid:walk/bang_bang"]
  for task, dims in (("humanoid:walk", 21), ("dog:walk", 38)):
    run = os.path.join(out, "runs", base.RunSpec(task, "bang_bang", 0).key)
    assert runs.is_complete(run)
    config = runs.read_config(run)
    assert config.task == task
    trajectory, = runs.rollout(runs.load_run(run).make_environment(),
                               runs.policy(runs.load_run(run)), 1)
    assert trajectory.actions.shape[1] == dims
    assert set(np.unique(trajectory.actions)) <= {-1.0, 1.0}


def test_a_run_that_ends_before_its_budget_stops_the_study(tmp_path, monkeypatch):
  """A launcher stopped from outside exits 0 with its run incomplete: the study stops too (and
  says how to continue) instead of counting it finished and starting the next run."""
  started = []

  def command(options, config, directory, resume):
    started.append(directory)
    return [sys.executable, "-c", "pass"]  # exits 0, trains nothing
  monkeypatch.setattr(base, "run_command", command)
  options = base.Options(out=str(tmp_path), runner="distributed", parallel=1)
  specs = [base.RunSpec("cartpole:swingup", "bang_bang", seed) for seed in (0, 1)]
  todo = [(s, base.run_config(s, options, 1000), base.run_dir(options, s)) for s in specs]
  lines = []
  with pytest.raises(base.StudyInterrupted, match="ended before its budget"):
    base._train_in_processes(todo, options, lines.append)
  assert len(started) == 1 and not any(line.startswith("finished") for line in lines)


def test_until_starts_only_the_runs_expected_to_end_in_time(tmp_path, monkeypatch):
  """--until: each run, as it is about to start, is started only if its task's measured rate
  says it ends in time; the later ones that fit still start."""
  import time
  from bangbang_acme.studies import parse_until
  started = []

  def command(options, config, directory, resume):
    started.append(os.path.basename(directory))
    return [sys.executable, "-c", "raise SystemExit(3)"]  # fails at once: the next one starts
  monkeypatch.setattr(base, "run_command", command)
  options = base.Options(out=str(tmp_path), runner="distributed", parallel=1,
                         until=time.time() + 600)
  specs = [(base.RunSpec("cartpole:swingup", "gaussian", seed), budget)
           for seed, budget in enumerate((1000, 1_000_000, 2000))]
  logs = os.path.join(base.run_dir(options, specs[0][0]), "logs")  # 1000 env steps in 10 s
  os.makedirs(logs)
  with open(os.path.join(logs, "actor_0.csv"), "w") as f:
    f.write("env_steps,time\n1000,100.0\n2000,110.0\n")
  lines = []
  with pytest.raises(RuntimeError, match="runs failed"):
    base.train(specs, options, lines.append)
  assert started == [specs[0][0].key, specs[2][0].key]
  assert any(line.startswith(f"not starting {specs[1][0].key}: about 167 min at 100 env steps/s")
             for line in lines), lines
  started.clear()
  base.train(specs, dataclasses.replace(options, until=time.time() - 1), lines.append)
  assert started == []
  # A task with no rate known (no run of its domain, no probe) does not start.
  unknown = [(base.RunSpec("acrobot:swingup", "gaussian", 0), 1000)]
  base.train(unknown, options, lines.append)
  assert started == [] and "no rate known" in lines[-1]
  # A rate known only from the idle probe is scaled by the share of the machine free now.
  from bangbang_acme.studies import progress
  monkeypatch.setattr(progress, "probed_rates", lambda: {("finger:spin", "gaussian"): 100.0})
  monkeypatch.setattr(progress, "machine_share", lambda: 0.5)
  probed = [(base.RunSpec("finger:spin", "gaussian", 0), 40_000)]  # 400 s idle, 800 s at 1/2
  base.train(probed, options, lines.append)
  assert started == [] and lines[-1].startswith(
      "not starting finger_spin-gaussian-base-s0: about 13 min at 50 env steps/s (the idle "
      "probe's rate × 0.50"), lines[-1]
  monkeypatch.setattr(progress, "machine_share", lambda: 1.0)
  with pytest.raises(RuntimeError, match="runs failed"):
    base.train(probed, options, lines.append)
  assert started == [probed[0][0].key]
  assert 0 < parse_until("06:20") - time.time() <= 24 * 3600
  with pytest.raises(Exception, match="is not a time"):
    parse_until("6h")


def test_the_free_share_of_the_machine_reads_proc_stat(tmp_path):
  from bangbang_acme.studies import progress
  #                 user nice system idle iowait ...
  before, after = "cpu  100 0 100 800 0 0 0", "cpu  250 50 100 900 0 0 0"
  assert progress.cpu_busy(before, after) == pytest.approx(2 / 3)  # 200 of 300 jiffies busy
  assert progress.cpu_busy(before, before) == 0.0
  assert progress.machine_share(0.0, str(tmp_path / "no-such-file")) == 1.0
  share = progress.machine_share(0.2)  # this machine's own, whatever else runs
  assert 0.5 <= share <= 1.0


def test_a_committed_folder_that_is_not_there_is_a_clear_error(tmp_path):
  result = subprocess.run([sys.executable, "launch/run_study.py", "heads", "--status",
                           "--committed", str(tmp_path / "nowhere")], capture_output=True,
                          text=True)
  assert result.returncode == 2 and "is not a folder" in result.stderr


def test_the_study_command_takes_sigint_back_when_started_with_it_ignored(tmp_path):
  """bash starts background jobs with SIGINT ignored; the study must still stop on SIGINT."""
  import signal
  import time
  code = ("import signal, sys; signal.signal(signal.SIGINT, signal.SIG_IGN); "
          "from bangbang_acme import studies; "
          f"sys.exit(studies.main(['pendulum', '--smoke', '--out', {str(tmp_path)!r}]))")
  process = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
  time.sleep(8)
  process.send_signal(signal.SIGINT)
  _, stderr = process.communicate(timeout=120)
  assert process.returncode == 130, stderr[-2000:]
  assert "run the same command again" in stderr


def test_the_sweeps_until_means_what_until_means():
  """scripts/sweep.sh resolves BBA_SWEEP_UNTIL once for all its studies: HH:MM is its next
  occurrence, as `--until` reads it; before, a time past midnight was today's, already past,
  and the sweep started nothing."""
  import datetime
  from bangbang_acme.studies import parse_until
  sweep = os.path.join(os.path.dirname(__file__), "..", "scripts", "sweep.sh")

  def resolved(text):
    out = subprocess.run(["bash", sweep, "_until", text], capture_output=True, text=True)
    return out.returncode, out.stdout.strip(), out.stderr

  now = datetime.datetime.now()
  for delta in (-2, 3):  # a minute gone by today (so: tomorrow's) and one still to come
    hhmm = (now + datetime.timedelta(minutes=delta)).strftime("%H:%M")
    code, text, _ = resolved(hhmm)
    assert code == 0
    assert datetime.datetime.fromisoformat(text).timestamp() == parse_until(hhmm), (hhmm, text)
  assert resolved("2026-12-20T00:30")[1] == "2026-12-20T00:30:00"
  code, _, err = resolved("6h")
  assert code != 0 and "is not a time" in err
