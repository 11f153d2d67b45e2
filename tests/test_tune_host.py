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


def test_tune_says_how_many_evaluations_failed(capsys):
    """The true system diverges: every g is NaN, and tune says so (as tune_host does),
    in a warning and on its progress line (g per iteration, rollouts with the chunk)."""
    from amppi.tuning.progress import percent
    from tests.reliability.test_nonfinite import diverging_pendulum

    task = diverging_pendulum(threshold=0.5)
    sizes = dict(num_samples=4, horizon=3, num_episodes=1, episode_length=5)
    with pytest.warns(UserWarning, match=r"tune: 3 of 3 evaluations failed .*every evaluation"):
        result = amppi.tune(task, "random", iterations=3, num_initial=0, progress=True, **sizes)
    assert np.isnan(result.history.g).all()
    bad = int(result.history.nonfinite_rollouts.sum())
    assert bad > 0
    assert (
        capsys.readouterr()
        .err.splitlines()[-1]
        .endswith(
            f", failed g: random 3/3 (100 %); non-finite rollouts: random {percent(bad, 3 * 20)}"
        )
    )  # 3 evaluations of K x n_e x n_s = 4 x 1 x 5 rollouts


def _objective(phi, psi):
    """A cheap, deterministic g of (phi, psi)."""
    return -((phi.temperature - 1.0) ** 2) - phi.noise_std - float(np.sum(psi.std))


class _Interrupted(Exception):
    """What the flaky objective raises, as a crashed simulator would."""


class _Flaky:
    """``_objective``, raising on call ``fail_at`` (1-based); every returned call kept."""

    def __init__(self, calls: list, fail_at: int | None = None):
        self.calls, self.fail_at, self.count = calls, fail_at, 0

    def __call__(self, phi, psi):
        self.count += 1
        if self.count == self.fail_at:
            raise _Interrupted(f"simulator crashed on call {self.count}")
        self.calls.append((phi.temperature, phi.noise_std, *psi.mean, *psi.std))
        return _objective(phi, psi)


@pytest.mark.parametrize(
    ("design", "fails"),
    [
        # 2 seeds x 2 methods x batch 2 = 8 calls an iteration, after 2 x 2 design calls:
        # stop inside the design (call 3), then inside iteration 3 (its 3rd call).
        (dict(num_initial=2, batch=2), (3, 4 + 8 + 3 - 2)),
        # the worst of 3 points as iteration 0 (6 calls), then 4 calls an iteration.
        (dict(num_initial=3, initial_design="worst"), (5, 6 + 4 + 2 - 4)),
    ],
)
def test_a_run_into_out_resumes_where_evaluate_failed_and_equals_an_uninterrupted_one(
    tmp_path, design, fails
):
    from amppi.outer_loop import checkpoint
    from amppi.tuning import storage

    run = dict(methods=["random", "cmaes"], iterations=5, seeds=2, progress=False, **design)
    reference = []
    whole = amppi.tune_host(_Flaky(reference), "pendulum", **run)
    out = tmp_path / "run"
    calls = []
    saved = 0
    for fail_at in fails:
        with pytest.raises(_Interrupted) as caught:
            amppi.tune_host(_Flaky(calls, fail_at), "pendulum", **run, out=out)
        saved += fail_at - 1
        note = caught.value.__notes__[-1]
        assert f"{saved} evaluations are saved in {out / storage.CHECKPOINT_FILE}" in note
        assert f"call tune_host again with the same settings and out='{out}'" in note
        assert f"to go on from evaluation {saved + 1}" in note
        assert checkpoint.read_manifest(out / storage.CHECKPOINT_FILE)["evaluations"] == saved
    resumed = amppi.tune_host(_Flaky(calls), "pendulum", **run, out=out)

    assert calls == reference  # every evaluation once, in the uninterrupted order
    for field, values in whole.history._asdict().items():
        np.testing.assert_array_equal(getattr(resumed.history, field), values)
    assert {m: resumed.best[m].g for m in run["methods"]} == {
        m: whole.best[m].g for m in run["methods"]
    }
    assert amppi.TuneResult.load(out).best["cmaes"].g == whole.best["cmaes"].g

    again = []  # complete: the same result, evaluate not called
    done = amppi.tune_host(_Flaky(again), "pendulum", **run, out=out)
    assert again == [] and np.array_equal(done.history.g, whole.history.g)


def test_a_changed_setting_or_another_runner_is_refused_in_one_line(tmp_path):
    from amppi.outer_loop import checkpoint

    run = dict(methods="random", iterations=3, num_initial=1, progress=False)
    out = tmp_path / "run"
    with pytest.raises(_Interrupted):
        amppi.tune_host(_Flaky([], 2), "pendulum", **run, out=out)
    with pytest.raises(checkpoint.CheckpointError, match=r"iterations: 3 there, 4 now") as caught:
        amppi.tune_host(_objective, "pendulum", **{**run, "iterations": 4}, out=out)
    assert "\n" not in str(caught.value) and "Call tune_host with the settings" in str(caught.value)
    with pytest.raises(checkpoint.CheckpointError, match=r"seeds: \[0\] there, \[0, 1\] now"):
        amppi.tune_host(_objective, "pendulum", **run, seeds=2, out=out)
    with pytest.raises(checkpoint.CheckpointError, match=r'runner: "tune_host" there, "tune" now'):
        amppi.tune("pendulum", **run, out=out)
    (tmp_path / "file").write_text("")
    with pytest.raises(ValueError, match=r"out='.*file' is a file; out names the run's folder"):
        amppi.tune_host(_objective, "pendulum", **run, out=tmp_path / "file")


def test_an_exception_before_anything_was_saved_says_so(tmp_path):
    with pytest.raises(_Interrupted) as caught:
        _tune(_Flaky([], 1), out=tmp_path / "run")
    assert "holds no evaluation yet: a later call starts anew" in caught.value.__notes__[-1]
    assert len(_tune(_objective, out=tmp_path / "run").history.g[0, 0]) == 3
    with pytest.raises(_Interrupted) as caught:
        _tune(_Flaky([], 2))
    assert "give out=FOLDER" in caught.value.__notes__[-1]


def test_the_initial_design_shows_progress_before_its_first_evaluation(capsys):
    seen = []

    def evaluate(phi, psi):
        seen.append(capsys.readouterr().err)
        return _objective(phi, psi)

    amppi.tune_host(evaluate, "pendulum", "random", iterations=3, num_initial=2, progress=True)
    assert (
        "tune_host pendulum (1 method x 1 seed): evaluating the initial design, 2 points"
        in (seen[0])
    )
    assert "0/3" in seen[0] and "1/3" in seen[1]  # the bar, open before the first call
    assert "3/3 iterations" in capsys.readouterr().err


class _EveryThird(_Flaky):
    """``_Flaky`` whose every third call of the runs sharing ``calls`` returns NaN."""

    def __call__(self, phi, psi):
        value = super().__call__(phi, psi)
        return np.nan if len(self.calls) % 3 == 0 else value


def test_the_progress_line_counts_each_evaluation_once_per_method(tmp_path, capsys):
    """2 seeds x 2 design points shared by both methods (calls 1-4), then 2 iterations
    of 2 seeds x 2 methods (calls 5-12); calls 3, 6, 9 and 12 fail: the design's call 3
    counts for both methods, 9 for random, 6 and 12 for cmaes. An interrupted and
    resumed run (in the design, then in iteration 3) counts each call once as well."""
    run = dict(methods=["random", "cmaes"], iterations=4, seeds=2, num_initial=2, progress=True)
    expected = "failed g: random 2/8 (25 %), cmaes 3/8 (37.5 %)"
    with pytest.warns(UserWarning, match="5 of 16 evaluations failed"):
        whole = amppi.tune_host(_EveryThird([]), "pendulum", **run)
    assert [int(np.isnan(g).sum()) for g in whole.history.g] == [2, 3]
    assert capsys.readouterr().err.splitlines()[-1].endswith(f", {expected}")

    calls, out = [], tmp_path / "run"
    for fail_at in (3, 2 + 4 + 2):
        with pytest.raises(_Interrupted):
            amppi.tune_host(_EveryThird(calls, fail_at), "pendulum", **run, out=out)
    capsys.readouterr()
    with pytest.warns(UserWarning, match="5 of 16 evaluations failed"):
        amppi.tune_host(_EveryThird(calls), "pendulum", **run, out=out)
    assert len(calls) == 12
    assert capsys.readouterr().err.splitlines()[-1].endswith(f", {expected}")
