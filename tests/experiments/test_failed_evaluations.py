"""Failed evaluations and damaged files say so: the closing summary's non-finite shares
per method, outputs written whole or not at all, an edited cell refused on resume, and
clear messages for a bad ``seeds``."""

import errno
import json
import re

import numpy as np
import pytest

from amppi.records import atomic
from amppi.records import rows as result_rows
from amppi.study import cell_groups, report, resume, sweep
from amppi.study.outcome import failure_line, summary
from amppi.study.sweep import SweepConfig
from amppi.tuning.common import seeds_tuple
from tests.experiments.test_plots import make_rows

SMALL = dict(
    systems=("pendulum",),
    methods=("random",),
    seeds=1,
    iterations=2,
    num_initial=1,
    num_episodes=2,
    episode_length=12,
    num_samples=8,
    progress=False,
)
ROLLOUTS = 8 * 2 * 12  # K x n_e x n_s behind one evaluation of SMALL


def row(method, seed, g, bad=0):
    return {
        "system": "pendulum",
        "method": method,
        "seed": seed,
        "g": g,
        "nonfinite_rollouts": bad,
    }


NAN = float("nan")
ROWS = [
    row("random", 0, -5.0),
    row("random", 0, NAN, ROLLOUTS),
    row("random", 1, -4.0, 3),
    row("random", 1, -6.0),
    row("bore-mlp", 0, -1.0),
    row("bore-mlp", 0, -2.0),
    row("cma-es", 0, -3.0, 5),
    row("cma-es", 0, -2.5),
]


def test_the_summary_gives_each_method_s_non_finite_shares_only_where_any():
    lines = summary(ROWS, "runs/x", SweepConfig(**SMALL)).splitlines()
    assert lines[1:] == [
        "  pendulum random: best g -4 (mean of each seed's best -4.5 over 2 seeds)",
        f"    non-finite: g in 1 of 4 evaluations (25 %), {ROLLOUTS + 3} of {4 * ROLLOUTS} "
        "rollouts (25.4 %)",
        "  pendulum bore-mlp: best g -1 (mean of each seed's best -1 over 1 seed)",
        "  pendulum cma-es: best g -2.5 (mean of each seed's best -2.5 over 1 seed)",
        f"    non-finite: 5 of {2 * ROLLOUTS} rollouts (1.3 %)",
    ]
    assert failure_line(ROWS[4:6], ROLLOUTS) is None


def test_the_summary_and_the_progress_line_count_the_same_failures():
    """One count (amppi.tuning.progress.failures): seed 0's rows, handed to the sweep's
    progress line as its (seeds, methods, rows) values, give the summary's numbers."""
    from amppi.tuning.progress import Progress

    methods = ("random", "bore-mlp", "cma-es")
    seed0 = [r for r in ROWS if r["seed"] == 0]
    cells = [[r for r in seed0 if r["method"] == m] for m in methods]
    g = np.array([[[r["g"] for r in cell] for cell in cells]])
    bad = np.array([[[r["nonfinite_rollouts"] for r in cell] for cell in cells]])
    progress = Progress(2, "pendulum", False, methods=methods, rollouts_per_evaluation=ROLLOUTS)
    progress(np.arange(2), g, bad)
    assert progress.close().endswith(
        ", best g -1, failed g: random 1/2 (50 %); non-finite rollouts: random 50 %, cma-es 1.3 %"
    )
    lines = summary(seed0, "runs/x", SweepConfig(**SMALL)).splitlines()
    assert [line for line in lines if line.startswith("    non-finite")] == [
        f"    non-finite: g in 1 of 2 evaluations (50 %), {ROLLOUTS} of {2 * ROLLOUTS} "
        "rollouts (50 %)",
        f"    non-finite: 5 of {2 * ROLLOUTS} rollouts (1.3 %)",
    ]
    warnings, failed = sweep.nonfinite(SweepConfig(**SMALL), seed0)
    assert failed == [] and warnings == [
        "warning: pendulum: 1 of 6 evaluations gave a non-finite g (random seed 0: 1 of 2); "
        f"{ROLLOUTS + 5} of {6 * ROLLOUTS} rollouts were non-finite"
    ]


def test_without_the_config_the_summary_reads_the_sizes_from_the_manifest(tmp_path):
    assert (
        "    non-finite: g in 1 of 4 evaluations (25 %), 195 rollouts"
        in summary(ROWS, str(tmp_path)).splitlines()
    )  # no manifest.json: the rollouts counted, without a share
    settings = {"pendulum": {"num_samples": 8, "num_episodes": 2, "episode_length": 12}}
    (tmp_path / "manifest.json").write_text(json.dumps({"settings": settings}))
    assert summary(ROWS, str(tmp_path)) == summary(ROWS, str(tmp_path), SweepConfig(**SMALL))


# ~10-25 s of compile on 2 cores; the summary's lines are checked without it above, and
# the exit status 4 in CI by tests/reliability/test_failed_evaluations.py: pytest -m slow
@pytest.mark.slow
def test_a_run_whose_every_g_is_nan_gives_its_shares_in_the_summary_and_exits_4(
    monkeypatch, tmp_path, capsys
):
    from tests.reliability.test_nonfinite import diverging_pendulum

    task = diverging_pendulum(threshold=0.5)  # the true rod (1.0) diverges: every g NaN
    monkeypatch.setattr(cell_groups, "task", lambda system, options=(): task)
    args = (
        "--systems pendulum --methods random --seeds 1 --iterations 2 --num-initial 1 "
        "--num-episodes 2 --episode-length 12 --num-samples 8 --horizon 4 --no-progress"
    ).split()
    with pytest.raises(SystemExit) as exit_info:
        sweep.main([*args, "--out", str(tmp_path)])
    assert exit_info.value.code == sweep.EXIT_FAILED
    out = capsys.readouterr().out.splitlines()
    rows = result_rows.read_results(tmp_path / "results.csv")
    bad = sum(r["nonfinite_rollouts"] for r in rows)
    assert 0 < bad <= 2 * ROLLOUTS
    share = f"{100 * bad / (2 * ROLLOUTS):.3g} %"
    assert out[-2:] == [
        "  pendulum random: no finite g",
        f"    non-finite: g in 2 of 2 evaluations (100 %), {bad} of {2 * ROLLOUTS} rollouts "
        f"({share})",
    ]


class _Figure:
    """A stand-in for a matplotlib figure: ``savefig`` writes ``data`` to its file."""

    def __init__(self, data=b"new image"):
        self.data, self.options = data, None

    def savefig(self, file, **options):
        self.options = options
        file.write(self.data)


def _no_space(fd):
    raise OSError(errno.ENOSPC, "No space left on device")


def test_a_figure_is_written_whole_in_the_format_its_suffix_names(tmp_path):
    figure = _Figure()
    atomic.write_atomic_figure(tmp_path / "deep" / "f.svg", figure, dpi=120)
    assert (tmp_path / "deep" / "f.svg").read_bytes() == b"new image"
    assert figure.options == {"format": "svg", "dpi": 120}


def test_a_full_disk_keeps_every_output_as_it_was_and_leaves_no_temporary(monkeypatch, tmp_path):
    names = ("figure3.png", "table2.md", "stats.md")
    for name in names:
        (tmp_path / name).write_bytes(b"old " + name.encode())
    monkeypatch.setattr(atomic.os, "fsync", _no_space)
    for write in (
        lambda: report.write_outputs(make_rows(), tmp_path),
        lambda: atomic.write_atomic(tmp_path / "stats.md", "new"),
        lambda: atomic.write_atomic_figure(tmp_path / "figure3.png", _Figure()),
    ):
        with pytest.raises(OSError, match="No space left"):
            write()
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == {
        name: b"old " + name.encode() for name in names
    }


def finished_cell(out, config):
    """A finished pendulum random seed-0 cell of ``config`` in ``out``; its CSV's path."""
    path = result_rows.cell_path(out, "pendulum", "random", 0)
    rows = [
        {
            "system": "pendulum",
            "method": "random",
            "seed": 0,
            "iteration": t,
            "batch_index": 0,
            "g": -900.5 - t,
            "g_std": 1.0,
            "x": [0.5, 0.5, 0.5, 0.5],
            "phi": {"temperature": 1.0, "noise_std": 2.0},
            "psi": {"length_mean": 1.0, "length_std": 0.01},
            "nonfinite_rollouts": 0,
            "kept_plan_steps": 0,
            "elapsed_s": float(t),
        }
        for t in range(config.iterations)
    ]
    result_rows.write_cell(path, rows, resume.cell_record(config, "pendulum", "random", 0))
    return path


def test_an_edited_g_in_a_finished_cell_is_refused_on_resume_naming_the_file(tmp_path):
    config = SweepConfig(**SMALL, out=str(tmp_path))
    path = finished_cell(tmp_path, config)
    resume.check_finished_cells(config, tmp_path)  # as written: accepted
    path.write_text(path.read_text().replace("-901.5", "-801.5"))
    with pytest.raises(result_rows.ResultsError) as error:
        resume.check_finished_cells(config, tmp_path)
    message = str(error.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: edited or damaged since it was written")
    assert message.endswith(
        "delete it and seed0.json to recompute the cell, or put the original back"
    )
    with pytest.raises(result_rows.ResultsError, match="edited or damaged"):
        result_rows.merge_cells(tmp_path, [("pendulum", "random", 0)], config.iterations, 1)
    with pytest.raises(result_rows.ResultsError, match="edited or damaged"):
        sweep.run_sweep(config)  # refused before anything is compiled


def test_a_cell_recorded_before_checksums_is_read_unchecked(tmp_path):
    config = SweepConfig(**SMALL, out=str(tmp_path))
    path = finished_cell(tmp_path, config)
    record = result_rows.settings_path(path)
    old = json.loads(record.read_text())
    del old[result_rows.ROWS_SHA256]
    record.write_text(json.dumps(old))
    path.write_text(path.read_text().replace("-901.5", "-801.5"))
    resume.check_finished_cells(config, tmp_path)
    assert [r["g"] for r in result_rows.read_cell(path, "pendulum", "random", 0, 2, 1)] == [
        -900.5,
        -801.5,
    ]


@pytest.mark.parametrize("seeds", [2.7, "2", [0, 1.5], True])
def test_seeds_that_are_not_a_count_or_ints_are_refused_naming_seeds(seeds):
    import amppi

    with pytest.raises((TypeError, ValueError), match=rf"seeds.*{re.escape(repr(seeds))}"):
        amppi.tune("pendulum", "random", iterations=2, seeds=seeds)


@pytest.mark.parametrize("seeds", [0, -1, [], [0, 0], [1, -2], [[0, 1]], None, {0: 1}])
def test_seeds_tuple_refuses_empty_negative_repeated_and_odd_seeds(seeds):
    with pytest.raises((TypeError, ValueError)) as caught:
        seeds_tuple(seeds)
    assert str(caught.value) == (
        f"seeds must be an int >= 1 or a sequence of distinct ints >= 0, got {seeds!r}"
    )


def test_seeds_tuple_takes_counts_and_int_sequences_numpy_ints_included():
    assert seeds_tuple(3) == (0, 1, 2)
    assert seeds_tuple(np.int64(2)) == (0, 1)
    assert seeds_tuple([4, 2]) == (4, 2)
    assert seeds_tuple(range(1, 3)) == (1, 2)
    assert seeds_tuple((np.int32(0), 5)) == (0, 5)
    assert seeds_tuple(np.arange(3)) == (0, 1, 2)
    assert all(type(s) is int for s in seeds_tuple(np.arange(2)))
    with pytest.raises(TypeError, match="got array"):
        seeds_tuple(np.array([0.0, 1.0]))
