"""Sharding over several devices gives the single-device numbers, laid out over the devices.

Four CPU devices need ``--xla_force_host_platform_device_count=4`` before JAX starts,
so the runs happen in a subprocess (``tests/sharded_runs.py``); this process checks
what it wrote.
"""

import os
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from amppi import multi_device
from amppi.control import MPPIConfig
from amppi.workarounds import xla_flags

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("sharding") / "runs.npz"
    env = {
        **os.environ,
        # the tests' flags (conftest: the CPU flags, the optimisation level) and 4 devices
        "XLA_FLAGS": "--xla_force_host_platform_device_count=4 "
        + (os.environ.get("XLA_FLAGS") or xla_flags.cpu_flags()),
        "PYTHONPATH": str(ROOT),
    }
    subprocess.run(
        [sys.executable, str(ROOT / "tests" / "sharded_runs.py"), str(out)],
        cwd=ROOT,
        env=env,
        check=True,
        timeout=300,
    )
    return dict(np.load(out))


def test_seed_batch_is_split_over_devices_and_matches_one_device(runs):
    assert runs["device_count"] == 4
    assert runs["seeds_devices"] == 4
    assert runs["seeds_shard_sizes"].tolist() == [1, 1, 1, 1]  # 3 seeds padded to 4
    seeds = runs["seeds_single_g"].shape[0]
    # independent runs: the same program per device, so the same numbers
    np.testing.assert_array_equal(runs["seeds_sharded_g"][:seeds], runs["seeds_single_g"])
    np.testing.assert_array_equal(runs["seeds_sharded_x"][:seeds], runs["seeds_single_x"])
    np.testing.assert_array_equal(runs["seeds_sharded_g"][seeds], runs["seeds_single_g"][-1])


def test_rollouts_are_split_over_devices_and_match_one_device(runs):
    assert runs["rollouts_cost_devices"] == 4
    assert runs["rollouts_cost_spec"].tolist() == ["None", multi_device.AXIS]  # (steps, K)
    # only the order of the sums over K differs (all-reduce across devices): float32
    # round-off, through 10 closed-loop steps
    np.testing.assert_allclose(
        runs["rollouts_sharded_actions"], runs["rollouts_single_actions"], rtol=1e-4, atol=1e-5
    )
    np.testing.assert_allclose(
        runs["rollouts_sharded_costs"], runs["rollouts_single_costs"], rtol=1e-4, atol=1e-4
    )
    assert "num_samples = 30 must divide by the 4 devices" in str(
        runs["rollouts_indivisible_error"]
    )


def test_mesh_and_config_validate_their_arguments():
    with pytest.raises(ValueError, match="num_devices must be an int in 1.."):
        multi_device.local_mesh(len(jax.local_devices()) + 1)
    with pytest.raises(ValueError, match="rollout_sharding must be a jax.sharding.Sharding"):
        MPPIConfig(8, 4, (-1.0,), (1.0,), rollout_sharding="devices")
    mesh = multi_device.local_mesh()
    assert multi_device.shard_rollouts(
        MPPIConfig(8, 4, (-1.0,), (1.0,)), mesh
    ).rollout_sharding == (multi_device.batch_sharding(mesh))
