"""``minimize`` / ``maximize`` on plain Python functions."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from amppi.optim import OptimizeResult, maximize, minimize
from amppi.spaces import Box, Dim

BOUNDS = [(-5.0, 5.0), (-5.0, 5.0)]


def bowl(x: np.ndarray) -> float:
    return float((x[0] - 1.0) ** 2 + (x[1] + 2.0) ** 2)


def test_minimize_finds_the_bottom_of_a_quadratic() -> None:
    res = minimize(bowl, BOUNDS, method="bore-mlp-local", budget=30, seed=0)
    assert isinstance(res, OptimizeResult) and res.success and res.method == "bore-mlp-local"
    assert res.fun < 0.5
    assert res.xs.shape == (30, 2) and res.ys.shape == (30,)
    np.testing.assert_allclose(res.ys, [bowl(x) for x in res.xs])
    assert res.fun == res.ys.min() and np.array_equal(res.x, res.xs[res.ys.argmin()])
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.fun = 0.0  # type: ignore[misc]


def test_maximize_returns_the_largest_value() -> None:
    res = maximize(lambda x: -bowl(x), BOUNDS, method="random", budget=20, seed=1)
    assert res.fun == res.ys.max()
    res_min = minimize(bowl, BOUNDS, method="random", budget=20, seed=1)
    np.testing.assert_allclose(res.xs, res_min.xs)  # same seed, same points


def test_same_seed_same_run_different_seed_different_run() -> None:
    a = minimize(bowl, BOUNDS, method="bore-rf", budget=8, seed=3, num_initial=3)
    b = minimize(bowl, BOUNDS, method="bore-rf", budget=8, seed=3, num_initial=3)
    c = minimize(bowl, BOUNDS, method="bore-rf", budget=8, seed=4, num_initial=3)
    np.testing.assert_array_equal(a.xs, b.xs)
    assert not np.allclose(a.xs, c.xs)


def test_bounds_as_box_with_log_scale() -> None:
    box = Box((Dim("lam", 0.01, 50.0, log=True), Dim("sigma", 1.0, 10.0)))
    res = minimize(lambda x: (math.log(x[0]) - 0.0) ** 2 + x[1], box, method="random", budget=15)
    assert np.all((res.xs[:, 0] >= 0.01) & (res.xs[:, 0] <= 50.0))
    assert np.all((res.xs[:, 1] >= 1.0) & (res.xs[:, 1] <= 10.0))


def test_non_finite_returns_are_failed_and_never_best() -> None:
    values = iter([math.nan, -math.inf, 3.0, math.inf, 2.0, np.float32(5.0)])
    res = minimize(lambda x: next(values), BOUNDS, method="random", budget=6)
    assert res.fun == 2.0 and res.success
    assert np.isnan(res.ys[0]) and res.ys[1] == -math.inf


def test_all_failed_is_reported() -> None:
    res = minimize(lambda x: math.nan, BOUNDS, method="bore-rf", budget=6, num_initial=2)
    assert not res.success and math.isnan(res.fun) and np.all(np.isnan(res.x))
    assert np.all(np.isfinite(res.xs))


@pytest.mark.parametrize(
    ("value", "error", "message"),
    [
        (None, TypeError, r"fun call 3 .* must return a real number, got None"),
        ("1.0", TypeError, r"fun call 3 .*got '1.0'"),
        (True, TypeError, r"fun call 3 .*got True"),
        (1 + 2j, TypeError, r"fun call 3 .*got \(1\+2j\)"),
        (np.ones(2), ValueError, r"fun call 3 .*scalar, got an array of shape \(2,\)"),
    ],
)
def test_bad_returns_raise_clear_errors(value: object, error: type, message: str) -> None:
    calls = iter([1.0, np.float64(2.0), value])
    with pytest.raises(error, match=message):
        minimize(lambda x: next(calls), BOUNDS, method="random", budget=5)


def test_zero_dimensional_arrays_are_accepted() -> None:
    res = minimize(lambda x: np.asarray(bowl(x)), BOUNDS, method="random", budget=3)
    assert res.success


def test_unknown_method_lists_valid_names() -> None:
    with pytest.raises(ValueError, match="unknown optimiser 'lbfgs'.*bore-mlp"):
        minimize(bowl, BOUNDS, method="lbfgs")


def test_invalid_bounds_and_budget_are_rejected() -> None:
    with pytest.raises(ValueError, match="low must be < high"):
        minimize(bowl, [(1.0, 0.0)], method="random")
    with pytest.raises(ValueError, match="budget"):
        minimize(bowl, BOUNDS, method="random", budget=0)
