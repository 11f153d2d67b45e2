"""g at hand-picked beliefs about the box under ``ranges="wide"`` (not a tuning loop).

Each belief is evaluated on the same episode keys (common random numbers), lambda fixed,
every std the smallest of its range; prints a Markdown table of g, the episode std, the
std of one g at the sweep's n_e, and the steps a collision sphere was inside the true box's
1 cm margin.

    python results/panda_wide/sanity_check.py K T EPISODE_LENGTH EPISODES N_E_OF_SWEEP
"""

import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from amppi.control import MPPIParams
from amppi.distributions import GammaParams
from amppi.envs import make
from amppi.envs.panda.reach import TRUE_BOX, make_reach
from amppi.loop import EvalConfig, make_trajectory

K, T, LENGTH, EPISODES, SWEEP_NE = (int(a) for a in sys.argv[1:6])
TEMPERATURE = 0.1
task = make("panda_reach", ranges="wide")
true = np.asarray(TRUE_BOX)
low = np.array([r[0] for r in task.theta_mean_ranges])
high = np.array([r[1] for r in task.theta_mean_ranges])
std = jnp.array([r[0] for r in task.theta_std_ranges])
beliefs = {
    "true box": true,
    "all 0.5x (range's low end)": low,
    "all 2x (range's high end)": high,
    "z 0.5x, x y true": np.array([true[0], true[1], low[2]]),
    "z 2x, x y true": np.array([true[0], true[1], high[2]]),
    "y 0.5x, x z true": np.array([true[0], low[1], true[2]]),
    "y 2x, x z true": np.array([true[0], high[1], true[2]]),
    "x 0.5x, y z true": np.array([low[0], true[1], true[2]]),
    "x 2x, y z true": np.array([high[0], true[1], true[2]]),
}
sizes = EvalConfig(num_samples=K, horizon=T, num_episodes=EPISODES, episode_length=LENGTH)
reach = make_reach()
trajectory = make_trajectory(task, sizes)
theta = jnp.asarray(true)


@jax.jit
def run(keys, mean):
    params = MPPIParams(jnp.asarray(TEMPERATURE), jnp.asarray(task.noise_std))
    traj = jax.vmap(trajectory, in_axes=(0, None, None))(keys, params, GammaParams(mean, std))
    return traj


keys = jax.random.split(jax.random.key(0), EPISODES)
print(
    f"K = {K}, T = {T}, {LENGTH} steps, {EPISODES} episodes on shared keys, "
    f"lambda = {TEMPERATURE}, every std its range's smallest; CPU\n"
)
print(
    "| belief (x, y, z) mean | g (mean return) | episode std | std of one g at n_e = "
    f"{SWEEP_NE} | steps touching the true box (mean) | s |"
)
print("|---|---|---|---|---|---|")
for name, mean in beliefs.items():
    start = time.time()
    traj = run(keys, jnp.asarray(mean))
    returns = np.asarray(jnp.sum(traj.rewards, axis=-1))
    states = traj.states
    gaps = jax.vmap(jax.vmap(reach.clearance, in_axes=(0, None)), in_axes=(0, None))(states, theta)
    touching = np.asarray(jnp.sum(jnp.min(gaps, axis=-1) < 0.01, axis=-1))
    sd = returns.std(ddof=1)
    print(
        f"| {name}: ({mean[0]:.3g}, {mean[1]:.3g}, {mean[2]:.3g}) | {returns.mean():.0f} | "
        f"{sd:.0f} | {sd / np.sqrt(SWEEP_NE):.0f} | {touching.mean():.1f} | "
        f"{time.time() - start:.0f} |",
        flush=True,
    )
