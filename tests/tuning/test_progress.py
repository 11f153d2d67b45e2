"""The progress line's failed evaluations: each method's share of non-finite g and
rollouts, counted by the one function the sweep's closing summary uses too."""

import io

import numpy as np
import pytest

from amppi.tuning.progress import Failures, Progress, failure_text, failures

NAN, INF = float("nan"), float("inf")


def ticking():
    """A clock that advances 1 s a call: no test here reads real time."""
    times = iter(range(10_000))
    return lambda: float(next(times))


def progress(methods=(), rollouts_per_evaluation=None, enabled=True):
    stream = io.StringIO()
    made = Progress(
        4,
        "run",
        enabled,
        methods=methods,
        rollouts_per_evaluation=rollouts_per_evaluation,
        clock=ticking(),
        stream=stream,
    )
    return made, stream


def test_failures_counts_non_finite_g_and_the_rollouts_that_were_counted():
    found = failures([[-1.0, NAN], [INF, -2.0]], [[0, 5], [-1, 3]])
    assert found == Failures(evaluations=4, failed=2, counted=3, rollouts=8)
    assert failures() == Failures() and failures(g=[-1.0]) == Failures(1, 0, 0, 0)
    assert failures([NAN]) + failures(None, [2, 0]) == Failures(1, 1, 2, 2)


def test_the_final_line_names_only_the_methods_with_failures_and_their_shares():
    run, stream = progress(("random", "bore-mlp", "tpe"), rollouts_per_evaluation=100)
    run.start()
    g = np.array([[[-1.0, NAN], [-2.0, -3.0], [NAN, NAN]]])  # (seeds, methods, rows)
    rollouts = np.array([[[0, 100], [0, 0], [7, 0]]])
    run(np.arange(2), g, rollouts)
    run(2, np.array([[[-4.0], [-5.0], [-6.0]]]), np.array([[[0], [0], [1]]]))
    line = run.close()
    assert line.endswith(
        ", best g -1, failed g: random 1/3 (33.3 %), tpe 2/3 (66.7 %); "
        "non-finite rollouts: random 33.3 %, tpe 2.67 %"
    )
    assert line.startswith("run: 3/4 iterations, run ") and stream.getvalue().endswith(line + "\n")
    assert (run.evaluations, run.failed) == (9, 3)


def test_the_bar_shows_the_failures_as_they_come():
    run, stream = progress(("random", "tpe"))
    run.start()
    run(0, np.array([[[-1.0], [NAN]]]))
    assert run.bar.postfix == "best g -1, failed g: tpe 1/1 (100 %)"
    run(1, np.array([[[-2.0], [-3.0]]]))
    assert run.bar.postfix == "best g -1, failed g: tpe 1/2 (50 %)"
    run.close()
    assert "failed g: tpe 1/1 (100 %)" in stream.getvalue()  # drawn on the stream


def test_rollouts_may_come_after_their_g_and_without_a_size_are_counted():
    run, _ = progress(("random", "tpe"))
    run.start()
    run(np.arange(2), np.array([[[-1.0, -2.0], [-3.0, -4.0]]]))  # per iteration: g only
    assert run.failure_text() == ""
    run(np.zeros(0, int), None, np.array([[[0, 3], [0, 0]]]))  # the chunk's rollouts
    assert run.bar.postfix == "best g -1, non-finite rollouts: random 3"
    assert run.done == 2 and run.evaluations == 4
    assert run.close().endswith(", best g -1, non-finite rollouts: random 3")


def test_a_shared_initial_design_counts_for_every_method():
    run, _ = progress(("random", "tpe"))
    run(np.arange(2), np.array([[NAN, -1.0]]), shared=True)  # (seeds, design points)
    run(2, np.array([[[-2.0], [NAN]]]))
    assert run.per_method == {"random": Failures(3, 1), "tpe": Failures(3, 2)}
    assert run.failure_text() == "failed g: random 1/3 (33.3 %), tpe 2/3 (66.7 %)"


def test_without_method_names_the_line_counts_every_g_together():
    run, _ = progress()
    run(0, np.array([[-3.0, NAN], [-1.0, -2.0]]))
    assert run.failure_text() == "failed g: 1/4 (25 %)"


def test_the_line_stays_short_naming_at_most_three_methods():
    per_method = {f"m{i}": Failures(10, i + 1, 10, i + 1) for i in range(5)}
    assert failure_text(per_method, 10) == (
        "failed g: m0 1/10 (10 %), m1 2/10 (20 %), m2 3/10 (30 %), +2 more; "
        "non-finite rollouts: m0 1 %, m1 2 %, m2 3 %, +2 more"
    )
    assert failure_text({"m": Failures(10, 0, 10, 0)}, 10) == ""


def test_values_without_the_method_axis_are_refused():
    run, _ = progress(("random", "tpe"))
    with pytest.raises(ValueError, match=r"shaped \(\.\.\., 2 methods, rows\), got \(3,\)"):
        run(0, np.array([-1.0, -2.0, -3.0]))


def test_a_disabled_progress_counts_and_writes_nothing():
    run, stream = progress(("random",), enabled=False)
    run.start()
    run(0, np.array([[[NAN]]]))
    assert run.close().endswith("failed g: random 1/1 (100 %)") and stream.getvalue() == ""
