"""Distributions against closed-form values worked out by hand, with and without jit."""
import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bangbang_acme import distributions as dist

# Hand-computed references (natural log):
#   K=2 p=(1/4, 3/4): H = -(1/4 ln 1/4 + 3/4 ln 3/4) = 0.5623351446
#     KL(p || (1/2, 1/2)) = 1/4 ln(1/2) + 3/4 ln(3/2) = 0.1308120285
#   K=3 p=(0.2, 0.3, 0.5): H = 1.0296530140; KL(p || uniform) = ln 3 - H = 0.0689592146
#   K=5 p=(0.1, 0.2, 0.3, 0.2, 0.2): H = 0.2303 + 3(0.3219) + 0.3612 = 1.5571131
#     KL(p || uniform) = ln 5 - H = 0.0523248
CASES = [
    ([0.25, 0.75], 0.5623351446, 0.1308120285),
    ([0.2, 0.3, 0.5], 1.0296530140, 0.0689592146),
    ([0.1, 0.2, 0.3, 0.2, 0.2], 1.5571131, 0.0523248),
]


def categorical(probs, low=-1.0, high=1.0):
  probs = np.asarray(probs, np.float32)
  atoms = dist.make_atoms([low], [high], len(probs))
  return dist.FactorisedCategorical(jnp.log(probs)[None], jnp.asarray(atoms))


class TestCategorical(chex.TestCase):

  @chex.variants(with_jit=True, without_jit=True)
  def test_log_prob_entropy_kl(self):
    for probs, entropy, kl_uniform in CASES:
      k = len(probs)
      d = categorical(probs)
      uniform = categorical(np.full(k, 1.0 / k))
      atoms = np.linspace(-1, 1, k, dtype=np.float32)
      log_prob = self.variant(lambda d, a: d.log_prob(a))(d, jnp.asarray(atoms[:, None]))
      np.testing.assert_allclose(log_prob, np.log(probs), rtol=1e-5)
      np.testing.assert_allclose(self.variant(lambda d: d.entropy())(d), entropy, rtol=1e-5)
      np.testing.assert_allclose(self.variant(lambda p, q: p.kl_per_dim(q))(d, uniform),
                                 [kl_uniform], rtol=1e-4)
      np.testing.assert_allclose(d.kl_per_dim(d), [0.0], atol=1e-7)
      assert float(d.mode()[0]) == atoms[int(np.argmax(probs))]

  def test_two_point_kl(self):
    np.testing.assert_allclose(categorical([0.25, 0.75]).kl_per_dim(categorical([0.5, 0.5])),
                               [0.1308120285], rtol=1e-5)

  def test_atoms_in_action_units(self):
    np.testing.assert_array_equal(dist.make_atoms([-2.0], [4.0], 2), [[-2.0, 4.0]])
    np.testing.assert_array_equal(dist.make_atoms([-2.0], [4.0], 3), [[-2.0, 1.0, 4.0]])
    np.testing.assert_allclose(dist.make_atoms([0.0], [1.0], 5), [[0, 0.25, 0.5, 0.75, 1.0]])
    with pytest.raises(ValueError, match="at least 2 atoms"):
      dist.make_atoms([0.0], [1.0], 1)

  @chex.variants(with_jit=True, without_jit=True)
  def test_samples_are_atoms_and_round_trip(self):
    atoms = jnp.asarray(dist.make_atoms([-2.0, 0.0, -1.0], [2.0, 1.0, 1.0], 3))
    logits = jax.random.normal(jax.random.PRNGKey(0), (64, 3, 3))
    d = dist.FactorisedCategorical(logits, atoms)
    samples = self.variant(lambda d, k: d.sample(k))(d, jax.random.PRNGKey(1))
    index, is_atom = dist.atom_indices(samples, atoms)
    assert bool(jnp.all(is_atom))
    np.testing.assert_array_equal(jnp.take_along_axis(
        jnp.broadcast_to(atoms, (64, 3, 3)), index[..., None], -1)[..., 0], samples)
    expected = jnp.take_along_axis(jax.nn.log_softmax(logits), index[..., None], -1)[..., 0]
    np.testing.assert_allclose(d.log_prob_per_dim(samples), expected, rtol=1e-6)

  def test_sampling_frequencies_match_probabilities(self):
    d = categorical([0.1, 0.2, 0.3, 0.2, 0.2])
    samples = jax.vmap(d.sample)(jax.random.split(jax.random.PRNGKey(0), 20000))
    freq = [(np.asarray(samples) == a).mean() for a in np.linspace(-1, 1, 5)]
    np.testing.assert_allclose(freq, [0.1, 0.2, 0.3, 0.2, 0.2], atol=0.015)

  def test_non_atom_actions_are_rejected(self):
    d = categorical([0.5, 0.5])
    assert np.isnan(float(d.log_prob(jnp.array([0.3]))))
    with pytest.raises(ValueError, match="not atoms"):
      dist.check_atoms(np.array([[0.3]]), d.atoms)
    np.testing.assert_array_equal(dist.check_atoms(np.array([[1.0], [-1.0]]), d.atoms),
                                  [[1], [0]])

  def test_saturation(self):
    assert float(categorical([0.3, 0.7]).saturation()) == pytest.approx(1.0)
    np.testing.assert_allclose(categorical([0.2, 0.3, 0.5]).saturation(), 0.7, rtol=1e-6)
    np.testing.assert_allclose(categorical([0.1, 0.2, 0.3, 0.2, 0.2]).saturation(), 0.3,
                               rtol=1e-6)


class TestGaussian(chex.TestCase):

  @chex.variants(with_jit=True, without_jit=True)
  def test_closed_forms(self):
    p = dist.DiagonalGaussian(jnp.array([0.0]), jnp.array([1.0]))
    q = dist.DiagonalGaussian(jnp.array([1.0]), jnp.array([2.0]))
    # KL(N(0,1) || N(1,2^2)) = ln 2 + (1 + 1) / 8 - 1/2 = 0.4431471806
    np.testing.assert_allclose(self.variant(lambda p, q: p.kl_per_dim(q))(p, q), [0.4431471806],
                               rtol=1e-6)
    # log N(0; 0, 1) = -ln(2 pi)/2 = -0.9189385332; H(N(., 2^2)) = 1/2 + ln(2 pi)/2 + ln 2
    np.testing.assert_allclose(self.variant(lambda p: p.log_prob(jnp.zeros(1)))(p),
                               -0.9189385332, rtol=1e-6)
    np.testing.assert_allclose(self.variant(lambda q: q.entropy())(q), 2.1120857137, rtol=1e-6)
    np.testing.assert_allclose(p.kl_per_dim(p), [0.0], atol=1e-7)
    assert float(q.mode()[0]) == 1.0

  def test_log_prob_sums_dimensions_and_sampling_moments(self):
    d = dist.DiagonalGaussian(jnp.array([0.5, -1.0]), jnp.array([0.1, 2.0]))
    x = jnp.array([0.7, 0.0])
    expected = sum(-0.5 * ((xi - m) / s) ** 2 - np.log(s) - 0.5 * np.log(2 * np.pi)
                   for xi, m, s in zip([0.7, 0.0], [0.5, -1.0], [0.1, 2.0]))
    np.testing.assert_allclose(d.log_prob(x), expected, rtol=1e-6)
    samples = jax.vmap(d.sample)(jax.random.split(jax.random.PRNGKey(0), 20000))
    np.testing.assert_allclose(samples.mean(0), [0.5, -1.0], atol=0.04)
    np.testing.assert_allclose(samples.std(0), [0.1, 2.0], rtol=0.03)

  def test_saturation_and_out_of_bounds_penalty(self):
    centred = dist.DiagonalGaussian(jnp.zeros(1), jnp.full(1, 1e-3))
    pinned = dist.DiagonalGaussian(jnp.full(1, 5.0), jnp.full(1, 0.1))
    assert float(centred.saturation()) < 1e-6
    assert float(pinned.saturation()) == pytest.approx(1.0)
    # N(0, 1): P(|a| >= 9/11) = 2 (1 - Phi(0.8182)) = 0.41325
    wide = dist.DiagonalGaussian(jnp.zeros(1), jnp.ones(1))
    np.testing.assert_allclose(wide.saturation(), 0.41325, rtol=1e-3)
    np.testing.assert_allclose(
        dist.out_of_bounds_penalty(jnp.array([[0.5, 1.5], [-3.0, 0.0]])), [-0.25, -4.0])
