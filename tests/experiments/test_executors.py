"""The Ray executor writes the local executor's rows, and retries a cell whose worker died.

Each test starts a private Ray instance on this machine (``address="local"``), as
``--executor ray --address local`` does, and the executor shuts it down.
"""

import functools
import os
import signal

import pytest

ray = pytest.importorskip("ray")

# ray.init starts its processes by fork + exec, which JAX's at-fork hook warns about
pytestmark = pytest.mark.filterwarnings(r"ignore:os\.fork\(\) was called:RuntimeWarning")

from amppi.records import rows as result_rows  # noqa: E402
from amppi.study import executors  # noqa: E402
from amppi.study.cell_groups import plan_groups  # noqa: E402
from amppi.study.sweep import SweepConfig, run_group, run_sweep  # noqa: E402
from tests.experiments.test_sweep import TINY, without_time  # noqa: E402

#: Random search and TPE: TPE's rows differed between one Ray task per cell and the local run.
MIXED = dict(TINY, methods=("random", "tpe"))


@pytest.fixture(scope="module")
def local_rows(tmp_path_factory):
    return run_sweep(SweepConfig(**TINY, out=str(tmp_path_factory.mktemp("local"))))


@pytest.fixture(scope="module")
def local_mixed_rows(tmp_path_factory):
    return run_sweep(SweepConfig(**MIXED, out=str(tmp_path_factory.mktemp("mixed"))))


def test_ray_plans_the_local_groups(tmp_path):
    """One task per system, as the local executor batches: a cell's rounding depends on the
    vmapped width it runs at, so a task per cell would not give the local rows."""
    config = SweepConfig(**TINY, out=str(tmp_path), executor="ray", address="local")
    ray_groups = plan_groups(config, tmp_path, executors.GROUPING["ray"])
    assert ray_groups == plan_groups(config, tmp_path, executors.GROUPING["local"])
    assert len(ray_groups) == 1


@pytest.mark.slow  # a local Ray cluster starts for about 70 s on CI's 2 cores (78 s measured)
def test_ray_executor_writes_the_rows_of_the_local_one(local_mixed_rows, tmp_path):
    config = SweepConfig(**MIXED, out=str(tmp_path), executor="ray", address="local")
    assert without_time(run_sweep(config)) == without_time(local_mixed_rows)
    assert not ray.is_initialized()  # the instance it started is shut down
    for method in MIXED["methods"]:
        for seed in (0, 1):
            assert result_rows.cell_path(tmp_path, "pendulum", method, seed).exists()


@pytest.mark.slow  # minutes of MJX or Ray start-up on 2 cores: pytest -m slow
def test_a_killed_worker_s_group_is_retried(local_rows, tmp_path):
    config = SweepConfig(**TINY, out=str(tmp_path), executor="ray", address="local")
    marker = tmp_path / "killed-once"
    work = functools.partial(run_group, config, out_dir=tmp_path)

    def dies_on_first_attempt(group):
        if not marker.exists():  # the group's first attempt
            marker.touch()
            os.kill(os.getpid(), signal.SIGKILL)
        return work(group)

    groups = plan_groups(config, tmp_path, executors.GROUPING["ray"])
    timings = executors.run_ray(dies_on_first_attempt, groups, config.address, progress=False)
    assert marker.exists()
    assert [(t["system"], t["seeds"]) for t in timings] == [("pendulum", [0, 1])]
    cells = [("pendulum", "random", seed) for seed in (0, 1)]
    rows = result_rows.merge_cells(tmp_path, cells, config.iterations)
    assert without_time(rows) == without_time(local_rows)
