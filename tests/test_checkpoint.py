"""Checkpoints are arrays plus JSON (no pickle): round trip, corruption, a mismatched template,
and files that would run code if unpickled."""
import io
import os
import pickle
import zipfile

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bangbang_acme import checkpoint, heads, networks as networks_lib
from bangbang_acme.agents.mpo import learning
from bangbang_acme.agents.mpo.config import MPOConfig


def training_state(head="bang_bang", sizes=(8, 8)):
  nets = networks_lib.make_networks(-np.ones(2), np.ones(2), 3, heads.parse(head),
                                    policy_layer_sizes=sizes, critic_layer_sizes=sizes)
  config = MPOConfig()
  return learning.init_training_state(nets, config, learning.make_optimizers(config),
                                      jax.random.PRNGKey(0))


def test_round_trip_is_bit_equal_and_json_meta_survives(tmp_path):
  state = training_state()
  meta = {"counts": {"env_steps": 10}, "actor": {"rng": {"state": 2**100 + 3}}, "config": {}}
  path = checkpoint.save(str(tmp_path), 7, {"learner": state}, meta)
  assert path.endswith("ckpt-000000000007.npz")
  saved = checkpoint.load(path)
  assert saved.meta == meta
  restored = saved.tree("learner", like=training_state())
  assert type(restored) is learning.TrainingState
  for a, b in zip(jax.tree_util.tree_leaves(state), jax.tree_util.tree_leaves(restored)):
    np.testing.assert_array_equal(np.asarray(a), b)
    assert np.asarray(a).dtype == b.dtype
  # A plain npz: numpy opens it without pickle.
  with np.load(path, allow_pickle=False) as npz:
    assert "manifest.json" in npz.files and len(npz.files) > 10


def test_keeps_the_newest_three(tmp_path):
  for step in range(5):
    checkpoint.save(str(tmp_path), step, {"x": {"a": jnp.ones(2) * step}}, {})
  assert sorted(os.listdir(tmp_path)) == [f"ckpt-{s:012d}.npz" for s in (2, 3, 4)]
  assert float(checkpoint.latest(str(tmp_path)).flat("x")["['a']"][0]) == 4.0


@pytest.mark.parametrize("offset", [0, 50, 200, -30])
def test_a_flipped_byte_anywhere_is_reported_as_corrupt(tmp_path, offset):
  path = checkpoint.save(str(tmp_path), 1, {"learner": training_state()}, {"k": 1})
  data = bytearray(open(path, "rb").read())
  data[offset] ^= 0xFF
  open(path, "wb").write(bytes(data))
  with pytest.raises(checkpoint.CheckpointError, match="corrupt"):
    checkpoint.load(path)


def test_a_template_of_another_head_is_refused(tmp_path):
  path = checkpoint.save(str(tmp_path), 1, {"learner": training_state("bang_bang")}, {})
  with pytest.raises(checkpoint.CheckpointError, match="does not match this run"):
    checkpoint.load(path).tree("learner", like=training_state("gaussian"))
  with pytest.raises(checkpoint.CheckpointError, match="does not match this run"):
    checkpoint.load(path).tree("learner", like=training_state(sizes=(8, 16)))


class _Boom:
  def __reduce__(self):
    return (os.system, ("touch " + _Boom.marker,))


def test_files_that_would_run_code_are_never_unpickled(tmp_path):
  _Boom.marker = str(tmp_path / "ran")
  # An old-style pickle checkpoint: refused by name, not opened.
  old = tmp_path / "ckpt-000000000001.pkl"
  old.write_bytes(pickle.dumps(_Boom()))
  with pytest.raises(checkpoint.CheckpointError, match="unpickling runs code"):
    checkpoint.load(str(old))
  # An npz whose "array" is a pickled object, with a manifest that names it.
  buffer = io.BytesIO()
  with zipfile.ZipFile(buffer, "w") as archive:
    payload = io.BytesIO()
    np.save(payload, np.array([_Boom()], dtype=object), allow_pickle=True)
    archive.writestr("learner/00000.npy", payload.getvalue())
    import hashlib, json
    archive.writestr("manifest.json", json.dumps({
        "format": checkpoint.FORMAT, "version": checkpoint.VERSION, "meta": {},
        "trees": {"learner": [[".x", "learner/00000.npy", [1], "|O",
                               hashlib.sha256(payload.getvalue()).hexdigest()]]}}))
  evil = tmp_path / "ckpt-000000000002.npz"
  evil.write_bytes(buffer.getvalue())
  with pytest.raises(checkpoint.CheckpointError, match="corrupt"):
    checkpoint.load(str(evil))
  with pytest.raises(checkpoint.CheckpointError, match="no checkpoint in"):
    checkpoint.latest(str(tmp_path))
  assert not os.path.exists(_Boom.marker)


def test_a_run_saved_before_a_config_key_existed_resumes(tmp_path):
  """A checkpoint whose config lacks a key added since (its default keeps the old behaviour)
  resumes; a real change of the experiment is still refused."""
  import numpy as np
  from bangbang_acme import checkpoint, runs
  from bangbang_acme.experiment import load_config
  config = load_config("configs/smoke.toml")
  run_dir = str(tmp_path / "run")
  runs.prepare_run_dir(config, run_dir, resume=False)
  old = config.to_dict()
  del old["eval_sampled_episodes"]  # as written before that key existed
  checkpoint.save(os.path.join(run_dir, "checkpoints"), 5, {"learner": {"w": np.zeros(2)}},
                  {"runner": "local", "config": old, "counts": {"env_steps": 10}})
  saved = runs.prepare_run_dir(config, run_dir, resume=True)
  assert saved.meta["counts"]["env_steps"] == 10
  with pytest.raises(checkpoint.CheckpointError, match="different config"):
    runs.prepare_run_dir(load_config("configs/smoke.toml", ["seed=4"]), run_dir, resume=True)


def test_a_run_resumes_when_only_another_agents_section_changed(tmp_path):
  """An MPO run resumes after a PPO default changed (the sections of agents it does not train
  are not its config); a change to its own agent's section is refused, and named."""
  import numpy as np
  from bangbang_acme import checkpoint, runs
  from bangbang_acme.experiment import load_config
  config = load_config("configs/smoke.toml")
  assert config.agent == "mpo"
  run_dir = str(tmp_path / "run")
  runs.prepare_run_dir(config, run_dir, resume=False)
  old = config.to_dict()
  old["ppo"] = dict(old["ppo"], kl_threshold=0.015)  # another agent's default, since changed
  checkpoint.save(os.path.join(run_dir, "checkpoints"), 5, {"learner": {"w": np.zeros(2)}},
                  {"runner": "local", "config": old, "counts": {"env_steps": 10}})
  saved = runs.prepare_run_dir(config, run_dir, resume=True)
  assert saved.meta["counts"]["env_steps"] == 10
  own = load_config("configs/smoke.toml", ["mpo.num_samples=7"])
  with pytest.raises(checkpoint.CheckpointError, match=r"different config \(mpo differ\)"):
    runs.prepare_run_dir(own, run_dir, resume=True)


def test_trim_logs_drops_the_rows_past_the_resumed_counts(tmp_path):
  """A run resumed from a checkpoint older than its logs (killed after it) drops the rows of
  the lost stretch: env steps for actors and the evaluator, learner steps for the learner,
  and a torn last row; logs without the column and the rows at the counts stay."""
  from bangbang_acme import runs
  logs = tmp_path / "logs"
  logs.mkdir()
  (logs / "actor_0.csv").write_text("env_steps,time\n1000,1\n2000,2\n3000,3\n30")
  (logs / "evaluator.csv").write_text("env_steps,learner_steps,return_mean,time\n"
                                      "2000,50,1,1\n4000,90,2,2\n")
  (logs / "learner.csv").write_text("learner_steps,loss,time\n40,1,1\n50,1,2\n60,1,3\n")
  (logs / "other.csv").write_text("a,b\n1,2\n")
  dropped = runs.trim_logs(str(tmp_path), env_steps=2000, learner_steps=50)
  assert dropped == {"actor_0.csv": 2, "evaluator.csv": 1, "learner.csv": 1}
  assert (logs / "actor_0.csv").read_text() == "env_steps,time\n1000,1\n2000,2\n"
  assert (logs / "evaluator.csv").read_text().splitlines()[-1] == "2000,50,1,1"
  assert (logs / "learner.csv").read_text().splitlines()[-1] == "50,1,2"
  assert (logs / "other.csv").read_text() == "a,b\n1,2\n"
  assert runs.trim_logs(str(tmp_path), env_steps=2000, learner_steps=50) == {}
  assert runs.trim_logs(str(tmp_path / "nowhere"), 0, 0) == {}
