"""The MJX solver benchmark: its quick mode runs the sweep's program and writes its files."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from amppi.envs import mjx_common
from benchmarks import mjx_solver


@pytest.mark.slow
def test_quick_run_times_the_sweep_program_and_writes_table_and_json(tmp_path):
    """Slow: compiling even the tiny MJX sweep program costs about 1 CPU-minute."""
    out = tmp_path / "solver"
    argv = ["--quick", "--systems", "half_cheetah", "--solvers", "fast", "--out", str(out)]
    (row,) = mjx_solver.main(argv)
    assert (row.solver, row.settings["preset"]) == ("fast", "fast")
    assert row.settings["iterations"] < 100
    assert row.iteration_s > 0 and row.compile_s > 0
    assert row.iteration_200_s == pytest.approx(row.iteration_s * 100)  # 2 steps -> 200
    assert row.batch == 1 * 1 * 1 * (2 + 1)  # M x S x n_e x (K + 1)
    table = (tmp_path / "solver.md").read_text()
    assert table.startswith("device: ")
    assert table.count("| half_cheetah | fast |") == 1
    payload = json.loads((tmp_path / "solver.json").read_text())
    assert [r["solver"] for r in payload["rows"]] == ["fast"]


def a_row(**changes) -> mjx_solver.Row:
    """A half-cheetah default-solver row (7 methods x 3 seeds, 50-step episodes)."""
    settings = {"solver": "newton", "iterations": 100, "ls_iterations": 50}
    row = mjx_solver.Row(
        "half_cheetah", "default", settings, 7, 3, 10, 15, 10, 50, 5, 2310,
        30.0, 20.0, 80.0, 5.0, None, None,
    )  # fmt: skip
    return dataclasses.replace(row, **changes)


def test_table_states_the_speed_up_against_the_default_solver():
    default = a_row()
    fast = a_row(solver="fast", iteration_s=4.0)
    lines = mjx_solver.markdown([default, fast], "device: test").splitlines()
    assert lines[-2].split("|")[15].strip() == "1.00x"
    assert lines[-1].split("|")[15].strip() == "5.00x"


def test_a_solver_is_a_preset_name_or_iterations_over_line_search_steps():
    assert mjx_solver.solver_spec("fast") == "fast"
    assert mjx_solver.solver_spec("2/4") == mjx_common.SolverSettings(iterations=2, ls_iterations=4)
    with pytest.raises(ValueError, match="ITERATIONS/LS"):
        mjx_solver.solver_spec("2/x")


def test_closed_loop_columns_compare_each_candidate_with_the_reference_solver():
    row = a_row(solver="4/6", settings={"solver": "newton", "iterations": 4, "ls_iterations": 6})
    reference = np.array([[[1.0, 2.0], [3.0, 4.0]]])
    g = reference + np.array([[[0.0, 0.5], [-0.25, 0.0]]])
    compared = mjx_solver.agreement(row, g, reference)
    assert compared.return_mean_diff == pytest.approx(0.1875)
    assert compared.return_max_diff == pytest.approx(0.5)
    cells = mjx_solver.markdown([compared], "device: test").splitlines()[-1].split("|")
    assert cells[-2].strip() == "0.188 / 0.5"


def test_bad_arguments_are_one_line_errors(capsys):
    with pytest.raises(SystemExit):
        mjx_solver.main(["--systems", "pendulum"])
    assert "not MJX systems" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        mjx_solver.main(["--seeds", "3,x"])
    assert "--seeds must be comma-separated integers" in capsys.readouterr().err
