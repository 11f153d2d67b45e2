"""``Optimiser.recommend``: the told point each method's own model ranks best.

Every model-based optimiser of the registry has one (random search has none); before
its model is ready it gives the best observed point, and it is a pure jittable function
of the key and the state.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from amppi.optim import NAMES, make
from amppi.optim.base import best_observed, best_ranked
from amppi.optim.batch import with_batch_rule
from amppi.optim.gp.hyperparameters import LENGTHSCALE_BOUNDS, NOISE_VAR_BOUNDS, SIGNAL_VAR_BOUNDS
from amppi.optim.gp.regression import TargetScale
from tests.optim.conftest import FAST_OPTIONS, observations

DIM, CAPACITY, NUM_INITIAL = 2, 24, 5
GP_SMALL = dict(fit_restarts=2, fit_steps=30)
OPTIONS = {**FAST_OPTIONS, "gp-homo": GP_SMALL, "gp-hetero": dict(GP_SMALL, svi_steps=50)}
# The buffer methods checked for quality: one of each model (the variants share the code).
BUFFER_METHODS = ("bore-mlp", "bore-rf", "gp-homo", "tpe")
# How far down the ranking by g the recommendation may be, of the 12 told points (a
# uniform choice of a told point passes with probability 3/12 or 2/12). BORE labels the
# best ceil(gamma_13 * 12) = 4 positive (gamma_13 ~ 0.27 with a budget of 24) and ranks
# by its classifier; measured on keys 0-5: ranks 0-1 for BORE-MLP, 0 for the others.
TOP = {"bore-mlp": 3, "bore-rf": 3, "gp-homo": 2, "gp-hetero": 2, "tpe": 3}

# Twelve spread points of the square; the quadratic's optimum is told point 5.
TOLD_X = np.random.default_rng(0).uniform(size=(12, DIM)).astype(np.float32)
OPTIMUM = 5
TOLD_G = -np.sum((TOLD_X - TOLD_X[OPTIMUM]) ** 2, axis=1)


@pytest.fixture(scope="module")
def recommenders():
    """name -> (optimiser, jitted recommend), built and compiled once per name."""
    cache = {}

    def get(name: str):
        if name not in cache:
            opt = make(name, DIM, CAPACITY, num_initial=NUM_INITIAL, **OPTIONS.get(name, {}))
            cache[name] = opt, jax.jit(opt.recommend)
        return cache[name]

    return get


def _state(opt, obs):
    """The optimiser's state holding the buffer ``obs`` (GP-BO wraps it)."""
    state = opt.init(jax.random.key(0))
    return state._replace(obs=obs) if hasattr(state, "obs") else obs


def _told_row(x: np.ndarray) -> int:
    """The index of the told point equal to ``x``; fails when ``x`` is none of them."""
    matches = np.flatnonzero(np.all(TOLD_X == np.asarray(x), axis=1))
    assert matches.size == 1, f"{x} is not a told point"
    return int(matches[0])


def test_every_model_based_method_has_recommend_and_random_search_none():
    for name in NAMES:
        opt = make(name, DIM, CAPACITY, **OPTIONS.get(name, {}))
        assert (opt.recommend is None) == (name == "random"), name
        # a batch rule rebuilds the optimiser: the recommendation stays
        assert with_batch_rule(opt, "independent").recommend is opt.recommend


@pytest.mark.parametrize("name", (*BUFFER_METHODS, "gp-hetero"))
def test_recommend_is_a_told_point_near_the_top(recommenders, name):
    opt, recommend = recommenders(name)
    x = recommend(jax.random.key(1), _state(opt, observations(TOLD_X, TOLD_G, CAPACITY)))
    rank = int(np.sum(TOLD_G > TOLD_G[_told_row(x)]))  # 0: the best told point
    assert rank < TOP[name], f"{name} recommends the point ranked {rank} by g"


@pytest.mark.parametrize("name", BUFFER_METHODS)
def test_before_the_model_is_ready_recommend_is_the_best_observed(recommenders, name):
    opt, recommend = recommenders(name)
    key = jax.random.key(2)
    few = observations(TOLD_X[:3], [0.2, np.nan, 0.7], CAPACITY)  # 2 valid < NUM_INITIAL
    np.testing.assert_array_equal(recommend(key, _state(opt, few)), TOLD_X[2])
    failed = observations(TOLD_X[:2], [np.nan, -np.inf], CAPACITY)
    assert np.all(np.isnan(recommend(key, _state(opt, failed))))


@pytest.mark.parametrize("name", ("bore-mlp", "gp-homo"))
def test_recommend_is_jittable_and_deterministic_given_the_key(recommenders, name):
    opt, recommend = recommenders(name)
    state = _state(opt, observations(TOLD_X, TOLD_G, CAPACITY))
    key = jax.random.key(3)
    first, again = recommend(key, state), recommend(key, state)
    np.testing.assert_array_equal(first, again)
    # it lives in a scan like ask and tell (the state is read, never changed)
    scanned = jax.lax.scan(lambda s, k: (s, recommend(k, s)), state, key[None])[1][0]
    np.testing.assert_array_equal(scanned, first)


def _unconstrained(value: float, bounds: tuple[float, float]) -> float:
    """The inverse of the GP's ``_from_unit``: a hyper-parameter's unconstrained value."""
    low, high = np.log(bounds[0]), np.log(bounds[1])
    fraction = (np.log(value) - low) / (high - low)
    return float(np.log(fraction / (1.0 - fraction)))


def test_gp_recommend_ranks_by_the_held_posterior_mean_not_the_best_noisy_g(recommenders):
    # A lone best g (1.2) in a ring of bad points (-1), and a cluster of good ones (~0.9)
    # elsewhere; with the held pretrained fit (lengthscale 0.3, noise variance 0.5) the
    # posterior mean explains the lone value as noise and prefers the cluster.
    ring = 0.2 + 0.06 * np.array([[1, 0], [-1, 0], [0, 1], [0, -1], [1, 1]])
    cluster = 0.75 + 0.05 * np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1]])
    x = np.concatenate([[[0.2, 0.2]], ring, cluster]).astype(np.float32)
    g = np.r_[1.2, np.full(5, -1.0), 0.9, 0.85, 0.8, 0.85, 0.8].astype(np.float32)
    hyper = jnp.asarray(
        [_unconstrained(0.3, LENGTHSCALE_BOUNDS)] * DIM
        + [_unconstrained(1.0, SIGNAL_VAR_BOUNDS), _unconstrained(0.5, NOISE_VAR_BOUNDS)],
        jnp.float32,
    )
    opt, recommend = recommenders("gp-homo")
    held = opt.init(jax.random.key(0))._replace(
        obs=observations(x, g, CAPACITY),
        hyper=hyper,
        fitted=jnp.asarray(True),
        pretrained=jnp.asarray(True),
        target=TargetScale(jnp.zeros(()), jnp.ones(())),
    )
    chosen = np.asarray(recommend(jax.random.key(4), held))
    np.testing.assert_array_equal(best_observed(held.obs), x[0])
    assert np.any(np.all(x[6:] == chosen, axis=1)), f"{chosen} is not in the good cluster"


def test_cmaes_recommends_its_mean_in_the_cube():
    opt = make("cmaes", DIM, CAPACITY, num_initial=3)
    ask, tell, recommend = jax.jit(opt.ask), jax.jit(opt.tell), jax.jit(opt.recommend)
    state = opt.init(jax.random.key(0))
    told = []
    for i in range(12):
        x, state = ask(jax.random.key(i), state)
        g = -jnp.sum((x - 0.3) ** 2)
        state, told = tell(state, x, g), [*told, (np.asarray(x), float(g))]
        chosen = np.asarray(recommend(jax.random.key(0), state))
        assert np.all((chosen >= 0) & (chosen <= 1))
        np.testing.assert_array_equal(chosen, np.clip(state.mean, 0, 1))
        if i < 3:  # the initial design: the best point told so far
            np.testing.assert_array_equal(chosen, max(told, key=lambda t: t[1])[0])


def test_best_ranked_breaks_ties_and_nan_scores_by_g():
    obs = observations(TOLD_X[:4], [0.1, 0.9, np.nan, 0.5], CAPACITY)
    score = jnp.zeros(CAPACITY).at[:4].set(jnp.array([3.0, 1.0, 9.0, 3.0]))
    np.testing.assert_array_equal(best_ranked(obs, score), TOLD_X[3])  # tie 3.0: larger g
    nan_score = jnp.full(CAPACITY, jnp.nan)
    np.testing.assert_array_equal(best_ranked(obs, nan_score), TOLD_X[1])
