"""benchmarks/compile_side_by_side.py at its smallest: both ways timed, one table row."""

import pytest

from benchmarks import compile_side_by_side


@pytest.mark.slow  # four compiles of the pendulum's programs
def test_one_round_times_both_ways_and_writes_the_row(tmp_path, capsys):
    out = tmp_path / "table.md"
    compile_side_by_side.main(
        ["--methods", "random", "--seeds", "1", "--rounds", "1", "--out", str(out)]
    )
    text = out.read_text()
    assert text.startswith("device: ")
    assert "| pendulum | random | 1 | " in text and "(median " in text
    printed = capsys.readouterr().out
    assert "round 0: one after the other" in printed and "round 0: side by side" in printed
