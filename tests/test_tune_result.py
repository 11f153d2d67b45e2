"""A TuneResult kept on disk: save and load, its table, its Figure 3, and the
report and stats command lines reading a saved folder as a sweep's."""

import json
import sys
import types

import numpy as np
import pytest
from matplotlib.figure import Figure

from amppi import envs
from amppi.outer_loop import EvalConfig, RunResult
from amppi.records import rows as result_rows
from amppi.study import report, stats_command
from amppi.tuning.result import TuneResult, best_point, row_iterations

METHODS, SEEDS, EVALUATIONS = ("random", "bore-mlp"), (0, 3), 5


def make_result(task=None, batch=1, design=0) -> TuneResult:
    """A TuneResult of the pendulum with a made-up history (no tuning run)."""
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
