"""The shared pieces of every optimiser: argument checks, the observation buffer's
optimiser, the model-or-uniform ask, and signatures of forwarding factories."""

from __future__ import annotations

import inspect
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from amppi.optim.acquisition import EvolutionConfig, GradientConfig
from amppi.optim.base import (
    check_at_most,
    check_int,
    check_non_negative,
    check_positive,
    check_probability,
    enough_valid,
    forwards_options,
    model_or_uniform,
    observing,
    uniform,
)
from amppi.optim.classifiers.forest import ForestConfig
from amppi.optim.classifiers.mlp import MLPConfig

NAN, INF = float("nan"), float("inf")


@pytest.mark.parametrize(
    ("check", "good", "bad"),
    [
        (partial(check_int, "n", low=1), [1, 7, np.int32(3)], [0, -1, True, 2.0, "3", None]),
        (partial(check_positive, "x"), [1e-9, 3, 0.5], [0, -1.0, NAN, INF, True, "1", None]),
        (partial(check_non_negative, "x"), [0, 0.0, 2.5], [-1e-9, NAN, INF, True, False, None]),
        (partial(check_probability, "p"), [0.5, 1e-6], [0.0, 1.0, -0.1, NAN, True, None]),
        (
            partial(check_probability, "p", zero=True),
            [0.0, 0.99],
            [1.0, -0.1, NAN, False, None],
        ),
    ],
)
def test_checks_accept_good_values_and_name_the_field_for_bad_ones(check, good, bad):
    for value in good:
        check(value)
    for value in bad:
        with pytest.raises(ValueError, match=r"^[nxp] must be .*got"):
            check(value)


def test_check_at_most_names_both_fields():
    check_at_most("a", 3, "b", 3)
    with pytest.raises(ValueError, match=r"a must be <= b \(3\), got 4"):
        check_at_most("a", 4, "b", 3)


@pytest.mark.parametrize(
    ("config", "options", "field"),
    [
        (GradientConfig, {"learning_rate": True}, "learning_rate"),  # a bool is no number
        (GradientConfig, {"num_candidates": 2.5}, "num_candidates"),
        (GradientConfig, {"num_starts": 9, "num_candidates": 8}, "num_starts"),
        (EvolutionConfig, {"scale": True}, "scale"),
        (EvolutionConfig, {"num_rounds": 0}, "num_rounds"),
        (MLPConfig, {"hidden": (32, 0)}, "hidden"),
        (MLPConfig, {"hidden": ()}, "hidden"),
        (MLPConfig, {"epochs": True}, "epochs"),
        (MLPConfig, {"learning_rate": 0.0}, "learning_rate"),
        (ForestConfig, {"depth": 0}, "depth"),
    ],
)
def test_configs_use_the_shared_checks(config, options, field):
    with pytest.raises(ValueError, match=field):
        config(**options)


def test_observing_records_every_tell_and_asks_its_own_point():
    opt = observing(2, 4, lambda key, obs: (jnp.full(2, 0.25), obs))
    state = opt.init(jax.random.key(0))
    assert int(state.count) == 0 and state.x.shape == (4, 2)
    state = opt.tell(state, jnp.array([0.1, 0.2]), jnp.asarray(1.0))
    state = opt.tell(state, jnp.array([0.3, 0.4]), jnp.asarray(jnp.nan))
    assert int(state.count) == 2
    np.testing.assert_array_equal(state.x[:2], jnp.array([[0.1, 0.2], [0.3, 0.4]]))
    x, same = opt.ask(jax.random.key(1), state)
    np.testing.assert_array_equal(x, [0.25, 0.25])
    assert same is state


def test_model_or_uniform_waits_for_enough_valid_points():
    opt = observing(2, 8, model_or_uniform(2, enough_valid(2), lambda k, s: (jnp.zeros(2), s)))
    ask = jax.jit(opt.ask)
    state = opt.tell(opt.init(jax.random.key(0)), jnp.zeros(2), jnp.asarray(1.0))
    state = opt.tell(state, jnp.zeros(2), jnp.asarray(jnp.inf))  # failed: not valid
    key = jax.random.key(3)
    x, _ = ask(key, state)
    np.testing.assert_array_equal(x, uniform(jax.random.split(key)[0], 2))
    x, _ = ask(key, opt.tell(state, jnp.zeros(2), jnp.asarray(0.5)))
    np.testing.assert_array_equal(x, [0.0, 0.0])


def test_forwards_options_lists_the_targets_keywords():
    def target(dim, budget, helper, *, a=1, b=2, **rest):
        return a, b

    @forwards_options(target)
    def factory(dim, budget, *, b=3, c=4, **options):
        return target(dim, budget, None, b=b, **options)

    parameters = inspect.signature(factory).parameters
    assert list(parameters) == ["dim", "budget", "b", "c", "a", "rest"]
    assert parameters["b"].default == 3 and parameters["a"].default == 1
    assert factory(1, 2, a=5) == (5, 3)
