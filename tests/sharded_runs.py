"""Sharded and single-device runs side by side, for ``tests/test_sharding.py``.

Run as ``python tests/sharded_runs.py OUT.npz`` in a process whose ``XLA_FLAGS`` hold
``--xla_force_host_platform_device_count=4`` (the flag only acts before JAX starts,
hence a process of its own). Writes the outputs of both runs and how they were laid
out over the devices.
"""

import os
import sys

import jax
import jax.numpy as jnp
import numpy as np

from amppi import envs, multi_device
from amppi.control import MPPIConfig, MPPIParams, mppi
from amppi.distributions import GammaParams
from amppi.optim import registry as optim
from amppi.outer_loop import EvalConfig, make_run

jax.config.update("jax_compilation_cache_dir", os.environ.get("JAX_CACHE_DIR", ".jax_cache"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)

SEEDS = 3  # pads to 4 on 4 devices
ITERATIONS = 2
NUM_SAMPLES = 64
STEPS = 10


def seed_runs(task) -> dict:
    """The sweep's batch: a tiny adaptive run vmapped over seeds, sharded along seeds."""
    optimisers = [optim.make("random", task.space.ndim, ITERATIONS)]
    evaluation = EvalConfig(num_samples=16, horizon=5, num_episodes=2, episode_length=8)
    run = make_run(task, optimisers, [0], ITERATIONS, evaluation)
    keys = jnp.stack([jax.random.key(s) for s in range(SEEDS)])
    single = jax.jit(jax.vmap(run))(keys)
    mesh = multi_device.local_mesh()
    sharded = jax.jit(multi_device.sharded_vmap(run, mesh))(multi_device.shard_batch(keys, mesh))
    return {
        "seeds_single_g": single.g,
        "seeds_single_x": single.x,
        "seeds_sharded_g": sharded.g,
        "seeds_sharded_x": sharded.x,
        "seeds_devices": len(sharded.g.sharding.device_set),
        "seeds_shard_sizes": [shard.data.shape[0] for shard in sharded.g.addressable_shards],
    }


def rollout_runs(task) -> dict:
    """One closed-loop episode of big-K MPPI, its K rollouts sharded or not."""
    env = task.env
    true_theta = jnp.asarray(task.true_theta)
    params = MPPIParams.create(1.0, 2.0)
    psi = GammaParams.create([1.0], [0.1])

    def episode(config: MPPIConfig, key):
        controller = mppi(env.step, lambda s, a, theta: -env.reward(s, a, theta), config)

        def control_step(carry, step_key):
            state, cstate = carry
            action, cstate, info = controller.step(step_key, cstate, state, params, psi)
            return (env.step(state, action, true_theta), cstate), (action, info.costs)

        carry = (env.reset(key, true_theta), controller.init(key))
        return jax.lax.scan(control_step, carry, jax.random.split(key, STEPS))[1]

    config = MPPIConfig(NUM_SAMPLES, 10, task.action_low, task.action_high)
    key = jax.random.key(0)
    single_actions, single_costs = jax.jit(lambda k: episode(config, k))(key)
    sharded_config = multi_device.shard_rollouts(config)
    sharded_actions, sharded_costs = jax.jit(lambda k: episode(sharded_config, k))(key)
    try:
        multi_device.shard_rollouts(MPPIConfig(30, 10, task.action_low, task.action_high))
        indivisible = ""
    except ValueError as error:
        indivisible = str(error)
    return {
        "rollouts_single_actions": single_actions,
        "rollouts_single_costs": single_costs,
        "rollouts_sharded_actions": sharded_actions,
        "rollouts_sharded_costs": sharded_costs,
        "rollouts_cost_devices": len(sharded_costs.sharding.device_set),
        "rollouts_cost_spec": [str(axis) for axis in sharded_costs.sharding.spec],
        "rollouts_indivisible_error": indivisible,
    }


def main(out: str) -> None:
    task = envs.make("pendulum")
    arrays = {"device_count": jax.device_count(), **seed_runs(task), **rollout_runs(task)}
    np.savez(out, **{name: np.asarray(value) for name, value in arrays.items()})


if __name__ == "__main__":
    main(sys.argv[1])
