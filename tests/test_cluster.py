"""A study on a Ray cluster (bangbang_acme/studies/cluster.py): two Ray nodes on this machine,
on loopback, one run on each; the second node is killed mid-run, and the study still completes
with every run whole, the lost run resumed from its checkpoint on the node that is left."""
import os
import re
import subprocess
import sys
import time

import pytest

from bangbang_acme import checkpoint, runs
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.slow
def test_a_study_completes_on_ray_with_a_node_killed_mid_run(tmp_path):
  from ray.cluster_utils import Cluster  # the cluster extra, which make setup installs
  node_args = {"num_cpus": 1, "node_ip_address": "127.0.0.1", "object_store_memory": 80 << 20,
               "include_dashboard": False}
  cluster = Cluster(initialize_head=True, head_node_args=node_args)
  try:
    # The second node on a loopback address of its own: the driver attaches to the raylet at
    # its own address (the head's), as a driver on the head of a real cluster does.
    worker = cluster.add_node(**dict(node_args, node_ip_address="127.0.0.2"))
    cluster.wait_for_nodes()
    runs_dir = tmp_path / "runs"
    command = [sys.executable, "-m", "bangbang_acme.studies", "heads", "--smoke",
               "--tasks", "cartpole:swingup", "--heads", "gaussian", "bang_bang",
               "--seeds", "0", "--num_env_steps", "6000", "--checkpoint_minutes", "0.05",
               "--ray", cluster.address, "--ray_cpus", "1", "--runs_dir", str(runs_dir),
               "--out", str(tmp_path / "out")]
    study = subprocess.Popen(command, cwd=REPO, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True)
    # Both runs start, one per node (each node has the one CPU a run asks for); once the run
    # on the second node has a checkpoint, that node is killed.
    worker_id = worker.node_id
    deadline = time.time() + 400
    on_worker = None
    while on_worker is None:
      assert study.poll() is None and time.time() < deadline, study.communicate()[0]
      for log in runs_dir.glob("*.log"):
        run_dir = str(log)[:-len(".log")]
        if worker_id in log.read_text() and checkpoint.latest(
            os.path.join(run_dir, "checkpoints")) is not None:
          on_worker = run_dir
      time.sleep(0.5)
    cluster.remove_node(worker)
    output, _ = study.communicate(timeout=600)
    assert study.returncode == 0, output
  finally:
    cluster.shutdown()
  for run_dir in runs_dir.glob("cartpole_swingup-*-s0"):
    assert runs.is_complete(str(run_dir), 6000), run_dir
  attempts = re.findall(r"^--- .* Ray node (\w+)( \(resuming\))?$",
                        open(on_worker + ".log").read(), flags=re.M)
  assert len(attempts) == 2 and attempts[0][0] == worker_id, attempts
  assert attempts[1][0] != worker_id and attempts[1][1] == " (resuming)"
  second = open(on_worker + ".log").read().split("(resuming)", 1)[1]
  resumed = re.search(r"resumed from \S+ckpt-\d+\.npz at (\d+) env steps", second)
  assert resumed and int(resumed.group(1)) > 0, second  # from its checkpoint, not from zero
  assert (tmp_path / "out" / "heads").is_dir(), output
