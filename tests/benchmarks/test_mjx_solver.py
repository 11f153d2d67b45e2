"""The MJX solver benchmark: its quick mode runs the sweep's program and writes its files."""

from __future__ import annotations

import dataclasses
import json

import pytest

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


def test_table_states_the_speed_up_against_the_default_solver():
    settings = {"solver": "newton", "iterations": 100, "ls_iterations": 50}
    default = mjx_solver.Row(
        "half_cheetah", "default", settings, 7, 3, 10, 15, 10, 50, 5, 2310,
        30.0, 20.0, 80.0, 5.0, None, None,
    )  # fmt: skip
    fast = dataclasses.replace(default, solver="fast", iteration_s=4.0)
    lines = mjx_solver.markdown([default, fast], "device: test").splitlines()
    assert lines[-2].split("|")[15].strip() == "1.00x"
    assert lines[-1].split("|")[15].strip() == "5.00x"


def test_bad_arguments_are_one_line_errors(capsys):
    with pytest.raises(SystemExit):
        mjx_solver.main(["--systems", "pendulum"])
    assert "not MJX systems" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        mjx_solver.main(["--seeds", "3,x"])
    assert "--seeds must be comma-separated integers" in capsys.readouterr().err
