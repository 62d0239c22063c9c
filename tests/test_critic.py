"""Retrace and n-step targets against a plain Python loop and against rlax."""
import chex
import jax
import jax.numpy as jnp
import numpy as np
import rlax

from bangbang_acme import critic


def python_retrace(r, discount, q, v, c):
  """The recursion written out step by step, from the end of the sequence."""
  t_len = len(r)
  g = [0.0] * (t_len - 1)
  for t in reversed(range(t_len - 1)):
    bootstrap = v[t + 1]
    if t + 1 < t_len - 1:
      bootstrap += c[t + 1] * (g[t + 1] - q[t + 1])
    g[t] = r[t] + discount[t] * bootstrap
  return np.array(g)


def random_sequence(key, t=7):
  k = jax.random.split(key, 5)
  return (jax.random.normal(k[0], (t,)), 0.99 * (jax.random.uniform(k[1], (t,)) > 0.1),
          jax.random.normal(k[2], (t,)), jax.random.normal(k[3], (t,)),
          jax.random.uniform(k[4], (t,)))


class TestRetrace(chex.TestCase):

  @chex.variants(with_jit=True, without_jit=True)
  def test_matches_python_loop(self):
    for seed in range(5):
      r, discount, q, v, c = random_sequence(jax.random.PRNGKey(seed))
      ours = self.variant(critic.off_policy_returns)(r, discount, q, v, c)
      np.testing.assert_allclose(ours, python_retrace(*map(np.asarray, (r, discount, q, v, c))),
                                 rtol=1e-5, atol=1e-6)

  def test_matches_rlax_general_off_policy_returns(self):
    r, discount, q, v, c = random_sequence(jax.random.PRNGKey(7), t=9)
    ours = critic.off_policy_returns(r, discount, q, v, c)
    theirs = rlax.general_off_policy_returns_from_q_and_v(
        q_t=q[1:-1], v_t=v[1:], r_t=r[:-1], discount_t=discount[:-1], c_t=c[1:-1])
    np.testing.assert_allclose(ours, theirs, rtol=1e-5, atol=1e-6)

  def test_matches_rlax_retrace_on_discrete_actions(self):
    # A 1-D three-atom policy is a discrete action space: V = Σ_a π(a) Q(s, a) exactly.
    t_len, num_actions = 8, 3
    k = jax.random.split(jax.random.PRNGKey(3), 6)
    q_table = jax.random.normal(k[0], (t_len, num_actions))
    pi = jax.nn.softmax(jax.random.normal(k[1], (t_len, num_actions)))
    mu = jax.nn.softmax(jax.random.normal(k[2], (t_len, num_actions)))
    a = jax.random.randint(k[3], (t_len,), 0, num_actions)
    r = jax.random.normal(k[4], (t_len,))
    discount = jnp.full((t_len,), 0.99)
    pick = lambda x: jnp.take_along_axis(x, a[:, None], 1)[:, 0]
    ours = critic.retrace_targets(r, discount, pick(q_table), jnp.sum(pi * q_table, -1),
                                  jnp.log(pick(pi)), jnp.log(pick(mu)), jnp.ones(t_len), 0.95)
    error = rlax.retrace(q_table[:-1], q_table[1:], a[:-1], a[1:], r[:-1], discount[:-1],
                         pi[1:], pick(mu)[1:], 0.95, eps=0.0)
    np.testing.assert_allclose(ours, error + pick(q_table)[:-1], rtol=1e-5, atol=1e-6)

  def test_truncation_weights(self):
    c = critic.retrace_weights(jnp.log(jnp.array([0.5, 0.9, 0.1])),
                               jnp.log(jnp.array([0.25, 0.9, 0.4])), jnp.array([1, 1, 0.0]), 0.9)
    np.testing.assert_allclose(c, [0.9, 0.9, 0.0], rtol=1e-6)


def test_n_step_targets_and_episode_end():
  # Steps: three real transitions, the terminal's dummy step (mask 0), then zero padding.
  r = jnp.array([1.0, 2.0, 3.0, 0.0, 0.0])
  d = jnp.array([1.0, 1.0, 0.0, 0.0, 0.0]) * 0.9
  v = jnp.array([10.0, 20.0, 30.0, 40.0, 0.0])
  mask = jnp.array([1.0, 1.0, 1.0, 0.0, 0.0])
  g = critic.n_step_targets(r, d, v, mask)
  # G_2 = 3 (terminal), G_1 = 2 + 0.9·3, G_0 = 1 + 0.9·G_1; G_3 = 0 (dummy, masked later).
  np.testing.assert_allclose(g[:3], [1 + 0.9 * (2 + 0.9 * 3), 2 + 0.9 * 3, 3.0], rtol=1e-6)
  # A time-limit end (discount 1 at the last real step) bootstraps from V at the final
  # observation and does not trace through the dummy step.
  d_trunc = jnp.array([1.0, 1.0, 1.0, 0.0, 0.0]) * 0.9
  g = critic.n_step_targets(r, d_trunc, v, mask)
  np.testing.assert_allclose(g[2], 3 + 0.9 * 40.0, rtol=1e-6)
  retrace = critic.retrace_targets(r, d_trunc, v + 5.0, v, jnp.zeros(5), jnp.zeros(5), mask, 1.0)
  np.testing.assert_allclose(retrace[2], 3 + 0.9 * 40.0, rtol=1e-6)
