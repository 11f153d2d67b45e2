"""TPE: Parzen density math against SciPy, the quantile split, and asks near good points."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from amppi.optim.base import Observations
from amppi.optim.tpe import (
    PRIOR_MEAN,
    PRIOR_STD,
    bandwidth,
    make_tpe,
    parzen_log_pdf,
    sample_parzen,
    split,
    truncated_normal_log_pdf,
)
from tests.optim.conftest import observations

# One optimiser for the ask tests, so that they share a compilation.
_CAPACITY = 40
_ASK = jax.jit(make_tpe(1, _CAPACITY, num_initial=5).ask)


def test_truncated_normal_matches_scipy():
    x = np.array([0.0, 0.05, 0.5, 0.93, 1.0, 0.02])
    mean = np.array([0.1, 0.9, 0.5, -0.3, 1.4, -0.3])
    std = np.array([0.05, 0.2, 1.0, 0.3, 0.1, 0.04])  # the last: both bounds far in a tail
    expected = stats.truncnorm.logpdf(x, -mean / std, (1 - mean) / std, loc=mean, scale=std)
    got = jax.jit(truncated_normal_log_pdf)(jnp.asarray(x), jnp.asarray(mean), jnp.asarray(std))
    np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-4)


def test_parzen_log_pdf_is_the_mixture_and_integrates_to_one():
    centres = np.array([[0.2, 0.7], [0.6, 0.1], [0.0, 0.0]])
    members = np.array([True, True, False])  # the third row is not in the group
    x = np.array([[0.25, 0.65], [0.9, 0.9]])
    width = float(bandwidth(jnp.asarray(2.0), 2))
    np.testing.assert_allclose(width, 0.2 * 2 ** (-1 / 6), rtol=1e-6)

    def kernel(point, mean, std):
        a, b = -mean / std, (1 - mean) / std
        return np.prod(stats.truncnorm.pdf(point, a, b, loc=mean, scale=std))

    prior_weight = 0.5
    log_density = jax.jit(parzen_log_pdf, static_argnums=3)
    expected = [
        (
            kernel(p, centres[0], width)
            + kernel(p, centres[1], width)
            + prior_weight * kernel(p, np.full(2, PRIOR_MEAN), PRIOR_STD)
        )
        / (2 + prior_weight)
        for p in x
    ]
    got = log_density(jnp.asarray(x), jnp.asarray(centres), jnp.asarray(members), prior_weight)
    np.testing.assert_allclose(np.exp(got), expected, rtol=1e-4)

    grid = (np.arange(100) + 0.5) / 100
    mesh = np.stack(np.meshgrid(grid, grid), -1).reshape(-1, 2)
    density = np.exp(log_density(jnp.asarray(mesh), jnp.asarray(centres), members, 1.0))
    np.testing.assert_allclose(density.mean(), 1.0, rtol=5e-3)


def test_sample_parzen_follows_the_estimator():
    centres = jnp.array([[0.2], [0.8], [0.5]])
    members = jnp.array([True, False, False])
    sample = jax.jit(sample_parzen, static_argnums=(1, 4))
    samples = sample(jax.random.key(0), 20_000, centres, members, 1e-6)
    assert samples.shape == (20_000, 1)
    assert bool(jnp.all((samples >= 0) & (samples <= 1)))
    width = float(bandwidth(jnp.asarray(1.0), 1))
    expected = stats.truncnorm.mean(-0.2 / width, 0.8 / width, loc=0.2, scale=width)
    np.testing.assert_allclose(float(samples.mean()), expected, atol=5e-3)


def test_split_takes_the_best_quantile_of_valid_points():
    g = [3.0, np.nan, 1.0, 5.0, -np.inf, 2.0, 4.0]
    obs = observations(np.zeros((7, 1)), g, 9)
    good, bad = jax.jit(split, static_argnums=1)(obs, 0.5)
    # Five valid values; ceil(2.5) = 3 good ones: 5, 4, 3.
    np.testing.assert_array_equal(good, [1, 0, 0, 1, 0, 0, 1, 0, 0])
    np.testing.assert_array_equal(bad, [0, 0, 1, 0, 0, 1, 0, 0, 0])


def test_ask_lands_near_the_good_points():
    rng = np.random.default_rng(0)
    x = rng.uniform(size=(30, 1))
    g = -np.abs(x[:, 0] - 0.8)
    state = observations(x, g, _CAPACITY)
    points = np.array([_ASK(jax.random.key(i), state)[0][0] for i in range(20)])
    assert np.all((points >= 0) & (points <= 1))
    # The good half is the 15 points nearest 0.8; asks concentrate around them.
    assert np.median(np.abs(points - 0.8)) < 0.12


def test_failed_points_leave_asks_finite_and_in_the_cube():
    x = np.array([[0.1], [0.2], [0.9], [0.8], [0.5], [0.3], [0.7], [0.6]])
    g = np.array([np.nan, np.inf, 1.0, 0.9, -np.inf, 0.1, 0.5, 0.4])
    obs = observations(x, g, _CAPACITY)
    point, state = _ASK(jax.random.key(0), obs)
    assert bool(jnp.isfinite(point).all()) and 0 <= float(point[0]) <= 1
    assert isinstance(state, Observations)


@pytest.mark.parametrize(
    ("options", "field"),
    [
        ({"gamma": 0.0}, "gamma"),
        ({"gamma": 1.0}, "gamma"),
        ({"num_candidates": 0}, "num_candidates"),
        ({"prior_weight": -1.0}, "prior_weight"),
        ({"num_initial": 11}, "num_initial"),
    ],
)
def test_invalid_options_raise(options, field):
    with pytest.raises(ValueError, match=field):
        make_tpe(2, 10, **options)
