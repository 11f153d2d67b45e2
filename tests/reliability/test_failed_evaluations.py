"""Failed evaluations say so: a sweep on a system whose step returns NaN warns per
system with the counts and cells, gives each method's shares on its progress line, and
exits 4 when a cell has no finite g."""

import pytest

from amppi.records import rows as result_rows
from amppi.study import cell_groups, sweep
from amppi.tuning.progress import percent
from tests.reliability.test_nonfinite import diverging_pendulum

ARGS = (
    "--systems pendulum --methods random --seeds 2 --iterations 3 --num-initial 1 "
    "--num-episodes 2 --episode-length 12 --num-samples 8"
).split()
ROLLOUTS = 8 * 2 * 12  # K x n_e x n_s behind one evaluation


def run(monkeypatch, tmp_path, threshold, progress=False):
    """``main`` on the pendulum whose state turns NaN for a rod longer than ``threshold``."""
    task = diverging_pendulum(threshold)
    monkeypatch.setattr(cell_groups, "task", lambda system, options=(): task)
    sweep.main([*ARGS, "--out", str(tmp_path), *([] if progress else ["--no-progress"])])


def progress_line(err: str) -> str:
    """The group's final progress line on stderr."""
    (line,) = [x for x in err.splitlines() if x.startswith("pendulum (1 method x 2 seeds): 3/3")]
    return line


def test_every_evaluation_failing_is_warned_and_exits_4_after_writing_everything(
    monkeypatch, tmp_path, capsys
):
    with pytest.raises(SystemExit) as exit_info:
        # the true rod (1.0) diverges: g is NaN
        run(monkeypatch, tmp_path, threshold=0.5, progress=True)
    assert exit_info.value.code == sweep.EXIT_FAILED == 4
    captured = capsys.readouterr()
    rows = result_rows.read_results(tmp_path / "results.csv")
    assert len(rows) == 2 * 3  # everything written first
    for name in ("manifest.json", "figure3.png", "table2.md", "stats.md"):
        assert (tmp_path / name).exists()
    assert "pendulum random: no finite g" in captured.out
    bad = sum(r["nonfinite_rollouts"] for r in rows)
    assert bad > 0
    warnings = [line for line in captured.err.splitlines() if line.startswith("warning: ")]
    assert warnings == [
        "warning: pendulum: 6 of 6 evaluations gave a non-finite g "
        "(random seed 0: 3 of 3, random seed 1: 3 of 3); "
        f"{bad} of {6 * ROLLOUTS} rollouts were non-finite"
    ]
    assert progress_line(captured.err).endswith(
        f", failed g: random 6/6 (100 %); non-finite rollouts: random {percent(bad, 6 * ROLLOUTS)}"
    )  # no best g: none was finite
    last = captured.err.strip().splitlines()[-1]
    assert last.startswith(
        "error: every evaluation of 2 cell(s) gave a non-finite g "
        "(pendulum random seed 0, pendulum random seed 1): the simulation diverges"
    )


def test_a_finite_g_with_diverging_rollouts_warns_and_exits_0(monkeypatch, tmp_path, capsys):
    # the true rod is fine, longer draws diverge
    run(monkeypatch, tmp_path, threshold=1.05, progress=True)
    captured = capsys.readouterr()
    rows = result_rows.read_results(tmp_path / "results.csv")
    assert all(r["g"] == r["g"] for r in rows)  # every g finite
    bad = sum(r["nonfinite_rollouts"] for r in rows)
    warnings = [line for line in captured.err.splitlines() if line.startswith("warning: ")]
    assert bad > 0  # these seeds draw long rods in some evaluations
    assert warnings == [
        f"warning: pendulum: 0 of 6 evaluations gave a non-finite g; {bad} of "
        f"{6 * ROLLOUTS} rollouts were non-finite"
    ]
    assert "error:" not in captured.err
    line = progress_line(captured.err)
    assert line.startswith("pendulum (1 method x 2 seeds): 3/3 iterations, run ")
    assert line.endswith(f", non-finite rollouts: random {percent(bad, 6 * ROLLOUTS)}")


def test_a_clean_run_says_nothing():
    config = sweep.SweepConfig(
        systems=("pendulum",), methods=("random",), seeds=1, iterations=2, num_initial=1
    )
    rows = [
        {"system": "pendulum", "method": "random", "seed": 0, "g": -1.0, "nonfinite_rollouts": 0}
    ] * 2
    assert sweep.nonfinite(config, rows) == ([], [])
    rows[1] = {**rows[1], "g": float("inf")}
    warnings, failed = sweep.nonfinite(config, rows)
    assert (
        failed == []
        and "1 of 2 evaluations" in warnings[0]
        and "random seed 0: 1 of 2" in warnings[0]
    )
