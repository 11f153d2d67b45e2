import jax
import jax.numpy as jnp
import numpy as np
import pytest

from amppi.distributions import GammaParams, gamma_shape_rate, sample_theta


def test_shape_rate_matches_paper():
    alpha, beta = gamma_shape_rate(GammaParams(jnp.array([2.0, 0.3]), jnp.array([0.5, 0.01])))
    np.testing.assert_allclose(alpha, [16.0, 900.0], rtol=1e-5)
    np.testing.assert_allclose(beta, [8.0, 3000.0], rtol=1e-5)


def test_samples_have_the_requested_mean_and_std():
    psi = GammaParams(jnp.array([1.0, 0.6, 30.0]), jnp.array([0.1, 0.03, 0.6]))
    theta = sample_theta(jax.random.key(0), psi, 200_000)
    assert theta.shape == (200_000, 3)
    assert bool(jnp.all(theta > 0))
    np.testing.assert_allclose(theta.mean(0), psi.mean, rtol=2e-3)
    np.testing.assert_allclose(theta.std(0), psi.std, rtol=2e-2)


def test_sampling_is_reparameterised():
    def mean_sample(mean):
        return sample_theta(jax.random.key(1), GammaParams(mean, jnp.array([0.1])), 4096).mean()

    grad = jax.grad(mean_sample)(jnp.array([1.0]))
    np.testing.assert_allclose(grad, 1.0, atol=0.05)


@pytest.mark.parametrize(
    ("mean", "std", "message"),
    [
        ([0.0], [0.1], r"mean\[0\] must be finite and > 0"),
        ([1.0, -1.0], [0.1, 0.1], r"mean\[1\]"),
        ([1.0], [0.0], r"std\[0\]"),
        ([1.0], [-0.5], r"std\[0\]"),
        ([1.0], [float("nan")], r"std\[0\]"),
        ([1.0, 2.0], [0.1], "2 entries but std has 1"),
    ],
)
def test_validation(mean, std, message):
    with pytest.raises(ValueError, match=message):
        GammaParams.create(mean, std)


@pytest.mark.parametrize("alpha", [0.3, 1.0, 25.0, 1e4])
def test_marsaglia_tsang_draws_follow_the_gamma_distribution(alpha):
    """One-sample KS against scipy's Gamma CDF, 20000 draws from a fixed key, two
    proposals per draw (so the retry loop runs): the test is deterministic and fails
    when the sampler's distribution is off by more than KS resolves at this size."""
    from scipy.stats import gamma as scipy_gamma
    from scipy.stats import kstest

    from amppi.distributions import standard_gamma_mt

    draws = standard_gamma_mt(jax.random.key(3), jnp.array([alpha]), (20000, 1), proposals=2)
    assert draws.shape == (20000, 1) and bool(jnp.all(draws > 0))
    assert kstest(np.asarray(draws, np.float64)[:, 0], scipy_gamma(alpha).cdf).pvalue > 1e-3


def test_theta_sampler_is_a_controller_option_and_refuses_unknown_names():
    psi = GammaParams(jnp.array([1.0, 2.0]), jnp.array([0.1, 0.5]))
    theta = sample_theta(jax.random.key(0), psi, 5000, "marsaglia-tsang")
    np.testing.assert_allclose(theta.mean(0), psi.mean, rtol=0.03)
    np.testing.assert_allclose(theta.std(0), psi.std, rtol=0.06)
    with pytest.raises(ValueError, match="sampler must be one of"):
        sample_theta(jax.random.key(0), psi, 5, "numpy")
    from amppi.control import MPPIConfig

    with pytest.raises(ValueError, match="theta_sampler"):
        MPPIConfig(4, 3, (-1.0,), (1.0,), theta_sampler="numpy")
