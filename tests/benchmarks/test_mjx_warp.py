"""The MJX-JAX against MuJoCo Warp step benchmark: its table, its flags, a tiny run."""

from __future__ import annotations

import pytest

from benchmarks import mjx_warp


def test_table_gives_ms_per_step_and_the_jax_over_warp_ratio():
    rows = [
        mjx_warp.Row("fetch_reach", "jax", "fast", 8, 20, 22.7, 5.3, 5.26),
        mjx_warp.Row("fetch_reach", "warp", "fast", 8, 20, 1.6, 30.0, 0.144),
        mjx_warp.Row("half_cheetah", "jax", "fast", 8, 20, 10.0, 0.02, 0.02),
    ]
    assert rows[0].step_ms == pytest.approx(263.0)
    lines = mjx_warp.table(rows)
    assert lines[2] == "| fetch_reach | jax | fast | 8 | 20 | 22.7 | 5.3 | 263 |  |"
    assert lines[3] == "| fetch_reach | warp | fast | 8 | 20 | 1.6 | 30.0 | 7.2 | 36.5 |"
    assert lines[4].endswith("| 1 |  |")  # no Warp row for the cheetah: no ratio


def test_flags_are_checked():
    args = mjx_warp.parse(["--systems", "fetch_reach", "--impls", "jax", "--batch", "3"])
    assert (args.systems, args.impls, args.batch) == (("fetch_reach",), ("jax",), 3)
    with pytest.raises(SystemExit):
        mjx_warp.parse(["--systems", "ant"])
    with pytest.raises(SystemExit):
        mjx_warp.parse(["--steps", "0"])
    with pytest.raises(ValueError, match="impl must be one of"):
        mjx_warp.parse(["--impls", "cpp"])


@pytest.mark.slow  # compiles a batched mjx.step loop: tens of CPU seconds
def test_a_tiny_run_writes_the_machine_line_and_the_table(tmp_path):
    out = tmp_path / "warp.md"
    argv = ["--systems", "half_cheetah", "--impls", "jax", "--batch", "2", "--steps", "2"]
    (row,) = mjx_warp.main([*argv, "--repeats", "1", "--out", str(out)])
    assert (row.system, row.impl, row.batch, row.steps) == ("half_cheetah", "jax", 2, 2)
    assert row.compile_s > 0 and row.first_call_s > 0 and row.call_s > 0
    text = out.read_text()
    assert text.startswith("device: ") and "mujoco-mjx " in text and "warp-lang " in text
    assert text.count("| half_cheetah | jax | fast | 2 | 2 |") == 1
