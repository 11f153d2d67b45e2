"""The C MuJoCo world-step benchmark: its flags and a tiny run of both systems."""

from __future__ import annotations

import pytest

from benchmarks import c_mujoco


def test_flags_are_checked():
    args = c_mujoco.parse(["--systems", "fetch_reach", "--threads", "1,2", "--batch", "3"])
    assert (args.systems, args.threads, args.batch) == (("fetch_reach",), (1, 2), 3)
    for bad in (["--systems", "ant"], ["--threads", "two"], ["--threads", "0"], ["--batch", "0"]):
        with pytest.raises(SystemExit):
            c_mujoco.parse(bad)


def test_a_tiny_run_writes_the_machine_line_and_a_row_per_system_and_thread(tmp_path):
    out = tmp_path / "c.md"
    argv = ["--batch", "4", "--mjx-batch", "0", "--threads", "1", "--repeats", "1"]
    lines = c_mujoco.main([*argv, "--out", str(out)])
    assert "load average" in lines[0]
    rows = [line for line in lines if line.startswith("| half_cheetah") or "| fetch_reach" in line]
    assert len(rows) == 2 and all("| 4 | 1 |" in row for row in rows)
    assert out.read_text().startswith(lines[0])
