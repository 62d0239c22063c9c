"""Every study's smoke mode through the real command (`launch/run_study.py`, real MuJoCo, a real
in-process Reverb server), sharing one output folder the way studies share runs: `heads` trains,
`histograms` and `disturbances` analyse its runs. Then the run API and the video on those runs,
and an interrupted study that continues."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from bangbang_acme import checkpoint, runs
from bangbang_acme.studies import STUDIES, base
from study_commands import SMOKE, STUDY, assert_png, outputs, study


def test_heads_smoke(heads_smoke):
  out, result = heads_smoke
  directory, results, table = outputs(out, "heads")
  assert_png(os.path.join(directory, "heads.png"))
  assert sorted(results) == [f"cartpole:swingup/{h}" for h in
                             ("bang_bang", "bang_off_bang", "gaussian")]
  for head in base.HEADS:
    spec = base.RunSpec("cartpole:swingup", head, 0)
    log = runs.read_log(os.path.join(out, "runs", spec.key))
    assert results[f"cartpole:swingup/{head}"]["final"] == [log["return_mean"][-1]]
    assert runs.is_complete(os.path.join(out, "runs", spec.key))
  assert "SMOKE" in table and "| cartpole:swingup | Bang-Bang | 1 |" in table
  assert "training 3 run(s)" in result.stdout
  # A second time nothing trains: the complete runs are reused.
  again = study("heads", *SMOKE, "--out", out)
  assert "training" not in again.stdout and "analysing 3 run(s)" in again.stdout
  # The study folder carries the data its figure is drawn from, and the commit of each run.
  with open(os.path.join(directory, "manifest.json")) as f:
    manifest = json.load(f)
  assert manifest["smoke"] and len(manifest["runs"]) == 3
  for entry in manifest["runs"]:
    data = os.path.join(directory, "runs", entry["key"])
    assert os.path.exists(os.path.join(data, "config.json"))
    assert runs.read_log(data)["return_mean"].size == 1
    assert entry["commits"] and entry["runner"] == "local"
  status = study("heads", *SMOKE, "--out", out, "--status")
  assert "3/3 runs done" in status.stdout and status.stdout.count(" done") == 4


def test_heads_report_redraws_from_the_folder_alone(out, tmp_path):
  """--report on a copy of the study folder, with the runs it came from out of reach: the same
  table, a new figure."""
  import shutil
  copy = tmp_path / "results"
  shutil.copytree(os.path.join(out, "heads"), copy / "heads")
  os.remove(copy / "heads" / "heads.png")
  with open(copy / "heads" / "table.md") as f:
    table = f.read()
  result = study("heads", "--report", "--out", str(copy))
  assert "redrew" in result.stdout and "training" not in result.stdout
  assert_png(str(copy / "heads" / "heads.png"))
  with open(copy / "heads" / "table.md") as f:
    assert f.read() == table


def test_histograms_smoke(out):
  study("histograms", *SMOKE, "--out", out)
  directory, results, table = outputs(out, "histograms")
  assert_png(os.path.join(directory, "histograms.png"))
  for head in base.HEADS:
    entry = results[base.RunSpec("cartpole:swingup", head, 0).key]
    counts = np.asarray(entry["counts"])
    assert len(counts) == 11 and counts.sum() == entry["steps"] * entry["action_dims"] == 1000
    # |a| > 0.9 lies inside the outermost bins ([-1, -0.82) and (0.82, 1]).
    assert entry["saturated"] <= (counts[0] + counts[-1]) / counts.sum() + 1e-9
  bang_bang = np.asarray(results[base.RunSpec("cartpole:swingup", "bang_bang", 0).key]["counts"])
  assert bang_bang[1:-1].sum() == 0  # the greedy Bernoulli policy only ever picks ±1
  assert "share within 0.1 of a bound" in table and "at the bounds?" in table


@pytest.mark.slow  # ~20 s; make test-all runs it
def test_disturbances_smoke(out):
  study("disturbances", *SMOKE, "--out", out, "--episodes", "2")
  directory, results, table = outputs(out, "disturbances")
  assert_png(os.path.join(directory, "disturbances.png"))
  names = ["none", "control frequency", "noise", "delay", "stuck", "dropped"]
  for head in base.HEADS:
    entry = results[base.RunSpec("cartpole:swingup", head, 0).key]
    assert sorted(entry["returns"]) == sorted(names)
    assert all(len(r) == 2 for r in entry["returns"].values())
    # The undisturbed evaluation repeats the baseline's seeds: its relative return is exactly 1.
    assert results[f"cartpole:swingup/{head}/relative"]["none"] == [1.0]
  assert "| cartpole:swingup | Gaussian | 1 | 1.00 |" in table
  assert_redraws(directory, "disturbances", table)
  # Rollouts of an unchanged run's checkpoint are not redone at the same settings; new
  # settings redo them.
  data = os.path.join(directory, "runs", base.RunSpec("cartpole:swingup", "gaussian", 0).key,
                      "transfer.json")
  written = os.stat(data).st_mtime_ns
  study("disturbances", *SMOKE, "--out", out, "--episodes", "2")
  assert os.stat(data).st_mtime_ns == written
  study("disturbances", *SMOKE, "--out", out, "--episodes", "1")
  with open(data) as f:
    assert json.load(f)["episodes"] == 1


def assert_redraws(directory, name, table):
  """--report on a copy of the study folder alone (its runs out of reach) writes the same
  table and a new figure."""
  import shutil
  import tempfile
  with tempfile.TemporaryDirectory() as tmp:
    shutil.copytree(directory, os.path.join(tmp, name))
    os.remove(os.path.join(tmp, name, f"{name}.png"))
    study(name, "--report", "--out", tmp)
    assert_png(os.path.join(tmp, name, f"{name}.png"))
    with open(os.path.join(tmp, name, "table.md")) as f:
      assert f.read() == table


def test_physics_transfer_smoke(out):
  study("physics_transfer", *SMOKE, "--out", out, "--episodes", "1")
  directory, results, table = outputs(out, "physics_transfer")
  assert_png(os.path.join(directory, "physics_transfer.png"))
  for head in base.HEADS:
    relative = results[f"cartpole:swingup/{head}/relative"]
    assert sorted(relative) == ["none", "pole_length", "pole_mass", "slider_damping"]
    assert relative["none"] == [1.0]
  assert "| task | head | seeds | none | pole_mass | pole_length | slider_damping |" in table
  assert_redraws(directory, "physics_transfer", table)


@pytest.mark.slow  # ~30-60 s; make test-all runs it
def test_penalties_smoke(out):
  study("penalties", *SMOKE, "--heads", "bang_bang", "--out", out)
  directory, results, table = outputs(out, "penalties")
  assert_png(os.path.join(directory, "penalties.png"))
  # Bang-bang's |a| = 1 always: the quadratic penalty is 0.5 per physics step, 250 agent steps
  # x action repeat 4 per episode.
  quadratic = results[base.RunSpec("cartpole:swingup", "bang_bang", 0, "pen-quadratic").key]
  assert quadratic["saturated"] == 1.0
  assert np.allclose(np.subtract(quadratic["nominal"], quadratic["penalised"]), 0.5 * 1000)
  # The transfer is on the nominal return; its undisturbed condition repeats the rollout.
  assert quadratic["transfer"]["none"] == quadratic["nominal"]
  assert sorted(quadratic["transfer"]) == sorted(
      ["none", "control frequency", "noise", "delay", "stuck", "dropped"])
  assert np.abs(quadratic["mean_actions"]).min() == 1.0 and len(quadratic["mean_actions"]) == 250
  plain = results[base.RunSpec("cartpole:swingup", "bang_bang", 0).key]
  assert plain["nominal"] == plain["penalised"]
  assert {"cartpole:swingup/bang_bang/none", "cartpole:swingup/bang_bang/both"} <= set(results)
  assert results["cartpole:swingup/bang_bang/none"]["relative"]["none"] == [1.0]
  assert_redraws(directory, "penalties", table)


@pytest.mark.slow  # ~40 s; make test-all runs it
def test_physics_trains_under_each_perturbed_model(out):
  """The paper's experiment: runs trained on each perturbed cartpole, beside the nominal run
  (the heads study's), each run's config naming its model; --report redraws it."""
  study("physics", *SMOKE, "--heads", "bang_bang", "--out", out)
  directory, results, table = outputs(out, "physics")
  assert_png(os.path.join(directory, "physics.png"))
  assert set(results) == {f"cartpole:swingup {m}/bang_bang" for m in
                          ("nominal", "pole_mass", "pole_length", "slider_damping")}
  for setting in ("pole_mass", "pole_length", "slider_damping"):
    run = os.path.join(out, "runs", base.RunSpec("cartpole:swingup", "bang_bang", 0,
                                                 f"phys-{setting}").key)
    assert runs.read_config(run).environment.physics == setting and runs.is_complete(run)
  nominal = os.path.join(out, "runs", base.RunSpec("cartpole:swingup", "bang_bang", 0).key)
  assert runs.read_config(nominal).environment.physics == ""
  study("physics", "--report", "--out", out)


@pytest.mark.slow  # ~45 s; make test-all runs it
def test_algorithms_trains_each_agent_per_head_and_reuses_mpo_heads_runs(out):
  """PPO, SAC and MPO x Gaussian and bang-bang: each run's config names its agent, MPO's runs
  are the heads study's (the same directories), PPO's budget is 5x the protocol's unless a
  budget is given; --report redraws the figure."""
  study("algorithms", *SMOKE, "--out", out)
  directory, results, table = outputs(out, "algorithms")
  assert_png(os.path.join(directory, "algorithms.png"))
  assert set(results) == {f"cartpole:swingup/{a}/{h}" for a in ("ppo", "sac", "mpo")
                          for h in ("gaussian", "bang_bang")}
  for agent in ("ppo", "sac"):
    run = os.path.join(out, "runs", base.RunSpec("cartpole:swingup", "bang_bang", 0, agent).key)
    assert runs.read_config(run).agent == agent and runs.is_complete(run)
  mpo = os.path.join(out, "runs", base.RunSpec("cartpole:swingup", "bang_bang", 0).key)
  assert runs.read_config(mpo).agent == "mpo"
  budgets = {(spec.variant, spec.head): b for spec, b in
             STUDIES["algorithms"].runs(base.Options(tasks=["cartpole:swingup"]))}
  assert budgets[("ppo", "gaussian")] == 5 * budgets[("base", "gaussian")]
  assert budgets[("sac", "gaussian")] == budgets[("base", "gaussian")]
  study("algorithms", "--report", "--out", out)


@pytest.mark.slow  # ~20 s; make test-all runs it
def test_sparse_smoke(out):
  study("sparse", *SMOKE, "--heads", "bang_bang", "--out", out)
  directory, results, table = outputs(out, "sparse")
  assert_png(os.path.join(directory, "sparse.png"))
  assert set(results) == {"cartpole dense/bang_bang", "cartpole sparse/bang_bang",
                          "cartpole sparse + cost/bang_bang"}
  sparse_run = os.path.join(out, "runs", base.RunSpec("cartpole:swingup_sparse", "bang_bang",
                                                      0).key)
  assert runs.read_config(sparse_run).task == "cartpole:swingup_sparse"
  # swingup_sparse pays 0 or 1 a step: one evaluation episode's return is a whole number.
  final, = results["cartpole sparse/bang_bang"]["final"]
  assert final == int(final) and 0 <= final <= 1000


@pytest.mark.slow  # ~30-60 s; make test-all runs it
def test_pendulum_smoke(out):
  study("pendulum", "--smoke", "--heads", "bang_bang", "--out", out)
  directory, results, table = outputs(out, "pendulum")
  assert_png(os.path.join(directory, "pendulum.png"))
  for cost in ("MS", "MF", "ME"):
    assert results[cost]["residual"] < results["tolerance"]
    assert results[cost]["shares"]["bang_bang"]["extreme"] == 1.0  # greedy Bernoulli: ±1 only
    assert len(results[cost]["final"]["bang_bang"]) == 1
  # Value iteration at the study's action repeat: bang-bang under MS; MF adds zeros, ME
  # intermediate actions.
  vi = {cost: results[cost]["shares"]["VI"] for cost in ("MS", "MF", "ME")}
  assert vi["MS"]["extreme"] > 0.9
  assert vi["MF"]["zero"] > vi["MS"]["zero"] + 0.05
  assert vi["ME"]["interior"] > vi["MS"]["interior"] + 0.1
  assert "SMOKE" in table
  # --report redraws the same table from the folder alone (maps and value iteration included).
  import shutil
  copy = os.path.join(out, "copy")
  shutil.copytree(directory, os.path.join(copy, "pendulum"))
  os.remove(os.path.join(copy, "pendulum", "pendulum.png"))
  result = study("pendulum", "--report", "--out", copy)
  assert "training" not in result.stdout
  redrawn_directory, redrawn, redrawn_table = outputs(copy, "pendulum")
  assert_png(os.path.join(redrawn_directory, "pendulum.png"))
  assert redrawn_table == table and redrawn == results
  assert "| ME | value iteration |" in table


@pytest.mark.slow  # ~30-60 s; make test-all runs it
def test_pointmass_smoke(out):
  from bangbang_acme.environments import pointmass
  study("pointmass", "--smoke", "--heads", "bang_bang", "--out", out)
  directory, results, table = outputs(out, "pointmass")
  for task in ("explore", "circles"):
    assert_png(os.path.join(directory, f"pointmass-{task}.png"))
    for penalty in ("none", "quadratic"):
      for head in ("bang_bang",):
        entry = results[f"pointmass:{task}/{penalty}/{head}"]
        curve = np.asarray(entry["coverage"][0])
        assert curve[0] >= 0 and curve[-1] <= 1 and np.all(np.diff(curve) >= 0)
        variant = "base" if penalty == "none" else "cost"
        run = os.path.join(out, "runs", base.RunSpec(f"pointmass:{task}", head, 0, variant).key)
        visits, = pointmass.read_visits(run).values()
        assert curve[-1] == visits.coverage() > 0  # the run's own record, all of it counted
        assert entry["visits"] == [visits.steps] and visits.steps >= 1000  # 250 steps x 4
  assert "| pointmass:circles | quadratic | Bang-Bang | 1 |" in table
  # The folder keeps each run's grids; --report redraws the same table and numbers from it.
  import json
  import shutil
  kept = os.path.join(directory, "runs", base.RunSpec("pointmass:circles", "bang_bang", 0).key,
                      "visits.json")
  with open(kept) as f:
    grids = json.load(f)
  assert sum(map(sum, grids["late_density"])) <= sum(map(sum, grids["counts"]))
  copy = os.path.join(out, "copy")
  shutil.copytree(directory, os.path.join(copy, "pointmass"))
  result = study("pointmass", "--report", "--out", copy)
  assert "training" not in result.stdout
  _, redrawn, redrawn_table = outputs(copy, "pointmass")
  assert redrawn_table == table and redrawn == results


def test_cloning_smoke(out):
  study("cloning", *SMOKE, "--out", out)
  directory, results, table = outputs(out, "cloning")
  assert_png(os.path.join(directory, "cloning.png"))
  teacher = base.RunSpec("cartpole:swingup", "gaussian", 0).key
  for head in ("gaussian", "bang_bang"):
    rows = results[f"{teacher}/{head}"]["rows"]
    assert [r["labelled_steps"] for r in rows] == [250, 500]  # DAgger: the data aggregate
    assert all(np.isfinite(r["loss"]) for r in rows)
  assert "| cartpole:swingup | Bang-Bang | 1 |" in table
  # Students are kept in the study folder: a rerun analyses without cloning again, and
  # --report redraws from the folder alone.
  again = study("cloning", *SMOKE, "--out", out)
  assert "cloning cartpole" not in again.stdout
  assert_redraws(directory, "cloning", table)


def test_run_api_reproduces_the_final_evaluation(out):
  """load_run + policy + rollout on a run the single-process runner made: the greedy rollout on
  the evaluator's seed is the run's own (single) evaluation, to the last digit."""
  for head in base.HEADS:
    directory = os.path.join(out, "runs", base.RunSpec("cartpole:swingup", head, 0).key)
    run = runs.load_run(directory)
    assert run.config.policy == head and run.counts["env_steps"] == 250
    trajectory, = runs.rollout(run.make_environment(), runs.policy(run), 1)
    assert trajectory.observations.shape == (251, 5) and trajectory.actions.shape == (250, 1)
    assert trajectory.rewards.shape == (250,) and trajectory.finished
    assert trajectory.episode_return == pytest.approx(runs.read_log(directory)["return_mean"][-1],
                                                      rel=1e-6)
  with pytest.raises(FileNotFoundError, match="not a run directory"):
    runs.load_run(out)


def test_video(out, tmp_path):
  """MP4 by default (H.264, every frame), a GIF on request; with no backend that renders, the
  command tries OSMesa and then says what to install."""
  import imageio
  from PIL import Image
  directory = os.path.join(out, "runs", base.RunSpec("cartpole:swingup", "bang_bang", 0).key)
  video = [sys.executable, "-m", "bangbang_acme.video", directory]
  mp4 = str(tmp_path / "bb.mp4")
  result = subprocess.run(video + ["--out", mp4, "--every", "10"], capture_output=True,
                          text=True, timeout=120, env=dict(os.environ, MUJOCO_GL="egl"))
  assert result.returncode == 0, result.stderr[-2000:]
  reader = imageio.get_reader(mp4)
  assert reader.count_frames() == 25 and reader.get_meta_data()["size"] == (320, 240)
  assert reader.get_meta_data()["codec"] == "h264" and "MUJOCO_GL=egl" in result.stdout
  gif = str(tmp_path / "bb.gif")
  result = subprocess.run(video + ["--format", "gif", "--out", gif, "--every", "50"],
                          capture_output=True, text=True, timeout=120,
                          env=dict(os.environ, MUJOCO_GL="egl"))
  assert result.returncode == 0, result.stderr[-2000:]
  image = Image.open(gif)
  assert image.size == (320, 240) and image.n_frames == 5  # 250 steps, every 50th
  assert "return" in result.stdout
  # GLFW with no display cannot render: the command says so and runs again with OSMesa, which
  # either renders or fails with what to install. Nothing is written in the failing case.
  env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
  failed = subprocess.run(video + ["--out", str(tmp_path / "x.mp4")], capture_output=True,
                          text=True, timeout=120, env=dict(env, MUJOCO_GL="glfw"))
  assert "MUJOCO_GL=glfw cannot render" in failed.stderr
  assert "trying MUJOCO_GL=osmesa" in failed.stderr
  if failed.returncode != 0:
    assert failed.returncode == 2 and "tried glfw, osmesa" in failed.stderr
    assert "libosmesa6" in failed.stderr and not os.path.exists(tmp_path / "x.mp4")
  else:
    assert "MUJOCO_GL=osmesa" in failed.stdout
  missing = subprocess.run([sys.executable, "-m", "bangbang_acme.video", out], text=True,
                           capture_output=True, timeout=120)
  assert missing.returncode == 2 and "not a run directory" in missing.stderr


@pytest.mark.slow  # ~30-60 s; make test-all runs it
def test_interrupted_study_continues(out, interrupted):
  """Ctrl-C during training: exit 130 and the run's checkpoint; the same command again resumes
  that run (it does not start over) and finishes the study."""
  args = ["heads", "--smoke", "--tasks", "cartpole:swingup", "--heads", "gaussian", "--seeds", "7",
          "--num_env_steps", "1500", "--out", out]
  directory = os.path.join(out, "runs", base.RunSpec("cartpole:swingup", "gaussian", 7).key)
  code, stdout, stderr = interrupted(STUDY + args, os.path.join(directory, "logs", "actor.csv"),
                                     rows=2)
  assert code == 130, stderr[-3000:]
  assert "run the same command again" in stderr and "Traceback" not in stderr
  stopped = checkpoint.latest(os.path.join(directory, "checkpoints")).meta["counts"]["env_steps"]
  assert 500 <= stopped < 1500
  again = study(*args)
  assert "(resuming)" in again.stdout
  assert runs.is_complete(directory)


@pytest.mark.slow  # ~1 min; make test-all runs it
def test_a_sigint_to_a_parallel_study_alone_stops_its_runs(tmp_path, interrupted):
  """`kill -INT` of a study with --parallel 2 (its runs are processes of their own, and only the
  study gets the signal): the study forwards it, both runs stop with a checkpoint, exit 130;
  the same command again finishes both."""
  args = ["heads", "--smoke", "--tasks", "cartpole:swingup", "--heads", "gaussian", "bang_bang",
          "--seeds", "7", "--num_env_steps", "4000", "--parallel", "2", "--out", str(tmp_path)]
  directories = [os.path.join(tmp_path, "runs", base.RunSpec("cartpole:swingup", head, 7).key)
                 for head in ("gaussian", "bang_bang")]
  code, _, stderr = interrupted(STUDY + args, os.path.join(directories[0], "logs", "actor.csv"),
                                rows=2)
  assert code == 130, stderr[-3000:]
  assert "run the same command again" in stderr and "Traceback" not in stderr
  for directory in directories:
    assert not runs.is_complete(directory), directory
    assert checkpoint.latest(os.path.join(directory, "checkpoints")).meta["counts"]["env_steps"] > 0
  study(*args)
  assert all(runs.is_complete(directory) for directory in directories)


def test_bad_input_is_a_clear_error(out):
  for args, message in ((["nope"], "unknown study 'nope'"),
                        (["heads", "--tasks", "cartpole:flip"], "unknown task"),
                        (["heads", "--heads", "bang"], "unknown policy head")):
    result = study(*args, "--smoke", "--out", out, check=False)
    assert result.returncode == 2 and message in result.stderr, result.stderr[-2000:]
    assert "Traceback" not in result.stderr
