"""benchmarks/gp_load.py at its smallest: the table's structure and the busy loop's life, not
the times."""

from __future__ import annotations

import os

import numpy as np

from benchmarks import gp_load


def test_the_noisy_hartmann6_is_seeded_and_near_its_minimum_at_its_minimiser() -> None:
    x_star = np.array([0.20169, 0.150011, 0.476874, 0.275332, 0.311652, 0.6573])
    first, again = gp_load.hartmann6_noisy(3), gp_load.hartmann6_noisy(3)
    values = [first(x_star) for _ in range(4)]
    assert values == [again(x_star) for _ in range(4)]  # the same stream for a seed
    assert abs(np.mean(values) + 3.32237) < 4 * gp_load.NOISE_STD


def test_the_busy_loop_runs_until_stopped() -> None:
    busy = gp_load.start_busy_loop()
    try:
        assert busy.poll() is None and os.path.exists(f"/proc/{busy.pid}")
    finally:
        gp_load.stop_busy_loop(busy)
    assert busy.poll() is not None


def test_a_smoke_run_writes_one_row_per_method_with_the_same_rows(tmp_path, capsys) -> None:
    out = tmp_path / "gp_load.md"
    gp_load.main(["--methods", "random,tpe", "--runs", "1", "--budget", "6", "--out", str(out)])
    lines = out.read_text().splitlines()
    assert "cpu" in lines[0].lower() and "gp_load --methods random,tpe --runs 1" in lines[0]
    assert lines[1].startswith("OPENBLAS_THREAD_TIMEOUT=") and "load average" in lines[1]
    rows = [line.split(" | ") for line in lines if line.startswith("| ") and "---" not in line]
    assert rows[0][0] == "| method" and len(rows[0]) == 9
    assert [row[0][2:] for row in rows[1:]] == ["random", "tpe"]
    for row in rows[1:]:
        assert float(row[4]) > 0  # loaded / quiet
        assert "runs differ" not in row[8]  # one seed, the same rows every run
    assert "| tpe |" in capsys.readouterr().out
