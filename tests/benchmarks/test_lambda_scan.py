"""benchmarks/lambda_scan.py at a tiny size: its files and their structure, not the values."""

import csv
import json
from pathlib import Path

import pytest

from benchmarks import lambda_scan

ROW = {"system": "pendulum", "iteration": "0", "x": "[]"}


def _row(method, seed, g, temperature=0.01):
    phi = {"temperature": temperature, "noise_std": 2.0 + seed}
    psi = {"length_mean": 1.0, "length_std": 0.01}
    return {
        **ROW,
        "method": method,
        "seed": str(seed),
        "g": str(g),
        "phi": json.dumps(phi),
        "psi": json.dumps(psi),
    }


def test_best_points_per_method_and_per_seed():
    rows = [
        _row("a", 0, -5.0),
        _row("a", 1, -3.0),
        _row("a", 1, "nan"),
        _row("b", 0, -9.0),
        _row("c", 0, -1.0),
    ]
    best = lambda_scan.best_points(rows, ["b", "a"], per_seed=False)
    assert [(p.method, p.seed, p.g) for p in best] == [("b", 0, -9.0), ("a", 1, -3.0)]
    seeds = lambda_scan.best_points(rows, ["a"], per_seed=True)
    assert [(p.seed, p.g, p.noise_std) for p in seeds] == [(0, -5.0, 2.0), (1, -3.0, 3.0)]
    with pytest.raises(ValueError, match="d"):
        lambda_scan.best_points(rows, ["d"], per_seed=False)


def test_the_grid_is_log_spaced_keeps_both_ends_and_the_ranges_bounds():
    grid = lambda_scan.lambda_grid(1e-4, 50.0, 4, (0.01, 10.0, 1e-4, 99.0))
    assert grid[0] == 1e-4 and grid[-1] == 50.0 and len(grid) == 24
    assert grid == sorted(set(grid)) and 0.01 in grid and 10.0 in grid and 99.0 not in grid
    assert lambda_scan.lambda_grid(0.5, 20.0, 1) == [0.5, 1.0, 10.0, 20.0]


def test_the_log_control_range_is_the_run_s():
    manifest = Path(lambda_scan.ROOT, "results/paper/pendulum_lambda_log/manifest.json")
    options = json.loads(manifest.read_text())["config"]["system_options"]
    assert options == [["pendulum", "temperature_range", [*lambda_scan.LOG_CONTROL_RANGE, True]]]


def test_smoke_run_writes_the_csv_figure_and_table_with_common_keys(tmp_path, capsys):
    source = tmp_path / "results.csv"
    rows = [_row("a", 0, -5.0), _row("a", 1, -4.0, 0.5), _row("b", 0, -2.0)]
    with source.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lambda_scan.main(
        [
            "--source",
            str(source),
            "--methods",
            "a,b",
            "--points",
            "seed-best",
            "--lambda-min",
            "0.01",
            "--lambda-max",
            "10",
            "--per-decade",
            "1",
            "--num-episodes",
            "2",
            "--num-samples",
            "4",
            "--horizon",
            "2",
            "--episode-length",
            "3",
            "--out",
            str(tmp_path / "out"),
        ]
    )
    printed = capsys.readouterr().out
    assert "cpu" in printed.lower().splitlines()[0] and "jax" in printed.splitlines()[0]
    out = tmp_path / "out"
    assert (out / "scan_seed-best.png").stat().st_size > 0
    with (out / "scan_seed-best.csv").open() as f:
        table = list(csv.DictReader(f))
    assert list(table[0]) == lambda_scan.FIELDS
    grid = [0.01, 0.1, 1.0, 10.0]
    assert [(r["method"], r["source_seed"]) for r in table[::4]] == [
        ("a", "0"),
        ("a", "1"),
        ("b", "0"),
    ]
    assert [float(r["temperature"]) for r in table] == grid * 3
    assert {r["num_episodes"] for r in table} == {"2"}
    assert all(float(r["g_mean"]) < 0 and float(r["g_std"]) >= 0 for r in table)
    # common random numbers: the two points of equal (σ_ε, ψ) give equal g at every λ
    a0 = [r["g_mean"] for r in table if (r["method"], r["source_seed"]) == ("a", "0")]
    b0 = [r["g_mean"] for r in table if r["method"] == "b"]
    assert a0 == b0
    md = (out / "scan_seed-best.md").read_text()
    assert md.count("\n| 0.1 | ") == 1 and "| a | 2 |" in md and "| b | 1 |" in md
