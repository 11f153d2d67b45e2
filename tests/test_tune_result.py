"""A TuneResult kept on disk: save and load, its table, its Figure 3, and the
report and stats command lines reading a saved folder as a sweep's."""

import errno
import json
import sys
import types

import numpy as np
import pytest
from matplotlib.figure import Figure

from amppi import envs
from amppi.outer_loop import EvalConfig, RunResult
from amppi.records import atomic
from amppi.records import rows as result_rows
from amppi.study import report, stats_command
from amppi.tuning.result import TuneResult, best_point, row_iterations

METHODS, SEEDS, EVALUATIONS = ("random", "bore-mlp"), (0, 3), 5


def make_result(task=None, batch=1, design=0, edit=None) -> TuneResult:
    """A TuneResult of the pendulum with a made-up history (no tuning run); ``edit``
    changes the history's arrays in place before the best points are taken."""
    task = task or envs.make("pendulum")
    rng = np.random.default_rng(0)
    shape = (len(METHODS), len(SEEDS), EVALUATIONS)
    g = rng.normal(-100.0, 10.0, shape).astype(np.float32)
    g[0, 1, 2] = np.nan  # a failed evaluation
    history = RunResult(
        x=rng.uniform(size=(*shape, task.space.ndim)).astype(np.float32),
        g=g,
        g_std=rng.uniform(size=shape).astype(np.float32),
        nonfinite_rollouts=rng.integers(0, 3, shape).astype(np.int32),
        kept_plan_steps=rng.integers(0, 3, shape).astype(np.int32),
    )
    if edit is not None:
        edit(history)
    iteration = row_iterations(EVALUATIONS, design, batch)
    best = {m: best_point(task, m, history, SEEDS, i, iteration) for i, m in enumerate(METHODS)}
    return TuneResult(
        task=task,
        methods=METHODS,
        seeds=SEEDS,
        config=EvalConfig(num_samples=4, horizon=3, num_episodes=1, episode_length=5),
        history=history,
        best=types.MappingProxyType(best),
        compile_s=1.5,
        run_s=0.25,
        batch=batch,
        design_size=design,
    )


def test_a_saved_result_loads_back_with_its_history_best_points_and_settings(tmp_path):
    result = make_result(batch=2, design=1)  # rows: iteration 0, then 1 1 2 2
    result.save(tmp_path / "tuned")
    loaded = TuneResult.load(tmp_path / "tuned")
    for field in RunResult._fields:
        saved, back = getattr(result.history, field), getattr(loaded.history, field)
        assert back.dtype == saved.dtype and np.array_equal(back, saved, equal_nan=True), field
    assert (loaded.methods, loaded.seeds, loaded.config) == (METHODS, SEEDS, result.config)
    assert (loaded.batch, loaded.design_size, loaded.run_s) == (2, 1, 0.25)
    for method in METHODS:
        assert loaded.best[method].g == result.best[method].g
        assert dict(loaded.best[method].phi) == dict(result.best[method].phi)
    assert loaded.summary() == result.summary()
    assert loaded.task.theta_mean_ranges == result.task.theta_mean_ranges


def test_the_saved_files_are_the_sweep_s(tmp_path):
    result = make_result()
    result.save(tmp_path)
    rows = result_rows.read_results(tmp_path / "results.csv")
    assert len(rows) == len(METHODS) * len(SEEDS) * EVALUATIONS
    first = rows[0]
    assert (first["system"], first["method"], first["seed"], first["iteration"]) == (
        "pendulum",
        "random",
        0,
        0,
    )
    assert set(first["phi"]) == {"temperature", "noise_std"}
    assert first["x"] == pytest.approx(result.history.x[0, 0, 0].tolist())
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert {"config", "versions", "device", "git_revision", "code", "timings"} <= set(manifest)
    assert manifest["config"]["methods"] == list(METHODS)
    assert manifest["versions"]["jax"] and manifest["code"]["amppi_sha256"]
    assert manifest["timings"] == {"compile_s": 1.5, "run_s": 0.25}


def test_a_task_with_other_ranges_is_rebuilt_and_a_wrong_one_refused(tmp_path):
    import dataclasses

    task = dataclasses.replace(envs.make("pendulum"), theta_mean_ranges=((0.9, 1.1),))
    make_result(task).save(tmp_path)
    assert TuneResult.load(tmp_path).task.theta_mean_ranges == ((0.9, 1.1),)
    with pytest.raises(ValueError, match="do not decode the saved x to the saved psi"):
        TuneResult.load(tmp_path, task=envs.make("pendulum"))


def test_loading_a_user_s_system_needs_its_task_and_a_sweep_folder_is_refused(tmp_path):
    import dataclasses

    task = dataclasses.replace(envs.make("pendulum"), name="my_pendulum")
    make_result(task).save(tmp_path / "mine")
    with pytest.raises(ValueError, match="'my_pendulum' is not one of ours.*task="):
        TuneResult.load(tmp_path / "mine")
    assert TuneResult.load(tmp_path / "mine", task=task).task is task
    (tmp_path / "sweep").mkdir()
    (tmp_path / "sweep" / "manifest.json").write_text(json.dumps({"config": {"seeds": 2}}))
    with pytest.raises(ValueError, match="not a saved TuneResult's"):
        TuneResult.load(tmp_path / "sweep")
    with pytest.raises(ValueError, match="no saved tuning run"):
        TuneResult.load(tmp_path / "nothing")


def test_report_and_stats_read_a_saved_folder(tmp_path, capsys):
    make_result().save(tmp_path / "tuned")
    report.main([str(tmp_path / "tuned"), "--out", str(tmp_path / "report")])
    for name in report.OUTPUTS:
        assert (tmp_path / "report" / name).stat().st_size > 0
    assert "| random |" in (tmp_path / "report" / "table2.md").read_text()
    stats_command.main(
        [str(tmp_path / "tuned"), "--out", str(tmp_path / "stats.md"), "--resamples", "50"]
    )
    text = (tmp_path / "stats.md").read_text()
    assert "tuned/results.csv` (20 rows" in text and "## Asks at the search-space boundary" in text


def test_rows_and_the_table_view(monkeypatch):
    result = make_result()
    rows = result.rows()
    assert [r["g"] for r in rows[:EVALUATIONS]] == pytest.approx(result.history.g[0, 0].tolist())
    assert np.isnan(rows[EVALUATIONS + 2]["g"])  # random, seed 3, evaluation 2
    monkeypatch.setitem(sys.modules, "pandas", None)  # as if not installed
    with pytest.raises(ImportError, match=r"pip install pandas.*rows\(\).*results.csv"):
        result.to_frame()
    frames = []
    fake = types.SimpleNamespace(DataFrame=lambda records: frames.append(records) or "frame")
    monkeypatch.setitem(sys.modules, "pandas", fake)
    assert result.to_frame() == "frame"
    first = frames[0][0]
    assert first["temperature"] == rows[0]["phi"]["temperature"] and "phi" not in first
    assert first["length_mean"] == rows[0]["psi"]["length_mean"]


def test_plot_returns_figure_3_and_writes_it_where_asked(tmp_path):
    figure = make_result().plot(tmp_path / "figure3.png")
    assert isinstance(figure, Figure) and len(figure.axes) == 1
    assert figure.axes[0].get_title() == "pendulum"
    assert len(figure.axes[0].get_lines()) == len(METHODS)
    assert (tmp_path / "figure3.png").read_bytes()[:4] == b"\x89PNG"


def test_plot_writes_whole_or_not_at_all(tmp_path, monkeypatch):
    path = tmp_path / "new" / "figure3.png"
    result = make_result()
    result.plot(path)  # the folder made
    before = path.read_bytes()
    assert before[:4] == b"\x89PNG"

    def full_disk(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(atomic.os, "fsync", full_disk)
    with pytest.raises(OSError, match="No space left"):
        result.plot(path, kind="history")
    assert path.read_bytes() == before  # the previous figure kept, not a truncated one
    assert sorted(p.name for p in path.parent.iterdir()) == ["figure3.png"]  # no .tmp-*


@pytest.mark.parametrize(
    ("kind", "panels", "lines"),
    [("history", 2, 2), ("slice", 4, 0), ("parallel", 3, 0)],  # parallel: + its colour bar
)
def test_plot_draws_each_kind_over_the_search_space(tmp_path, kind, panels, lines):
    result = make_result()
    figure = result.plot(tmp_path / f"{kind}.png", kind=kind)
    assert (tmp_path / f"{kind}.png").read_bytes()[:4] == b"\x89PNG"
    assert len(figure.axes) == panels
    assert len(figure.axes[0].get_lines()) == lines  # history: a best line per seed
    if kind == "slice":
        assert [ax.get_xlabel() for ax in figure.axes] == [d.name for d in result.task.space.dims]
        low, high = result.task.temperature_range
        assert figure.axes[0].get_xlim()[0] < low < high < figure.axes[0].get_xlim()[1]
        # one point per finite evaluation of each method, in its own units
        assert [len(c.get_offsets()) for c in figure.axes[0].collections] == [9, 10]
    with pytest.raises(ValueError, match="kind must be one of figure3, history, slice"):
        result.plot(kind="contour")


ROLLOUTS = 4 * 1 * 5  # K x n_e x n_s behind one evaluation of make_result's config


def table_row(summary: str, method: str) -> list[str]:
    """The cells of ``method``'s row in the summary's diagnostics table."""
    rows = [line.split() for line in summary.splitlines() if line.split()[:1] == [method]]
    return [r for r in rows if "best" not in r][0][1:]


def clean(history):
    """No failed evaluation or rollout, every ask away from the bounds."""
    history.g[np.isnan(history.g)] = -100.0
    history.x[:] = 0.1 + 0.8 * history.x
    history.nonfinite_rollouts[:] = 0


def test_the_summary_of_a_clean_run_has_its_table_and_no_warning():
    text = make_result(design=1, edit=clean).summary()
    assert "warning" not in text
    assert "within 1 %, initial design left out" in text
    header = [line.split() for line in text.splitlines() if "temperature" in line.split()]
    assert header[0] == [
        "method", "asks", "temperature", "noise_std", "length_mean", "length_std",
        "failed", "g", "failed", "rollouts",
    ]  # fmt: skip
    for method in METHODS:  # 2 seeds x 4 asks after the 1-point design
        assert table_row(text, method) == ["8", "0/0", "0/0", "0/0", "0/0", "0", "%", "0", "%"]


def test_the_summary_warns_of_a_best_point_on_a_bound_and_counts_the_asks_there():
    def on_bounds(history):
        clean(history)
        history.x[1, :, 1:, 0] = 0.005  # bore-mlp asks the lowest temperature
        history.x[1, :, 0, 0] = 0.5  # ... but for the design, which is left out
        history.x[1, 0, 3, 2] = 0.995  # its best point: a longest rod too
        history.g[1, 0, 3] = 0.0

    result = make_result(design=1, edit=on_bounds)
    text = result.summary()
    assert table_row(text, "bore-mlp")[:5] == ["8", "100/0", "0/0", "0/12", "0/0"]
    assert table_row(text, "random")[:5] == ["8", "0/0", "0/0", "0/0", "0/0"]
    warnings = [line.strip() for line in text.splitlines() if "warning" in line]
    assert warnings == [
        "warning: bore-mlp's best point lies on a bound: temperature (lower), length_mean (upper)"
    ]
    # the stats command's table counts the same shares from the same rows
    from amppi.analysis.stats.boundary import boundary_shares

    share = {s.method: s for s in boundary_shares(result.rows(), 1)}["bore-mlp"]
    assert share.low.tolist() == [1.0, 0.0, 0.0, 0.0] and share.high[2] == 0.125


def test_the_summary_gives_the_share_of_failed_evaluations_and_rollouts():
    def failing(history):
        clean(history)
        history.g[0, 1, 2] = np.nan  # random: 1 of 10 evaluations
        history.g[1, 0, 0] = np.inf  # bore-mlp: 1 of 10
        history.nonfinite_rollouts[0, 1, 2] = ROLLOUTS  # random: 20 of 200 rollouts
        history.nonfinite_rollouts[1, 0, 1] = 1  # bore-mlp: 1 of 200

    text = make_result(edit=failing).summary()
    assert table_row(text, "random")[-4:] == ["10", "%", "10", "%"]
    assert table_row(text, "bore-mlp")[-4:] == ["10", "%", "<1", "%"]
    warnings = [line.strip() for line in text.splitlines() if "warning" in line]
    assert warnings == [
        "warning: evaluations failed (non-finite g): random 1 of 10, bore-mlp 1 of 10"
    ]


def test_the_summary_names_a_method_whose_every_evaluation_failed_with_its_cause():
    def diverging(history):
        clean(history)
        history.g[1] = np.nan
        history.nonfinite_rollouts[1] = ROLLOUTS  # every rollout of bore-mlp too

    text = make_result(edit=diverging).summary()
    assert "bore-mlp: no finite g (every evaluation failed)" in text
    assert table_row(text, "bore-mlp")[-4:] == ["100", "%", "100", "%"]
    warnings = [line.strip() for line in text.splitlines() if "warning" in line]
    assert len(warnings) == 1 and warnings[0].startswith(
        "warning: every evaluation of bore-mlp failed: every MPPI rollout's cost was "
        "non-finite too: the system's dynamics or cost give NaN or inf"
    )

    def host(history):  # tune_host's history: no rollout counts, no episode std
        diverging(history)
        history.nonfinite_rollouts[:] = -1
        history.g_std[:] = np.nan

    text = make_result(edit=host).summary()
    assert text.splitlines()[0] == "pendulum: 2 seeds x 5 iterations, g from a host-side evaluate"
    assert "K=" not in text and "(std" not in text and "rollouts" not in text
    assert table_row(text, "random")[-2:] == ["0", "%"]
    last = text.splitlines()[-1].strip()
    assert last.startswith("warning: every evaluation of bore-mlp failed: evaluate(phi, psi)")
