"""The ask/tell contract, checked for every optimiser of the registry.

Each optimiser must: give the same points in a Python loop of jitted ask/tell as in one
``lax.scan``; ask only finite points of ``[0, 1]^d``; survive NaN and infinite
objectives (recorded as failed); depend on its key; reject bad sizes at construction.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from amppi.optim import NAMES, Optimiser, make, registry
from tests.optim.conftest import FAST_OPTIONS, factory

DIM, BUDGET, NUM_INITIAL = 2, 8, 3
NAN, INF = float("nan"), float("inf")
# Values told instead of the objective's at some steps (NaN in KEEP: tell the objective).
FAILURES = jnp.array([NAN, INF, -INF, NAN, NAN, NAN, INF, NAN])
KEEP = jnp.array([True, False, False, True, False, True, False, True])
# The -map GP variants are their base factories with other option values (checked in
# test_gp.py, whose asks cover those options' code paths); compiling their asks here
# again would cost CI about a minute for no new path.
CONTRACT_NAMES = tuple(name for name in NAMES if not name.endswith("-map"))


def quadratic(x: jax.Array) -> jax.Array:
    return -jnp.sum((x - 0.3) ** 2)


@pytest.fixture(scope="module", params=CONTRACT_NAMES)
def compiled(request: pytest.FixtureRequest):
    """(name, optimiser, jitted ask, jitted tell), built once per registry name."""
    name = request.param
    opt = factory(name)(DIM, BUDGET, num_initial=NUM_INITIAL, **FAST_OPTIONS.get(name, {}))
    return name, opt, jax.jit(opt.ask), jax.jit(opt.tell)


def _scan_run(opt: Optimiser, key: jax.Array, keep: jax.Array, told: jax.Array) -> jax.Array:
    """All asked points of one run; step i tells quadratic(x) if keep[i], else told[i]."""
    init_key, key = jax.random.split(key)

    def body(state, inputs):
        key, keep_i, told_i = inputs
        x, state = opt.ask(key, state)
        return opt.tell(state, x, jnp.where(keep_i, quadratic(x), told_i)), x

    inputs = (jax.random.split(key, BUDGET), keep, told)
    return jax.lax.scan(body, opt.init(init_key), inputs)[1]


_jit_scan_run = jax.jit(_scan_run, static_argnums=0)
_jit_quadratic = jax.jit(quadratic)
ALL_KEPT = (jnp.ones(BUDGET, bool), jnp.zeros(BUDGET))


def test_scan_matches_python_loop(compiled) -> None:
    _, opt, ask, tell = compiled
    key = jax.random.key(0)
    init_key, run_key = jax.random.split(key)
    state = opt.init(init_key)
    looped = []
    for step_key in jax.random.split(run_key, BUDGET):
        x, state = ask(step_key, state)
        state = tell(state, x, _jit_quadratic(x))  # as the scan computes it, to the ulp
        looped.append(x)
    scanned = _jit_scan_run(opt, key, *ALL_KEPT)
    np.testing.assert_allclose(np.stack(looped), scanned, atol=1e-5)


def test_points_are_finite_and_in_unit_cube(compiled) -> None:
    _, opt, _, _ = compiled
    xs = np.asarray(_jit_scan_run(opt, jax.random.key(1), *ALL_KEPT))
    assert xs.shape == (BUDGET, DIM)
    assert np.all(np.isfinite(xs)) and np.all((xs >= 0.0) & (xs <= 1.0))


@pytest.mark.parametrize("all_fail", [False, True], ids=["some-fail", "all-fail"])
def test_non_finite_objectives_are_tolerated(compiled, all_fail: bool) -> None:
    _, opt, _, _ = compiled
    keep = jnp.zeros(BUDGET, bool) if all_fail else KEEP
    xs = np.asarray(_jit_scan_run(opt, jax.random.key(2), keep, FAILURES))
    assert np.all(np.isfinite(xs)), xs
    assert np.all((xs >= 0.0) & (xs <= 1.0)), xs


def test_different_keys_give_different_points(compiled) -> None:
    _, opt, _, _ = compiled
    a = np.asarray(_jit_scan_run(opt, jax.random.key(3), *ALL_KEPT))
    b = np.asarray(_jit_scan_run(opt, jax.random.key(4), *ALL_KEPT))
    assert not np.allclose(a, b)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize(
    ("dim", "budget", "num_initial", "field"),
    [(0, 8, 3, "dim"), (2, 0, 0, "budget"), (2, 8, 9, "num_initial"), (2, 8, -1, "num_initial")],
)
def test_factory_rejects_bad_sizes(
    name: str, dim: int, budget: int, num_initial: int, field: str
) -> None:
    with pytest.raises(ValueError, match=field):
        factory(name)(dim, budget, num_initial=num_initial)


def test_registry_names() -> None:
    # The paper's methods first, in their old order (a method's index picks its random
    # stream in a sweep); our variants appended.
    paper = ("random", "bore-mlp", "bore-rf", "gp-homo", "gp-hetero", "tpe", "cmaes")
    assert NAMES == (*paper, "bore-mlp-local", "bore-rf-cap", "gp-homo-map", "gp-hetero-map")


def test_a_told_initial_design_is_used_before_any_ask(compiled) -> None:
    """The loop tells NUM_INITIAL design points, then asks: a model-based optimiser's
    first ask depends on the design's values (it uses them), and stays in the cube."""
    name, opt, ask, tell = compiled
    design = jax.random.uniform(jax.random.key(5), (NUM_INITIAL, DIM))

    def first_ask(values: jax.Array) -> np.ndarray:
        state = opt.init(jax.random.key(6))
        for x, g in zip(design, values, strict=True):
            state = tell(state, x, g)
        return np.asarray(ask(jax.random.key(7), state)[0])

    a = first_ask(jax.vmap(quadratic)(design))
    b = first_ask(-jax.vmap(quadratic)(design))
    assert np.all(np.isfinite(a)) and np.all((a >= 0.0) & (a <= 1.0))
    if name == "random":
        np.testing.assert_array_equal(a, b)
    else:
        assert not np.array_equal(a, b), name


def test_unknown_name_lists_valid_names() -> None:
    with pytest.raises(ValueError, match="unknown optimiser 'nope'.*bore-mlp.*cmaes"):
        make("nope", 2, 8)
    with pytest.raises(ValueError, match="random"):
        registry.get("BORE")


def test_make_passes_options() -> None:
    opt = make("bore-mlp", DIM, BUDGET, num_initial=BUDGET, epochs=1)
    assert isinstance(opt, Optimiser)
    with pytest.raises(ValueError, match="epochs"):
        make("bore-mlp", DIM, BUDGET, epochs=0)
    with pytest.raises(ValueError, match="epochs"):  # forwarded through bore-mlp-local
        make("bore-mlp-local", DIM, BUDGET, epochs=0)


@pytest.mark.parametrize("name", NAMES)
def test_an_unknown_option_is_named_in_the_error(name):
    with pytest.raises(ValueError, match=f"unknown option 'bogus' for optimiser '{name}'"):
        make(name, 2, 10, bogus=1)


@pytest.mark.parametrize("name", NAMES)
def test_every_option_is_listed_and_num_initial_among_them(name):
    names = registry.option_names(name)
    assert "num_initial" in names
    assert len(set(names)) == len(names)


def test_forwarded_options_are_listed():
    # bore-mlp-local passes **options to bore-mlp, which passes them to make_bore.
    names = registry.option_names("bore-mlp-local")
    assert {"saturation", "epochs", "gamma_start", "min_distance"} <= set(names)
    assert "classifier" not in names
