"""amppi.tune_host's contract with a user's g: what counts as a number, what a failure
keeps, and what it says."""

import numpy as np
import pytest

import amppi

RUN = dict(iterations=3, num_initial=0, progress=False)


def _tune(evaluate, **kwargs):
    return amppi.tune_host(evaluate, "pendulum", "random", **{**RUN, **kwargs})


@pytest.mark.parametrize(
    ("value", "match"),
    [
        (None, "did evaluate forget to return"),
        ("1.5", "must return a number"),
        (True, "must return a number"),
        (np.array([1.0, 2.0]), "must return a number"),
        (1e40, "beyond float32's range"),
    ],
)
def test_a_value_that_is_not_a_float32_number_is_refused(value, match):
    with pytest.raises(ValueError, match=match):
        _tune(lambda phi, psi: value)


def test_numbers_of_every_numeric_kind_are_taken():
    values = iter([np.float64(-1.5), 2, np.array(-0.25)])
    result = _tune(lambda phi, psi: next(values))
    np.testing.assert_array_equal(result.history.g[0, 0], np.float32([-1.5, 2.0, -0.25]))


def test_an_exception_keeps_the_finished_evaluations():
    calls = []

    def evaluate(phi, psi):
        calls.append(phi.temperature)
        if len(calls) == 7:
            raise RuntimeError("simulator crashed")
        return -float(len(calls))

    with pytest.raises(RuntimeError, match="simulator crashed") as caught:
        _tune(evaluate, iterations=10)
    partial = caught.value.partial_result
    np.testing.assert_array_equal(partial.history.g[0, 0], -np.arange(1.0, 7.0, dtype=np.float32))
    assert partial.best["random"].g == -1.0
    assert any("partial_result" in note for note in caught.value.__notes__)


def test_an_exception_before_any_evaluation_finished_keeps_none():
    def evaluate(phi, psi):
        raise KeyError("no robot")

    with pytest.raises(KeyError) as caught:
        _tune(evaluate)
    assert caught.value.partial_result is None


def test_failed_evaluations_are_counted_in_a_warning():
    values = iter([np.nan, -1.0, np.inf])
    with pytest.warns(UserWarning, match=r"2 of 3 evaluations failed .*random 2/3"):
        result = _tune(lambda phi, psi: next(values))
    assert np.isnan(result.history.g[0, 0, 0])
    with pytest.warns(UserWarning, match="every evaluation failed"):
        _tune(lambda phi, psi: np.nan)


def test_tune_says_how_many_evaluations_failed():
    """The true system diverges: every g is NaN, and tune says so (as tune_host does)."""
    from tests.reliability.test_nonfinite import diverging_pendulum

    task = diverging_pendulum(threshold=0.5)
    sizes = dict(num_samples=4, horizon=3, num_episodes=1, episode_length=5)
    with pytest.warns(UserWarning, match=r"tune: 3 of 3 evaluations failed .*every evaluation"):
        result = amppi.tune(task, "random", iterations=3, num_initial=0, progress=False, **sizes)
    assert np.isnan(result.history.g).all()
