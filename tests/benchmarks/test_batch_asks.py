from benchmarks import batch_asks


def test_quick_run_reports_both_columns_and_equal_columns_at_q_1(tmp_path, capsys):
    out = tmp_path / "batch.md"
    batch_asks.main(
        "--methods random --problems branin --batches 1,2 --iterations 4 --seeds 2 --out".split()
        + [str(out)]
    )
    rows = [line for line in out.read_text().splitlines() if line.startswith("| branin")]
    assert len(rows) == 2
    cells = [row.split(" | ") for row in rows]
    assert cells[0][3].split(" (")[0] == cells[0][4].split(" (")[0]  # q = 1: the same run
    assert cells[1][3].endswith("(8)") and cells[1][4].endswith("(2)")
    assert "cpu" in capsys.readouterr().out.lower()
