"""Figure 3, Table 2 and stats.md from results rows: files written, columns and intervals."""

import csv
import json

import numpy as np
import pytest

from amppi.analysis import plots, stats
from amppi.records import rows as result_rows
from amppi.study import report

ITERATIONS = 4


def make_rows(system="pendulum", methods=("random", "bore-mlp"), seeds=3, shift=0.0):
    """Rows as the sweep writes them; method ``m`` of seed ``s`` has g = -(10 + s) + 5 m."""
    rows = []
    for m, method in enumerate(methods):
        for seed in range(seeds):
            for t in range(ITERATIONS):
                g = -(10.0 + seed) + 5.0 * m + shift + 0.5 * t
                rows.append(
                    {
                        "system": system,
                        "method": method,
                        "seed": seed,
                        "iteration": t,
                        "g": g,
                        "g_std": 1.0,
                        "x": [0.5, 0.5],
                        "phi": {"temperature": 1.0 + t, "noise_std": 2.0},
                        "psi": {"length_mean": 1.0, "length_std": 0.01},
                        "nonfinite_rollouts": 0,
                        "kept_plan_steps": 0,
                        "elapsed_s": float(t),
                    }
                )
    return rows


def table_rows(table: str) -> tuple[list[str], dict[str, list[str]]]:
    lines = [line for line in table.splitlines() if line.startswith("| ")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    body = {}
    for line in lines[1:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        body[cells[0]] = cells
    return header, body


def test_table2_gives_figure_3_s_end_point_with_its_bootstrap_interval():
    rows = make_rows()
    header, body = table_rows(plots.table2(rows))
    assert header[:5] == [
        "method",
        "R_max",
        "R_sigma",
        "seeds' best (mean ± std)",
        "Fig. 3 at n (mean [95 % CI])",
    ]
    assert header[5:] == ["temperature", "noise_std", "length_mean", "length_std"]
    ranked = stats.rank_against_best(stats.seed_curves(rows))
    for s in ranked["pendulum"]:
        end = body[s.method][4]
        assert end == f"{s.end.mean:.2f} [{s.end.low:.2f}, {s.end.high:.2f}]"
        assert s.end.low < s.end.mean < s.end.high  # three distinct seeds: a real interval
    # bore-mlp's seeds: g = -5 - seed + t/2, so its end point mean is -6 + 0.75
    assert body["bore-mlp"][4].startswith("-5.25 [")
    assert body["bore-mlp"][1] == "-3.50"  # R_max: seed 0's last iteration
    assert body["bore-mlp"][5] == "4"  # the best point's temperature


def test_figure3_and_table2_come_from_the_stats_curves():
    rows = make_rows()
    curves = plots._curves(rows)
    cell = stats.seed_curves(rows)[("pendulum", "random")]
    np.testing.assert_array_equal(curves["pendulum"]["random"].g, cell.g)
    assert plots.averaged_cumulative_reward is stats.averaged_cumulative_reward
    assert "bootstrap 95 % intervals" in plots.caption()


def test_a_variant_is_dashed_in_its_base_methods_colour():
    methods = ["bore-mlp", "bore-mlp-local", "bore-rf", "bore-rf-cap", "gp-homo", "gp-homo-map"]
    assert plots.base_method("bore-mlp-local", methods) == "bore-mlp"
    assert plots.base_method("gp-homo", methods) == "gp-homo"
    assert plots.base_method("tpe-x", ["tpe", "tp"]) == "tpe"
    styles = plots.line_styles(methods + [f"m{i}" for i in range(12)])
    assert styles["bore-mlp-local"] == {**styles["bore-mlp"], "linestyle": "--"}
    assert styles["bore-mlp"]["linestyle"] == "-"
    bases = [m for m in styles if styles[m]["linestyle"] == "-"]
    assert len({styles[m]["color"] for m in bases}) == len(bases) == 15


def test_figure3_writes_a_png_with_one_panel_per_system(tmp_path):
    path = tmp_path / "sub" / "figure3.png"
    plots.figure3(make_rows() + make_rows(system="fetch_reach"), path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def write_sweep(folder, rows):
    cells = sorted({(r["system"], r["method"], r["seed"]) for r in rows})
    for system, method, seed in cells:
        cell = [r for r in rows if (r["system"], r["method"], r["seed"]) == (system, method, seed)]
        result_rows.write_cell(result_rows.cell_path(folder, system, method, seed), cell, {})
    result_rows.merge_cells(folder, cells, ITERATIONS)


def test_report_writes_figure_table_and_stats_of_several_sweeps(tmp_path, capsys):
    write_sweep(tmp_path / "a", make_rows())
    write_sweep(tmp_path / "b", make_rows(system="panda_reach", shift=-50.0))
    report.main([str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "out")])
    for name in report.OUTPUTS:
        assert (tmp_path / "out" / name).stat().st_size > 0
    text = (tmp_path / "out" / "stats.md").read_text()
    assert text.count("- source: `") == 2 and "(24 rows, sha256 " in text
    assert "| panda_reach | **bore-mlp** (best) | 3 |" in text
    assert "### panda_reach" in (tmp_path / "out" / "table2.md").read_text()
    assert "stats.md" in capsys.readouterr().err


def test_report_gives_the_asks_at_the_bounds_after_the_largest_initial_design(tmp_path):
    write_sweep(tmp_path / "a", make_rows())
    write_sweep(tmp_path / "b", make_rows(system="panda_reach"))
    (tmp_path / "a" / "manifest.json").write_text(json.dumps({"config": {"num_initial": 1}}))
    (tmp_path / "b" / "manifest.json").write_text(json.dumps({"config": {"num_initial": 2}}))
    assert report.first_ask([tmp_path / "a", tmp_path / "b"]) == 2
    assert report.first_ask([tmp_path]) is None  # no manifest: no table
    report.main([str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "out")])
    text = (tmp_path / "out" / "stats.md").read_text()
    assert "share of its asks (iterations 2 on" in text
    assert "| panda_reach: method | asks |" in text


def test_report_refuses_overlapping_sweeps(tmp_path):
    write_sweep(tmp_path / "a", make_rows())
    write_sweep(tmp_path / "b", make_rows())
    with pytest.raises(SystemExit, match="error: the sweeps overlap"):
        report.main([str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "out")])
    assert not (tmp_path / "out").exists()


def test_without_lets_a_rerun_of_some_methods_replace_their_rows(tmp_path):
    from amppi.study import stats_command as command

    write_sweep(tmp_path / "a", make_rows())
    rerun = [r for r in make_rows(shift=-50.0) if r["method"] == "random"]
    write_sweep(tmp_path / "b", rerun)
    sweeps = [str(tmp_path / "a"), str(tmp_path / "b")]
    without = ["--without", f"{tmp_path / 'a'}=random"]
    report.main([*sweeps, *without, "--out", str(tmp_path / "out")])
    text = (tmp_path / "out" / "stats.md").read_text()
    assert "without random)" in text and text.count("- source: `") == 2
    command.main([*sweeps, *without, "--out", str(tmp_path / "s.md")])
    assert (tmp_path / "s.md").read_text() == text
    with pytest.raises(SystemExit, match="it holds no tpe-x"):
        report.main([*sweeps, "--without", f"{tmp_path / 'a'}=tpe-x", "--out", str(tmp_path / "o")])
    with pytest.raises(SystemExit, match="not one of the sweep folders"):
        report.main([*sweeps, "--without", f"{tmp_path}=random", "--out", str(tmp_path / "o")])


def test_report_names_a_cell_whose_seeds_hold_different_iterations(tmp_path):
    write_sweep(tmp_path, make_rows())
    path = tmp_path / "results.csv"
    lines = path.read_text().splitlines(keepends=True)
    kept = [
        line
        for line in lines
        if not line.startswith(("pendulum,random,1,1,", "pendulum,random,1,2,"))
    ]
    assert len(kept) == len(lines) - 2
    path.write_text("".join(kept))
    with pytest.raises(SystemExit, match="pendulum/random seed 1 has 2 of iterations 0..3"):
        report.main([str(tmp_path), "--out", str(tmp_path / "out")])
    assert not (tmp_path / "out").exists()


def test_batched_rows_plot_against_iterations_or_evaluations_and_old_files_still_read(tmp_path):
    index = result_rows.row_index(ITERATIONS, design=1, batch=3)  # 1 + 3 x 3 evaluations
    rows = [
        dict(r, iteration=t, batch_index=j, g=r["g"] + j)
        for r in make_rows(methods=("random",), seeds=2)
        if r["iteration"] == 0
        for t, j in index
    ]
    for against in ("iteration", "evaluation"):
        plots.figure3(rows, tmp_path / f"{against}.png", against=against)
    with pytest.raises(ValueError, match="against must be one of iteration, evaluation"):
        plots.figure3(rows, tmp_path / "x.png", against="time")
    assert "every evaluation up to and including" in plots.caption(batched=True)

    cell = result_rows.cell_path(tmp_path / "a", "pendulum", "random", 0)
    result_rows.write_cell(cell, [r for r in rows if r["seed"] == 0], {})
    assert len(result_rows.read_cell(cell, "pendulum", "random", 0, ITERATIONS, 1, 3)) == 10
    with pytest.raises(result_rows.ResultsError, match=r"expected 7: a design of 1, then 2 per"):
        result_rows.read_cell(cell, "pendulum", "random", 0, ITERATIONS, 1, 2)
    result_rows.merge_cells(tmp_path / "a", [("pendulum", "random", 0)], ITERATIONS, 1, 3)
    report.main([str(tmp_path / "a"), "--out", str(tmp_path / "out"), "--against", "evaluation"])
    assert (tmp_path / "out" / "figure3.png").exists()


def test_a_results_file_from_before_batch_index_reads_as_one_evaluation_per_iteration(tmp_path):
    rows = make_rows(methods=("random",), seeds=1)
    write_sweep(tmp_path, rows)
    path = tmp_path / "results.csv"
    table = list(csv.reader(path.read_text().splitlines()))
    drop = table[0].index("batch_index")
    with path.open("w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows(r[:drop] + r[drop + 1 :] for r in table)
    assert path.read_text().startswith("system,method,seed,iteration,g,")
    read = result_rows.read_results(path)
    assert [r["batch_index"] for r in read] == [0] * ITERATIONS
    assert [r["g"] for r in read] == [r["g"] for r in rows]


def _with_a_failure(rows):
    """``rows`` with the first evaluation of bore-mlp's seed 1 failed (g NaN)."""
    out = [dict(r) for r in rows]
    first = next(r for r in out if (r["method"], r["seed"]) == ("bore-mlp", 1))
    first["g"] = float("nan")
    return out


def test_history_has_a_panel_per_method_with_points_and_a_best_line_per_seed(tmp_path):
    rows = _with_a_failure(make_rows())
    fig = plots.draw_history(rows)
    fig.savefig(tmp_path / "history.png")  # rendered by Agg (no pyplot)
    assert (tmp_path / "history.png").read_bytes()[:4] == b"\x89PNG"
    assert [ax.get_title() for ax in fig.axes] == ["random", "bore-mlp (1 failed)"]
    for ax, failed in zip(fig.axes, (0, 1), strict=True):
        assert len(ax.collections) == len(ax.get_lines()) == 3  # seeds
        points = sum(len(c.get_offsets()) for c in ax.collections)
        assert points == 3 * ITERATIONS - failed
    # seed 0 of random: g rises by 1/2 each iteration, so the best so far is g itself
    best = fig.axes[0].get_lines()[0]
    np.testing.assert_array_equal(best.get_ydata(), [-10.0, -9.5, -9.0, -8.5])
    # the failed first evaluation starts seed 1's line one iteration late
    assert fig.axes[1].get_lines()[1].get_xdata().tolist() == [1, 2, 3]
    with pytest.raises(ValueError, match="rows of one system expected"):
        plots.draw_history(rows + make_rows(system="fetch_reach"))


def test_slice_has_a_panel_per_parameter_log_where_asked_and_the_range_as_limits(tmp_path):
    rows = _with_a_failure(make_rows())
    bounds = {"temperature": (0.5, 8.0), "noise_std": (1.0, 3.0)}
    fig = plots.draw_slice(rows, log={"temperature"}, bounds=bounds)
    fig.savefig(tmp_path / "slice.png")
    assert len(fig.axes) == 4  # temperature, noise_std, length_mean, length_std
    assert [ax.get_xscale() for ax in fig.axes] == ["log", "linear", "linear", "linear"]
    assert fig.axes[0].get_xlabel() == "temperature (log)"
    low, high = fig.axes[0].get_xlim()
    assert low < 0.5 and 8.0 < high < 10.0  # the range and a little margin
    for ax in fig.axes:
        assert [len(c.get_offsets()) for c in ax.collections] == [12, 11]  # per method
    temperature = fig.axes[0].collections[0].get_offsets()[:, 0]
    assert sorted(set(temperature.tolist())) == [1.0, 2.0, 3.0, 4.0]  # natural units
    two = plots.draw_slice(rows, parameters=["noise_std", "temperature"])
    assert [ax.get_xlabel() for ax in two.axes] == ["noise_std", "temperature"]
    with pytest.raises(ValueError, match="parameters: unknown 'mass'.*temperature"):
        plots.draw_slice(rows, parameters=["mass"])


def test_five_parameters_wrap_into_two_rows_of_panels():
    rows = [dict(r, psi={**r["psi"], "mass_mean": 2.0}) for r in make_rows()]
    fig = plots.draw_slice(rows)
    assert len(fig.axes) == 5
    assert {ax.get_subplotspec().rowspan.start for ax in fig.axes} == {0, 1}


def test_parallel_draws_one_polyline_per_finite_point_coloured_by_g(tmp_path):
    import matplotlib
    from matplotlib.colors import Normalize

    rows = _with_a_failure(make_rows())
    fig = plots.draw_parallel(rows, log={"temperature"}, bounds={"temperature": (1.0, 4.0)})
    fig.savefig(tmp_path / "parallel.png")
    assert len(fig.axes) == 3 and fig.axes[2].get_ylabel() == "g"  # two panels, a colour bar
    assert [ax.get_title() for ax in fig.axes[:2]] == ["random", "bore-mlp (1 failed)"]
    every_g = np.array([r["g"] for r in rows])
    norm = Normalize(np.nanmin(every_g), np.nanmax(every_g))
    for ax in fig.axes[:2]:
        method = ax.get_title().split()[0]
        g = np.sort([r["g"] for r in rows if r["method"] == method and np.isfinite(r["g"])])
        lines = ax.collections[0]  # the polylines; the parameters' axes come after
        segments = lines.get_segments()
        assert len(segments) == g.size and all(s.shape == (4, 2) for s in segments)
        # temperature 1..4 on a log axis over [1, 4]: 1 -> 0, 2 -> 1/2, 4 -> 1
        first = sorted({round(float(s[0, 1]), 6) for s in segments})
        assert first == [0.0, 0.5, round(np.log(3) / np.log(4), 6), 1.0]
        # the data's own range where no bounds are given: noise_std is 2 everywhere
        assert {float(s[1, 1]) for s in segments} == {0.5}
        # best drawn last, in viridis at the shared scale
        viridis = matplotlib.colormaps["viridis"]
        np.testing.assert_allclose(lines.get_colors()[-1], viridis(norm(g[-1])))
        np.testing.assert_allclose(lines.get_colors()[0], viridis(norm(g[0])))
    failed = [dict(r, g=float("nan")) for r in rows]
    with pytest.raises(ValueError, match="every evaluation failed"):
        plots.draw_parallel(failed)
