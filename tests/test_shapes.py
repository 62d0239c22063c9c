"""The losses check their documented shapes: a mis-shaped argument that broadcasting would turn
into a silently wrong loss raises, naming the function and the argument."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bangbang_acme import critic, shapes
from bangbang_acme.agents.mpo import losses as mpo
from bangbang_acme.agents.ppo import losses as ppo
from bangbang_acme.agents.sac import losses as sac


def test_check_binds_letters_across_arguments():
  sizes = shapes.check("f", a=(np.zeros((20, 8)), "N B"), b=(np.zeros(8), "B"),
                       c=(None, "B B"), d=(np.zeros((3, 2)), "* 2"), e=(np.float32(1), ""))
  assert sizes == {"N": 20, "B": 8}


@pytest.mark.parametrize("b, message", [
    (np.zeros((8, 1)), r"f: b has shape \[8, 1\], expected \[B=8\]"),
    (np.zeros(7), r"f: b has shape \[7\], expected \[B=8\]"),
])
def test_check_names_the_argument_and_both_shapes(b, message):
  with pytest.raises(ValueError, match=message):
    shapes.check("f", a=(np.zeros((20, 8)), "N B"), b=(b, "B"))


def test_check_literal_dimension():
  with pytest.raises(ValueError, match=r"expected \[\*, 2\]"):
    shapes.check("f", d=(np.zeros((3, 3)), "* 2"))


def test_e_step_refuses_a_column_mask():
  q = jnp.zeros((20, 8))
  mpo.e_step(q, 1.0, 0.1, mask=jnp.ones(8))
  with pytest.raises(ValueError, match="mpo.e_step: mask"):
    mpo.e_step(q, 1.0, 0.1, mask=jnp.ones((8, 1)))


def test_m_step_refuses_weights_of_other_states():
  with pytest.raises(ValueError, match=r"mpo.m_step: weights has shape \[20, 7\]"):
    mpo.m_step([], None, jnp.zeros((20, 8, 2)), jnp.zeros((20, 7)), {}, per_dim=True)


def test_sac_critic_loss_refuses_a_column_q():
  """[B, 1] against [B] would broadcast to [B, B]: a loss, but not the critic's."""
  q = jnp.zeros((8, 1))
  with pytest.raises(ValueError, match=r"sac.critic_loss: q1 has shape \[8, 1\]"):
    sac.critic_loss(q, q, jnp.zeros(8))


def test_retrace_and_gae_take_one_sequence():
  t = jnp.zeros(5)
  critic.retrace_targets(t, t, t, t, t, t, t, 0.95)
  with pytest.raises(ValueError, match="critic.off_policy_returns: discount_t"):
    critic.off_policy_returns(t, jnp.zeros(4), t, t, t)
  with pytest.raises(ValueError, match="ppo.gae: mask"):
    ppo.gae(t, t, t, jnp.ones((5, 1)), 0.99, 0.95)


def test_checks_run_at_trace_time_under_jit():
  """Inside jit the shapes are static: the check raises while tracing, and a correct call
  compiles and runs."""
  loss = jax.jit(lambda v, target, mask: ppo.value_loss(v, target, mask))
  assert float(loss(jnp.ones(4), jnp.zeros(4), jnp.ones(4))) == pytest.approx(0.5)
  with pytest.raises(ValueError, match="ppo.value_loss: mask"):
    loss(jnp.ones(4), jnp.zeros(4), jnp.ones(3))
