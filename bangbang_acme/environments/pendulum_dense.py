"""`pendulum:swingup_dense`: the pendulum swing-up with a dense reward, the setting of the paper's
pendulum study (appendix "Optimal policy under varying action cost": "dense reward function").
dm_control's swing-up pays 1 only within 8 degrees of upright; here every step pays its
uprightness r = (cos θ + 1)/2, dm_control's own shaping term for the cartpole's pole. The paper
does not give its dense reward; this is the one `pendulum.reward(dense=True)` solves."""
from __future__ import annotations

from dm_control.rl import control
from dm_control.suite import pendulum

TASKS = ("swingup_dense",)


class DenseSwingUp(pendulum.SwingUp):
  """pendulum.SwingUp whose reward is the pole's uprightness instead of an 8 degree indicator."""

  def get_reward(self, physics):
    return float((physics.pole_vertical() + 1) / 2)


def load(name: str, random=None):
  if name not in TASKS:
    raise ValueError(f"unknown pendulum task {name!r} of this project; valid: {TASKS}")
  physics = pendulum.Physics.from_xml_string(*pendulum.get_model_and_assets())
  return control.Environment(physics, DenseSwingUp(random=random),
                             time_limit=pendulum._DEFAULT_TIME_LIMIT)
