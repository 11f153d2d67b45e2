"""The paper's GP-BO protocol: hyper-parameters fitted once on pre-collected points, then held."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from amppi.optim import pretraining, registry
from amppi.optim.gp import factories, hyperparameters

# Small search settings: the tests check the protocol, not the paper's budgets.
SMALL = dict(fit_restarts=2, fit_steps=20, acq_samples=32, acq_restarts=2, acq_steps=10)
DIM, BUDGET, STEPS = 2, 8, 5


def objective(x):
    """A smooth test objective over ``(..., 2)`` points of the cube."""
    return jnp.sin(5.0 * x[..., 0]) - 2.0 * (x[..., 1] - 0.3) ** 2


def pretrain_evaluate(keys, x):
    """``g`` of the pre-collected points with a little noise from each point's key."""
    noise = jax.vmap(lambda k: 0.05 * jax.random.normal(k))(keys)
    return objective(x) + noise


def scan_run(opt):
    """``run(key, state) -> (final state, (STEPS, d) asks, (STEPS, p) hyper after each ask)``."""

    @jax.jit
    def run(key, state):
        def step(state, k):
            x, state = opt.ask(k, state)
            hyper = state.hyper
            return opt.tell(state, x, objective(x)), (x, hyper)

        state, (xs, hypers) = jax.lax.scan(step, state, jax.random.split(key, STEPS))
        return state, xs, hypers

    return run


def test_paper_methods_pretrain_on_400_points_and_map_variants_do_not():
    for name in ("gp-homo", "gp-hetero"):
        opt = registry.make(name, DIM, BUDGET)
        assert opt.pretrain is not None and opt.pretrain.num_points == 400
    for name in ("gp-homo-map", "gp-hetero-map"):
        assert registry.make(name, DIM, BUDGET).pretrain is None
    assert registry.make("gp-homo", DIM, BUDGET, hyperparameters="online").pretrain is None
    assert "pretrain_points" in registry.option_names("gp-hetero")
    with pytest.raises(ValueError, match="hyperparameters"):
        registry.make("gp-homo", DIM, BUDGET, hyperparameters="fixed")
    with pytest.raises(ValueError, match="pretrain_points"):
        registry.make("gp-hetero", DIM, BUDGET, pretrain_points=1)


def test_pretrained_fit_is_held_across_tells_and_online_refits():
    pretrained = factories.make_gp_homo(DIM, BUDGET, num_initial=2, pretrain_points=40, **SMALL)
    online = factories.make_gp_homo(DIM, BUDGET, num_initial=2, hyperparameters="online", **SMALL)
    key = jax.random.key(0)
    (fitted,), sample = pretraining.pretrain_states(
        key, [pretrained], [3], [pretrained.init(key)], pretrain_evaluate, DIM
    )
    assert sample.x.shape == (40, DIM) and sample.g.shape == (40,)
    assert bool(fitted.pretrained) and bool(jnp.all(jnp.isfinite(fitted.hyper)))
    assert not np.allclose(fitted.hyper, 0.0)  # moved from the start
    np.testing.assert_allclose(fitted.target.shift, np.mean(sample.g), rtol=1e-4, atol=1e-5)

    run_pretrained = scan_run(pretrained)  # one scan, its state shapes static
    final, xs, hypers = run_pretrained(jax.random.key(1), fitted)
    assert int(final.obs.count) == STEPS and bool(jnp.all((xs >= 0) & (xs <= 1)))
    for hyper in (*hypers, final.hyper):
        np.testing.assert_array_equal(hyper, fitted.hyper)
    np.testing.assert_array_equal(final.target.shift, fitted.target.shift)
    np.testing.assert_array_equal(final.target.scale, fitted.target.scale)

    online_final, online_xs, online_hypers = scan_run(online)(jax.random.key(1), online.init(key))
    model_asks = np.asarray(online_hypers)[2:]  # asks 0, 1 are the uniform start
    assert not np.allclose(model_asks[0], model_asks[-1])  # refitted on the run's data

    # Never given its points, the pretrained option fits as "online", bit for bit.
    _, unpretrained_xs, _ = run_pretrained(jax.random.key(1), pretrained.init(key))
    np.testing.assert_array_equal(unpretrained_xs, online_xs)


def test_pretrain_fit_recovers_a_known_lengthscale():
    # A draw of a GP with lengthscales (0.15, 0.6), signal variance 1, noise variance 1e-2.
    rng = np.random.default_rng(0)
    n, true_lengthscale = 200, np.array([0.15, 0.6])
    x = rng.uniform(size=(n, DIM))
    diff = (x[:, None, :] - x[None, :, :]) / true_lengthscale
    cov = np.exp(-0.5 * np.sum(diff**2, axis=-1)) + 1e-2 * np.eye(n)
    g = np.linalg.cholesky(cov) @ rng.normal(size=n)
    opt = factories.make_gp_homo(DIM, BUDGET, pretrain_points=n, fit_restarts=3, fit_steps=60)
    state = jax.jit(opt.pretrain.fit)(
        jax.random.key(0),
        opt.init(jax.random.key(0)),
        jnp.asarray(x, jnp.float32),
        jnp.asarray(g, jnp.float32),
    )
    lengthscale, _, noise_var = hyperparameters.unpack_homoscedastic(state.hyper)
    np.testing.assert_allclose(np.asarray(lengthscale), true_lengthscale, rtol=0.35)
    assert float(noise_var) < 0.1  # the noise is 1 % of the signal (in standardised units)


@pytest.mark.slow  # two GP fits compiled; the loop's wiring is tested in tests/test_loop.py
def test_pretrain_states_evaluates_once_and_fits_each_method_on_its_rows():
    homo = factories.make_gp_homo(DIM, BUDGET, pretrain_points=8, **SMALL)
    hetero = factories.make_gp_hetero(DIM, BUDGET, pretrain_points=5, svi_steps=20, **SMALL)
    rand = registry.make("random", DIM, BUDGET)
    optimisers, ids = [rand, homo, hetero], [0, 3, 4]
    key = jax.random.key(5)
    states = [opt.init(key) for opt in optimisers]
    calls = []

    def evaluate(keys, x):
        calls.append(x.shape)
        return pretrain_evaluate(keys, x)

    @jax.jit  # one compilation: the fits run under jit, as in a loop
    def pretrain(key, states):
        return pretraining.pretrain_states(key, optimisers, ids, states, evaluate, DIM)

    fitted, sample = pretrain(key, states)
    assert calls == [(8, DIM)]  # one batched call, for the largest request
    np.testing.assert_array_equal(fitted[0].x, states[0].x)  # random search: nothing to fit
    np.testing.assert_array_equal(pretraining.pretrain_points(key, DIM, 5), sample.x[:5])
    _, _, fit_key = pretraining.pretrain_keys(key)
    alone = jax.jit(homo.pretrain.fit)(jax.random.fold_in(fit_key, 3), states[1], *sample)
    np.testing.assert_allclose(fitted[1].hyper, alone.hyper, rtol=1e-5, atol=1e-6)
    assert bool(fitted[2].pretrained) and not np.allclose(fitted[2].hetero.noise_coef, 0.0)
    np.testing.assert_allclose(fitted[2].target.shift, jnp.mean(sample.g[:5]), rtol=1e-5)
    # The stream is the pre-collection's own, not the initial design's (fold_in 0x7FFFFFFF).
    design = jax.random.uniform(jax.random.fold_in(key, 0x7FFFFFFF), (8, DIM))
    assert not np.allclose(design, sample.x)

    none, empty = pretraining.pretrain_states(key, [rand], [0], states[:1], evaluate, DIM)
    assert none == (states[0],) and empty.x.shape == (0, DIM) and len(calls) == 1
