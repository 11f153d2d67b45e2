"""The task amppi.tune runs: its search ranges as given."""

import numpy as np
import pytest

from amppi.tuning.user_task import as_task


def test_a_range_given_with_log_true_is_searched_on_a_log_scale():
    task = as_task("pendulum", temperature_range=(0.01, 50.0, True))
    assert task.space.dims[0].log and not task.space.dims[1].log
    low, high = task.space.decode(np.array([[0.0, 0.5, 0.5, 0.5], [0.5, 0.5, 0.5, 0.5]]))[:, 0]
    np.testing.assert_allclose([low, high], [0.01, np.sqrt(0.01 * 50.0)], rtol=1e-5)
    for bad, match in [((0.0, 50.0, True), "needs low > 0"), ((0.01, 50.0, "log"), "a bool")]:
        with pytest.raises(ValueError, match=match):
            as_task("pendulum", temperature_range=bad)
