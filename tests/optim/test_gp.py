"""GP-BO: posterior and likelihood against NumPy, hyper-parameter fits, and UCB asks."""

import inspect

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from amppi.optim import registry
from amppi.optim.gp import (
    acquisition,
    bo,
    factories,
    heteroscedastic,
    hyperparameters,
    kernels,
    regression,
)
from amppi.optim.gp import options as gp_options
from tests.optim.conftest import observations

# Small search settings: the tests check behaviour, not the paper's budgets.
SMALL = dict(fit_restarts=2, fit_steps=30, acq_samples=64, acq_restarts=3, acq_steps=20)
CAPACITY = 12


def _reference(x, y, x_star, lengthscale, signal_var, noise_var):
    """Float64 GP regression (Rasmussen & Williams 2006, Alg. 2.1)."""

    def kernel(a, b):
        diff = (a[:, None, :] - b[None, :, :]) / lengthscale
        return signal_var * np.exp(-0.5 * np.sum(diff**2, axis=-1))

    cov = kernel(x, x) + (noise_var + regression.JITTER) * np.eye(len(x))
    k_star = kernel(x_star, x)
    mean = k_star @ np.linalg.solve(cov, y)
    var = signal_var - np.einsum("ij,ji->i", k_star, np.linalg.solve(cov, k_star.T))
    _, logdet = np.linalg.slogdet(cov)
    lml = -0.5 * y @ np.linalg.solve(cov, y) - 0.5 * logdet - 0.5 * len(x) * np.log(2 * np.pi)
    return mean, var, lml


def test_posterior_and_likelihood_match_numpy_and_ignore_invalid_rows():
    rng = np.random.default_rng(0)
    x = rng.uniform(size=(9, 1))
    g = np.sin(6 * x[:, 0])
    g[4] = np.nan  # a failed evaluation; rows 9-11 are unused
    obs = observations(x, g, CAPACITY)
    lengthscale, signal_var, noise_var = np.array([0.2]), 1.3, 0.01

    y, mask = regression.standardise(obs)
    valid = np.isfinite(g)
    g_valid = g[valid]
    expected_y = (g_valid - g_valid.mean()) / g_valid.std()
    np.testing.assert_allclose(np.asarray(y)[: len(g)][valid], expected_y, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(mask), np.r_[valid, np.zeros(3, bool)])

    x_star = np.linspace(0, 1, 7)[:, None]

    @jax.jit
    def evaluate(obs_x, y, mask, x_star):
        post = regression.posterior(
            obs_x,
            y,
            mask,
            jnp.asarray(lengthscale, jnp.float32),
            jnp.float32(signal_var),
            jnp.full(y.shape, noise_var, jnp.float32),
        )
        return (
            *regression.predict(post, x_star),
            regression.log_marginal_likelihood(post, y),
        )

    mean, var, lml = evaluate(obs.x, y, mask, jnp.asarray(x_star, jnp.float32))
    ref_mean, ref_var, ref_lml = _reference(
        x[valid], expected_y, x_star, lengthscale, signal_var, noise_var
    )
    np.testing.assert_allclose(mean, ref_mean, rtol=1e-3, atol=1e-3)
    np.testing.assert_allclose(var, ref_var, rtol=1e-2, atol=1e-3)
    np.testing.assert_allclose(lml, ref_lml, rtol=1e-4, atol=1e-3)


def _likelihood(hyper, x, y, mask):
    lengthscale, signal_var, noise_var = hyperparameters.unpack_homoscedastic(hyper)
    post = regression.posterior(x, y, mask, lengthscale, signal_var, jnp.full(y.shape, noise_var))
    return regression.log_marginal_likelihood(post, y)


def test_marginal_likelihood_fit_improves_on_the_start():
    rng = np.random.default_rng(1)
    x = rng.uniform(size=(CAPACITY, 2))
    g = np.sin(8 * x[:, 0]) * x[:, 1] + 0.05 * rng.normal(size=CAPACITY)
    y, mask = regression.standardise(observations(x, g, CAPACITY))
    start = jnp.zeros(4)

    @jax.jit
    def fit_and_score(key, x, y, mask):
        hyper = regression.fit_homoscedastic(key, x, y, mask, start, 3, 40)
        return hyper, _likelihood(start, x, y, mask), _likelihood(hyper, x, y, mask)

    hyper, before, after = fit_and_score(jax.random.key(0), jnp.asarray(x, jnp.float32), y, mask)
    assert bool(jnp.all(jnp.isfinite(hyper)))
    assert float(after) > float(before) + 1.0


def test_heteroscedastic_noise_grows_where_the_data_are_noisier():
    rng = np.random.default_rng(2)
    n = 60
    x = rng.uniform(size=(n, 1))
    noise_std = 0.02 + 0.5 * x[:, 0]
    g = np.sin(6 * x[:, 0]) + noise_std * rng.normal(size=n)
    y, mask = regression.standardise(observations(x, g, n))

    @jax.jit
    def fitted_noise(key, x, y, mask):
        # Started at the centre of the bounds (the optimiser starts at the homoscedastic fit).
        fit = heteroscedastic.fit_heteroscedastic(key, x, y, mask, jnp.zeros(3), 200, 0.1)
        return jnp.sqrt(
            heteroscedastic.heteroscedastic_noise_var(fit.noise_coef, jnp.array([[0.1], [0.9]]))
        )

    low, high = np.asarray(fitted_noise(jax.random.key(0), jnp.asarray(x, jnp.float32), y, mask))
    # The truth is 0.07 at 0.1 and 0.47 at 0.9 (a ratio of 6.7), over std(g) here.
    assert high > 2.0 * low


def test_informative_prior_peaks_at_unit_lengthscale_and_flat_prior_is_zero():
    def prior(lengthscale, kind):
        value = hyperparameters.log_prior(jnp.array([lengthscale]), 1.0, 0.01, kind)
        return float(value)

    assert prior(0.05, "flat") == prior(1.0, "flat") == 0.0
    assert prior(1.0, "informative") > max(prior(0.1, "informative"), prior(10.0, "informative"))


def test_matern52_kernel_matches_its_closed_form_and_is_one_on_the_diagonal():
    x = jnp.array([[0.0, 0.0], [0.3, 0.4]])
    k = kernels.matern52_kernel(x, x, jnp.array([1.0, 2.0]), jnp.float32(2.0))
    r = np.sqrt(0.3**2 + 0.2**2)
    expected = 2.0 * (1 + np.sqrt(5) * r + 5 / 3 * r**2) * np.exp(-np.sqrt(5) * r)
    np.testing.assert_allclose(np.diag(k), 2.0, rtol=1e-5)
    np.testing.assert_allclose(k[0, 1], expected, rtol=1e-5)


def test_kumaraswamy_warp_is_monotone_and_maps_the_unit_interval_onto_itself():
    x = jnp.linspace(0.0, 1.0, 201)[:, None]
    for a, b in ((0.25, 4.0), (1.0, 1.0), (4.0, 0.25), (2.0, 3.0)):
        warped = np.asarray(hyperparameters.kumaraswamy_warp(x, jnp.array([a]), jnp.array([b])))[
            :, 0
        ]
        np.testing.assert_allclose(warped[[0, -1]], [0.0, 1.0], atol=1e-6)
        assert np.all(np.diff(warped) >= 0) and np.all((warped >= 0) & (warped <= 1))
    np.testing.assert_allclose(
        hyperparameters.kumaraswamy_warp(x, jnp.ones(1), jnp.ones(1)), x, atol=1e-5
    )  # a = b = 1, the start of a fit (zero unconstrained parameters), is no warp
    a, b, _, _ = hyperparameters.unpack_extra(jnp.zeros(4))
    np.testing.assert_allclose([a[0], b[0]], [1.0, 1.0], rtol=1e-6)


def test_quadratic_prior_mean_is_highest_at_the_centre():
    extra = jnp.zeros(2 * 2 + 2)
    points = jnp.array([[0.5, 0.5], [0.2, 0.6], [0.0, 0.0], [1.0, 1.0]])
    mean = np.asarray(hyperparameters.prior_mean_at(points, extra, "quadratic"))
    assert mean[0] > mean[1] > mean[2] and mean[2] == pytest.approx(mean[3])
    np.testing.assert_array_equal(hyperparameters.prior_mean_at(points, extra, "zero"), np.zeros(4))


def test_model_keys_keep_the_old_split_and_a_distinct_roulette_key():
    # The default options reproduce the points of the original gp.py only with its split.
    key = jax.random.key(7)
    keys = [jax.random.key_data(k) for k in bo.model_keys(key)]
    for old, new in zip(jax.random.split(key, 3), keys[:3], strict=True):
        np.testing.assert_array_equal(jax.random.key_data(old), new)
    assert len({tuple(np.asarray(k).tolist()) for k in keys}) == 4


def test_log_expected_improvement_matches_its_closed_form_far_below_the_best():
    from scipy.special import erfcx
    from scipy.stats import norm

    z = np.linspace(-40.0, 6.0, 461)
    # log(phi(z) + z Phi(z)) in float64; for z < 0 through erfcx, which does not underflow.
    log_h = np.where(
        z < 0,
        norm.logpdf(z) + np.log1p(z * np.sqrt(np.pi / 2) * erfcx(-np.minimum(z, 0) / np.sqrt(2))),
        np.log(norm.pdf(z) + z * norm.cdf(z)),
    )
    sd, best = 2.0, 0.5  # EI scales with sd: log EI = log sd + log h((mean - best) / sd)
    value_and_slope = jax.jit(
        jax.vmap(jax.value_and_grad(acquisition.log_expected_improvement), (0, None, None))
    )
    got, slope = value_and_slope(
        jnp.asarray(best + sd * z, jnp.float32), jnp.float32(sd**2), jnp.float32(best)
    )
    np.testing.assert_allclose(np.asarray(got), np.log(sd) + log_h, rtol=2e-5, atol=2e-5)
    assert bool(jnp.all(jnp.isfinite(slope) & (slope > 0)))


@pytest.fixture(scope="module")
def homo_ask():
    opt = factories.make_gp_homo(
        1, CAPACITY, num_initial=3, kernel="se", hyperparameters="online", refit="once", **SMALL
    )
    return jax.jit(opt.ask)


def test_ask_maximises_ucb(homo_ask):
    x = np.array([[0.05], [0.2], [0.35], [0.5], [0.65], [0.8], [0.95]])
    g = -((x[:, 0] - 0.3) ** 2)
    obs = observations(x, g, CAPACITY)
    state = bo.GPState(obs=obs, hyper=jnp.zeros(3))
    point, state = homo_ask(jax.random.key(0), state)
    assert point.shape == (1,) and 0.0 <= float(point[0]) <= 1.0

    @jax.jit
    def ucb(hyper, points):
        y, mask = regression.standardise(obs)
        lengthscale, signal_var, noise_var = hyperparameters.unpack_homoscedastic(hyper)
        post = regression.posterior(
            obs.x, y, mask, lengthscale, signal_var, jnp.full(y.shape, noise_var)
        )
        mean, var = regression.predict(post, points)
        return mean + 3.0 * jnp.sqrt(var)

    grid = jnp.linspace(0.0, 1.0, 1001)[:, None]
    scores = ucb(state.hyper, grid)
    assert float(ucb(state.hyper, point[None])[0]) >= float(scores.max()) - 1e-3
    assert bool(state.fitted)


def test_refit_once_keeps_the_first_fit(homo_ask):
    x = np.array([[0.05], [0.2], [0.35], [0.5], [0.65]])
    obs = observations(x, np.sin(6 * x[:, 0]), CAPACITY)
    _, first = homo_ask(jax.random.key(0), bo.GPState(obs=obs, hyper=jnp.zeros(3)))
    x = np.r_[x, [[0.8], [0.9], [0.95]]]
    more = first._replace(obs=observations(x, np.cos(9 * x[:, 0]), CAPACITY))
    _, second = homo_ask(jax.random.key(1), more)
    _, refitted = homo_ask(jax.random.key(1), more._replace(fitted=False))
    np.testing.assert_array_equal(second.hyper, first.hyper)
    assert not np.allclose(refitted.hyper, first.hyper)


def test_ask_tolerates_failed_points_and_starts_random(homo_ask):
    x = np.array([[0.1], [0.4], [0.6], [0.9], [0.5]])
    g = np.array([1.0, np.nan, 2.0, np.inf, -np.inf])
    state = bo.GPState(obs=observations(x, g, CAPACITY), hyper=jnp.zeros(3))
    point, new_state = homo_ask(jax.random.key(1), state)
    # Two valid points < num_initial = 3: a uniform point, state unchanged.
    assert 0.0 <= float(point[0]) <= 1.0
    np.testing.assert_array_equal(new_state.hyper, state.hyper)

    g = np.array([1.0, np.nan, 2.0, np.inf, 0.5])
    state = bo.GPState(obs=observations(x, g, CAPACITY), hyper=jnp.zeros(3))
    point, new_state = homo_ask(jax.random.key(2), state)
    assert 0.0 <= float(point[0]) <= 1.0
    assert bool(jnp.all(jnp.isfinite(new_state.hyper)))


def test_hetero_ask_returns_a_point_of_the_cube():
    # The other kernel, prior and acquisition search, checked here in one compilation.
    other = dict(kernel="matern52", hyper_prior="informative", acq_sampler="sobol")
    opt = factories.make_gp_hetero(
        2, CAPACITY, num_initial=3, svi_steps=50, acq_starts="roulette", **other, **SMALL
    )
    rng = np.random.default_rng(3)
    x = rng.uniform(size=(8, 2))
    g = -np.sum((x - 0.5) ** 2, axis=1)
    g[2] = np.nan
    state = opt.init(jax.random.key(0))._replace(obs=observations(x, g, CAPACITY))
    point, state = jax.jit(opt.ask)(jax.random.key(0), state)
    assert point.shape == (2,)
    assert bool(jnp.all((point >= 0) & (point <= 1)))
    assert bool(jnp.all(jnp.isfinite(state.hyper)))
    assert bool(jnp.all(jnp.isfinite(state.hetero.noise_coef)))


def test_hetero_quadratic_prior_mean_is_fitted_and_asks_near_the_peak():
    opt = factories.make_gp_hetero(
        2, CAPACITY, num_initial=3, svi_steps=20, prior_mean="quadratic", **SMALL
    )
    x = np.random.default_rng(3).uniform(size=(8, 2))
    g = -4.0 * np.sum((x - 0.5) ** 2, axis=1)  # the quadratic mean's own shape
    state = opt.init(jax.random.key(0))._replace(obs=observations(x, g, CAPACITY))
    point, state = jax.jit(opt.ask)(jax.random.key(0), state)
    _, _, _, curvature = hyperparameters.unpack_extra(state.extra)
    assert float(curvature) > 1.0  # fitted: it starts at 0.1 (extra = 0)
    assert float(jnp.max(jnp.abs(point - 0.5))) < 0.1
    assert bool(jnp.all(jnp.isfinite(state.hetero.noise_coef)))


def test_every_option_is_a_named_keyword():
    for factory in (factories.make_gp_homo, factories.make_gp_hetero):
        parameters = inspect.signature(factory).parameters.values()
        assert all(p.kind is not inspect.Parameter.VAR_KEYWORD for p in parameters)
        with pytest.raises(TypeError, match="fit_restart"):
            factory(2, 10, fit_restart=3)


def test_a_map_variant_is_its_base_with_priors_and_optunas_start_search():
    calls = []

    def base(dim, budget, *, num_initial=5, **options):
        calls.append(options | {"num_initial": num_initial})

    factories.map_variant(base, "")(2, 10, delta=2.0)
    assert calls == [gp_options.MAP_OPTIONS | {"delta": 2.0, "num_initial": 5}]
    for name in ("gp-homo-map", "gp-hetero-map"):
        parameters = inspect.signature(registry.get(name)).parameters
        assert {k: parameters[k].default for k in gp_options.MAP_OPTIONS} == gp_options.MAP_OPTIONS
        assert "fit_restarts" in registry.option_names(name)  # forwarded, and listed
    assert "svi_steps" in registry.option_names("gp-hetero-map")
    for name in ("gp-homo", "gp-hetero"):  # the paper's zero mean
        assert inspect.signature(registry.get(name)).parameters["prior_mean"].default == "zero"


@pytest.mark.parametrize(
    ("factory", "options", "field"),
    [
        (factories.make_gp_homo, {"delta": -1.0}, "delta"),
        (factories.make_gp_homo, {"acquisition": "ei"}, "acquisition"),
        (factories.make_gp_homo, {"fit_restarts": 0}, "fit_restarts"),
        (factories.make_gp_homo, {"acq_samples": 4, "acq_restarts": 6}, "acq_restarts"),
        (factories.make_gp_homo, {"num_initial": 11}, "num_initial"),
        (factories.make_gp_homo, {"kernel": "rbf"}, "kernel"),
        (factories.make_gp_homo, {"hyper_prior": "gamma"}, "hyper_prior"),
        (factories.make_gp_homo, {"refit": "never"}, "refit"),
        (factories.make_gp_homo, {"acq_sampler": "halton"}, "acq_sampler"),
        (factories.make_gp_homo, {"input_warp": "beta"}, "input_warp"),
        (factories.make_gp_homo, {"prior_mean": "linear"}, "prior_mean"),
        (factories.make_gp_homo, {"acq_margin": 0.5}, "acq_margin"),
        (factories.make_gp_hetero, {"acq_starts": "best"}, "acq_starts"),
        (factories.make_gp_hetero, {"prior_mean": "cubic"}, "prior_mean"),
        (factories.make_gp_hetero, {"svi_steps": 0}, "svi_steps"),
        (factories.make_gp_hetero, {"svi_learning_rate": 0.0}, "svi_learning_rate"),
    ],
)
def test_invalid_options_raise(factory, options, field):
    with pytest.raises(ValueError, match=field):
        factory(2, 10, **options)


def test_the_factories_take_their_options_dataclass_fields():
    import dataclasses

    for factory, cls in (
        (factories.make_gp_homo, gp_options.GPHomoOptions),
        (factories.make_gp_hetero, gp_options.GPHeteroOptions),
    ):
        parameters = inspect.signature(factory).parameters
        fields = {f.name: f.default for f in dataclasses.fields(cls)}
        assert list(parameters)[2:] == list(fields)
        assert {k: parameters[k].default for k in fields} == fields
    with pytest.raises(ValueError, match="acq_restarts must be <= acq_samples \\+ 1"):
        gp_options.GPOptions(acq_samples=4, acq_restarts=6)
    assert gp_options.GPHomoOptions(acq_margin=0.1).acq_margin == 0.1


def test_one_homoscedastic_fit_with_or_without_the_extra_parameters():
    x = jax.random.uniform(jax.random.key(0), (8, 2))
    y, mask = regression.standardise(observations(x, -jnp.sum((x - 0.4) ** 2, -1), 8))
    key, hyper, extra = jax.random.key(1), jnp.zeros(4), jnp.zeros(6)
    fitted = regression.fit_homoscedastic(
        key, x, y, mask, hyper, 2, 10, prior_mean="quadratic", extra_init=extra
    )
    with pytest.warns(DeprecationWarning):
        old = regression.fit_homoscedastic_extended(
            key, x, y, mask, hyper, extra, 2, 10, prior_mean="quadratic"
        )
    for a, b in zip(fitted, old, strict=True):
        np.testing.assert_array_equal(a, b)
    assert regression.fit_homoscedastic(key, x, y, mask, hyper, 2, 10).shape == (4,)
    with pytest.raises(ValueError, match="pass extra_init"):
        regression.fit_homoscedastic(key, x, y, mask, hyper, 2, 10, input_warp="kumaraswamy")
