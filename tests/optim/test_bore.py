"""BORE's pieces: gamma schedule, quantile threshold and labels, classifiers, acquisition."""

from __future__ import annotations

import inspect
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from amppi.optim.acquisition import (
    EvolutionConfig,
    GradientConfig,
    maximise_by_evolution,
    maximise_by_gradient,
)
from amppi.optim.base import empty_observations, record
from amppi.optim.bore import (
    Classifier,
    gamma_schedule,
    labels,
    make_bore,
    make_bore_mlp,
    make_bore_mlp_local,
    make_bore_rf,
    make_bore_rf_cap,
    upper_quantile,
)
from amppi.optim.classifiers.forest import ForestConfig, fit_forest, forest_probability
from amppi.optim.classifiers.mlp import MLPConfig, fit_mlp, mlp_logit

NAN, INF = float("nan"), float("inf")


def test_gamma_schedule_decays_linearly_over_the_budget() -> None:
    # Alg. 3: gamma_t = gamma_1 - (t - 1) / (n - 1) (gamma_1 - gamma_n).
    gammas = [float(gamma_schedule(t, 10, 0.5, 0.05)) for t in (1, 4, 10)]
    np.testing.assert_allclose(gammas, [0.5, 0.35, 0.05], rtol=1e-6)
    assert float(gamma_schedule(0, 10, 0.5, 0.05)) == pytest.approx(0.5)  # clipped to t = 1
    assert float(gamma_schedule(25, 10, 0.5, 0.05)) == pytest.approx(0.05)  # clipped to t = n
    assert float(gamma_schedule(1, 1, 0.5, 0.05)) == pytest.approx(0.5)  # n = 1


@pytest.mark.parametrize(
    ("gamma", "tau", "positives"),
    [(0.3, 8.0, 3), (0.25, 8.0, 3), (0.01, 10.0, 1), (0.5, 6.0, 5), (1.0, 1.0, 10)],
)
def test_upper_quantile_takes_the_ceil_gamma_m_largest(
    gamma: float, tau: float, positives: int
) -> None:
    g = jnp.arange(1.0, 11.0)[::-1]  # order must not matter
    mask = jnp.ones(10, bool)
    assert float(upper_quantile(g, mask, gamma)) == tau
    assert int(jnp.sum(labels(g, mask, upper_quantile(g, mask, gamma)))) == positives


def test_upper_quantile_ignores_masked_and_non_finite_values() -> None:
    g = jnp.array([1.0, NAN, 5.0, INF, -INF, 3.0, 100.0, 2.0])
    mask = jnp.array([True, True, True, True, True, True, False, True])
    # Valid: 1, 5, 3, 2 (m = 4); gamma = 0.5 keeps the 2 largest.
    tau = upper_quantile(g, mask, 0.5)
    assert float(tau) == 3.0
    np.testing.assert_array_equal(labels(g, mask, tau), [0, 0, 1, 0, 0, 1, 0, 0])


def test_upper_quantile_ties_are_all_positive() -> None:
    g = jnp.array([5.0, 5.0, 5.0, 1.0])
    tau = upper_quantile(g, jnp.ones(4, bool), 0.25)
    assert float(tau) == 5.0
    np.testing.assert_array_equal(labels(g, jnp.ones(4, bool), tau), [1, 1, 1, 0])


def test_upper_quantile_without_valid_values_labels_nothing() -> None:
    g = jnp.array([NAN, INF, 1.0])
    mask = jnp.array([True, True, False])
    tau = upper_quantile(g, mask, 0.5)
    assert float(tau) == INF
    assert not jnp.any(labels(g, mask, tau))


def _toy_set(key: jax.Array, n: int) -> tuple[jax.Array, jax.Array]:
    x = jax.random.uniform(key, (n, 2))
    return x, (x[:, 0] + x[:, 1] > 1.0).astype(jnp.float32)


@pytest.fixture(scope="module")
def toy() -> dict[str, jax.Array]:
    """40 valid rows of a linearly separable set, 10 masked rows with flipped labels."""
    x, z = _toy_set(jax.random.key(0), 50)
    mask = jnp.arange(50) < 40
    x_test, z_test = _toy_set(jax.random.key(1), 500)
    return dict(x=x, z=jnp.where(mask, z, 1.0 - z), mask=mask, x_test=x_test, z_test=z_test)


def test_mlp_fits_a_separable_set(toy: dict[str, jax.Array]) -> None:
    config = MLPConfig(epochs=300)
    params = jax.jit(lambda k: fit_mlp(k, config, toy["x"], toy["z"], toy["mask"]))(
        jax.random.key(2)
    )
    train = (mlp_logit(config, params, toy["x"]) > 0) == (toy["z"] > 0.5)
    test = (mlp_logit(config, params, toy["x_test"]) > 0) == (toy["z_test"] > 0.5)
    assert float(jnp.mean(train[:40])) >= 0.95
    assert float(jnp.mean(test)) >= 0.9


def test_forest_fits_a_separable_set(toy: dict[str, jax.Array]) -> None:
    config = ForestConfig(num_trees=50, depth=6)
    forest = jax.jit(lambda k: fit_forest(k, config, toy["x"], toy["z"], toy["mask"]))(
        jax.random.key(3)
    )
    train = (forest_probability(forest, toy["x"]) > 0.5) == (toy["z"] > 0.5)
    test = (forest_probability(forest, toy["x_test"]) > 0.5) == (toy["z_test"] > 0.5)
    assert float(jnp.mean(train[:40])) >= 0.95
    assert float(jnp.mean(test)) >= 0.85
    p = forest_probability(forest, toy["x_test"])
    assert bool(jnp.all((p >= 0.0) & (p <= 1.0)))


def _peak(x: jax.Array) -> jax.Array:
    return -jnp.sum((x - jnp.array([0.2, 0.7, 0.9])) ** 2, axis=-1)


def test_gradient_ascent_finds_a_concave_maximum() -> None:
    config = GradientConfig(num_candidates=64, num_starts=4, num_steps=200, learning_rate=0.02)
    incumbents = jnp.full((2, 3), 0.5)
    x = jax.jit(lambda k: maximise_by_gradient(k, config, _peak, incumbents))(jax.random.key(4))
    np.testing.assert_allclose(x, [0.2, 0.7, 0.9], atol=0.02)


def test_gradient_ascent_with_saturation_returns_a_point_at_the_cap() -> None:
    config = GradientConfig(num_candidates=64, num_starts=4, num_steps=100, saturation=-0.05)
    incumbents = jnp.zeros((0, 3))
    x = jax.jit(lambda k: maximise_by_gradient(k, config, _peak, incumbents))(jax.random.key(5))
    assert float(_peak(x)) >= -0.05 - 1e-4
    x2 = jax.jit(lambda k: maximise_by_gradient(k, config, _peak, incumbents))(jax.random.key(6))
    assert not np.allclose(x, x2)  # a random point of the plateau, not its centre


def _two_plateaus(x: jax.Array) -> jax.Array:
    """At or above 0 on a small ball around 0.3 and on the half-cube ``x_0 >= 0.5``."""
    ball = 1.0 - jnp.sum((x - 0.3) ** 2, axis=-1) / 0.15**2
    return jnp.maximum(ball, x[..., 0] - 0.5)


def test_gradient_ascent_local_screen_prefers_the_incumbents_plateau() -> None:
    incumbents = jnp.full((1, 3), 0.3)
    keys = jax.random.split(jax.random.key(12), 8)

    def search(config: GradientConfig) -> jax.Array:
        return jax.jit(
            jax.vmap(lambda k: maximise_by_gradient(k, config, _two_plateaus, incumbents))
        )(keys)

    uniform = search(GradientConfig(num_candidates=256, num_starts=4, saturation=0.0))
    local = search(
        GradientConfig(
            num_candidates=256, num_starts=4, saturation=0.0, num_local=64, local_scale=0.05
        )
    )
    assert bool(jnp.all(_two_plateaus(uniform) >= -1e-4))
    assert bool(jnp.all(_two_plateaus(local) >= -1e-4))
    # Uniform screening finds the big plateau; the local screen the incumbent's one.
    assert bool(jnp.all(uniform[:, 0] >= 0.5))
    distance = jnp.linalg.norm(local - 0.3, axis=-1)
    assert float(jnp.max(distance)) <= 0.15 + 1e-4
    assert float(jnp.min(jnp.std(local, axis=0))) > 0.005  # a random point of it


def test_gradient_config_rejects_a_negative_local_screen() -> None:
    with pytest.raises(ValueError, match="num_local"):
        GradientConfig(num_local=-1)
    with pytest.raises(ValueError, match="local_scale"):
        GradientConfig(local_scale=0.0)


def test_evolution_finds_a_concave_maximum_and_stays_in_the_cube() -> None:
    config = EvolutionConfig(num_candidates=256, num_rounds=6)
    incumbents = jnp.full((2, 3), 0.95)
    x = jax.jit(lambda k: maximise_by_evolution(k, config, _peak, incumbents))(jax.random.key(7))
    np.testing.assert_allclose(x, [0.2, 0.7, 0.9], atol=0.05)
    assert bool(jnp.all((x >= 0.0) & (x <= 1.0)))


def test_evolution_with_saturation_returns_a_random_point_at_the_cap() -> None:
    config = EvolutionConfig(num_candidates=256, saturation=-0.05)
    search = jax.jit(lambda k: maximise_by_evolution(k, config, _peak, jnp.zeros((0, 3))))
    x, x2 = search(jax.random.key(10)), search(jax.random.key(11))
    assert float(_peak(x)) >= -0.05 and float(_peak(x2)) >= -0.05
    assert not np.allclose(x, x2)


def _defaults(factory) -> dict[str, object]:
    return {
        name: p.default
        for name, p in inspect.signature(factory).parameters.items()
        if p.default is not p.empty
    }


def test_the_paper_names_are_algorithm_3_with_the_papers_settings() -> None:
    """Sec. 5.2: gamma 0.5 -> 0.05; MLP 2 x 32 ReLU, 1000 epochs, batch 32; 50 trees;
    the plain argmax (no cap, no local screen, no duplicate filter, no random asks)."""
    mlp, rf = _defaults(make_bore_mlp), _defaults(make_bore_rf)
    for defaults in (mlp, rf):
        assert defaults["gamma_start"] == 0.5 and defaults["gamma_end"] == 0.05
        assert defaults["gamma"] is None
        assert defaults["min_distance"] == 0.0 and defaults["random_rate"] == 0.0
        assert defaults["saturation"] == math.inf
    assert (mlp["hidden"], mlp["epochs"], mlp["batch_size"]) == ((32, 32), 1000, 32)
    assert mlp["num_local"] == 0
    assert rf["num_trees"] == 50


def test_the_variants_keep_the_paper_defaults_they_do_not_change() -> None:
    paper_mlp, local = _defaults(make_bore_mlp), _defaults(make_bore_mlp_local)
    added = {"num_incumbents": 1, "saturation": 5.0, "num_local": 256, "local_scale": 0.1}
    assert local == {**paper_mlp, **added}
    paper_rf, cap = _defaults(make_bore_rf), _defaults(make_bore_rf_cap)
    assert cap == {**paper_rf, "saturation": 0.8, "min_distance": 0.02}


@pytest.mark.parametrize(
    "make", [make_bore_mlp, make_bore_rf, make_bore_mlp_local, make_bore_rf_cap]
)
def test_bore_options_are_validated(make) -> None:
    for field, value in (("gamma_start", 1.0), ("gamma_end", 0.0), ("gamma", 1.5)):
        with pytest.raises(ValueError, match=field):
            make(2, 10, **{field: value})
    with pytest.raises(ValueError, match="num_incumbents"):
        make(2, 10, num_incumbents=-1)
    for value in (-0.1, 1.0):
        with pytest.raises(ValueError, match="random_rate"):
            make(2, 10, random_rate=value)
    for value in (-0.1, INF, NAN, True):
        with pytest.raises(ValueError, match="min_distance"):
            make(2, 10, min_distance=value)
    with pytest.raises(ValueError, match="gamma_start"):
        make(2, 10, gamma_start=True)


def test_bore_mlp_local_proposes_varied_points_near_the_optimum() -> None:
    """With 29 observations of a peak at (0.8, 0.8), asks land near it, not on a corner."""
    opt = make_bore_mlp_local(2, 30, num_initial=0, gamma=0.2)
    xs = _asks_near_a_peak(opt, 6)
    assert float(jnp.max(jnp.linalg.norm(xs - 0.8, axis=-1))) < 0.25
    assert float(jnp.min(jnp.std(xs, axis=0))) > 0.01


def _asks_near_a_peak(opt, num_asks: int) -> jax.Array:
    """``(num_asks, 2)`` asks from independent keys after 29 observations of a peak at 0.8."""
    obs = empty_observations(30, 2)
    for x in jax.random.uniform(jax.random.key(8), (29, 2)):
        obs = record(obs, x, -jnp.sum((x - 0.8) ** 2))
    ask = jax.jit(jax.vmap(opt.ask, in_axes=(0, None)))
    xs, _ = ask(jax.random.split(jax.random.key(9), num_asks), obs)
    return xs


# A classifier whose argmax is always the best observed point: a duplicate.
_REPEAT_BEST = Classifier(
    fit=lambda key, x, z, mask: jnp.zeros(()),
    propose=lambda key, params, incumbents: incumbents[0],
)


def _best_observed(num_asks: int = 64, **options) -> jax.Array:
    """``(num_asks,)`` whether each ask repeats the best of 29 observations."""
    xs = _asks_near_a_peak(make_bore(2, 30, _REPEAT_BEST, num_initial=0, **options), num_asks)
    points = jax.random.uniform(jax.random.key(8), (29, 2))
    best = points[jnp.argmax(-jnp.sum((points - 0.8) ** 2, axis=-1))]
    return jnp.all(xs == best, axis=-1)


def test_bore_replaces_a_near_duplicate_argmax_by_a_random_point() -> None:
    assert bool(jnp.all(_best_observed(min_distance=0.0)))
    assert not bool(jnp.any(_best_observed(min_distance=0.02)))


def test_bore_random_rate_asks_that_share_of_uniform_points() -> None:
    """Epsilon-greedy: about ``random_rate`` of the asks ignore the classifier."""
    repeats = int(jnp.sum(_best_observed(min_distance=0.0, random_rate=0.5)))
    assert 16 <= repeats <= 48  # binomial(64, 0.5): mean 32, std 4
