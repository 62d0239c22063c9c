"""The whole program in one process (Launchpad's test_mt: every node a thread), with the
learner's run loop disabled and the learner stepped by hand through its Courier handle."""
import shutil
import tempfile

import launchpad as lp
from absl import flags
from absl.testing import absltest

from bangbang_acme import distributed
from bangbang_acme.experiment import load_config


class ProgramTest(absltest.TestCase):

  def setUp(self):
    super().setUp()
    if not flags.FLAGS.is_parsed():  # under pytest, not absltest.main
      flags.FLAGS.mark_as_parsed()

  def test_learner_driven_by_hand(self):
    config = load_config("configs/smoke.toml", [
        "environment.action_repeat=10", "replay.min_replay_size=20", "learner_log_seconds=0",
        "replay.samples_per_insert=2.0", "num_env_steps=1000000"])
    run_dir = tempfile.mkdtemp()
    self.addCleanup(shutil.rmtree, run_dir, ignore_errors=True)
    program = distributed.make_program(config, run_dir, num_actors=2)
    learner_node, = program.groups["learner"]
    learner_node.disable_run()
    learner = learner_node.create_handle()
    counter = program.groups["counter"][0].create_handle()
    lp.launch(program, launch_type=lp.LaunchType.TEST_MULTI_THREADING, test_case=self,
              serialize_py_nodes=False)
    learner, counter = learner.dereference(), counter.dereference()
    for _ in range(5):
      learner.step()  # blocks until the actors have filled replay to min_replay_size
    counts = counter.get_counts()
    self.assertEqual(counts["learner_steps"], 5)
    self.assertGreater(counts["env_steps"], 0)  # the actors' episodes reached the counter
    policy = learner.get_variables(["policy"])[0]
    self.assertIn("linear", policy)


if __name__ == "__main__":
  absltest.main()
