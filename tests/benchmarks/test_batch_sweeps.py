import numpy as np

from benchmarks.batch_sweeps import Run, first_reaching, table


def test_first_reaching_is_one_based_and_none_when_never_reached():
    curve = np.array([-3.0, -2.0, -1.0])
    assert first_reaching(curve, -2.0) == 2
    assert first_reaching(curve, 0.0) is None


def test_table_measures_each_batch_against_its_method_s_q_1_end_point():
    n = np.arange(1.0, 13.0)
    one = Run("bore-rf", 1, -12 + n, -6 + n / 2, 10 * n, 3)  # ends at 0
    four = Run("bore-rf", 4, -6 + n, -3 + n, 12 * n, 3)  # reaches 0 at iteration 6
    rows = [line.split(" | ") for line in table([four, one])[2:]]
    assert [r[1] for r in rows] == ["1", "4"]
    assert rows[0][7:9] == ["12 (120 s)", "12 (120 s)"]
    assert rows[1][7:9] == ["6 (72 s)", "3 (36 s)"]  # best: -3 + n reaches 0 at n = 3
    assert rows[1][3] == "4.0" and rows[1][4] == "6.0"  # at iteration 10 and at the end
