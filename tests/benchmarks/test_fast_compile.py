"""benchmarks/fast_compile.py's comparison of two runs' rows (no timing: the sweeps it
times are not run here)."""

from __future__ import annotations

import pytest

from benchmarks import fast_compile


def _row(iteration: int, g: str, x: str = "[0.5]") -> dict:
    cell = dict(system="pendulum", method="random", seed="0", batch_index="0")
    return {**cell, "iteration": str(iteration), "g": g, "x": x}


def test_the_rows_whose_g_or_x_differ_are_counted_with_the_largest_relative_difference():
    base = [_row(0, "-100.0"), _row(1, "-50.0"), _row(2, "-20.0")]
    other = [_row(0, "-100.0"), _row(1, "-51.0"), _row(2, "-20.2", x="[0.6]")]
    rows, g, largest, x = fast_compile.differences(base, other)
    assert (rows, g, x) == (3, 2, 1) and largest == pytest.approx(0.02)
    assert fast_compile.differences(base, base) == (3, 0, 0.0, 0)


def test_rows_of_other_cells_or_counts_are_refused():
    with pytest.raises(ValueError, match="1 rows against 0"):
        fast_compile.differences([_row(0, "1.0")], [])
    with pytest.raises(ValueError, match="out of step"):
        fast_compile.differences([_row(0, "1.0")], [_row(1, "1.0")])


def test_a_child_inherits_no_mode_but_the_one_asked_for(monkeypatch, tmp_path):
    monkeypatch.setenv("AMPPI_FAST_COMPILE", "1")
    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_optimization_level=1")
    default = fast_compile._environment(tmp_path, fast=False)
    assert "AMPPI_FAST_COMPILE" not in default and "XLA_FLAGS" not in default
    assert default["JAX_CACHE_DIR"] == str(tmp_path)
    assert fast_compile._environment(tmp_path, fast=True)["AMPPI_FAST_COMPILE"] == "1"
