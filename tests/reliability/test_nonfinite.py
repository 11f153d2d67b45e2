"""Non-finite numbers inside jit: diverging rollouts get zero weight and are counted;
a diverging episode yields a failed g that the optimisers skip."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from amppi.control import MPPIParams
from amppi.distributions import GammaParams
from amppi.envs import make
from amppi.envs.base import Env
from amppi.optim import registry
from amppi.optim.base import valid_mask
from amppi.outer_loop import EvalConfig, make_evaluate, make_run


def diverging_pendulum(threshold: float):
    """The pendulum, except that a rod longer than ``threshold`` makes the state NaN."""
    task = make("pendulum")
    base = task.env

    def step(state, action, theta):
        next_state = base.step(state, action, theta)
        return jnp.where(theta[0] > threshold, jnp.nan, next_state)

    env = Env(reset=base.reset, step=step, reward=base.reward)
    return dataclasses.replace(task, env=env)


SMALL = EvalConfig(num_samples=32, horizon=5, num_episodes=2, episode_length=12)
PARAMS = MPPIParams(jnp.asarray(1.0), jnp.asarray(2.0))


def test_diverging_rollouts_get_zero_weight_and_are_counted():
    task = diverging_pendulum(threshold=1.05)  # the true rod (1.0) is fine
    evaluate = jax.jit(make_evaluate(task, SMALL))
    # theta ~ Gamma(mean 1.05, std 0.05): about half of the rollouts diverge
    g, metrics = evaluate(
        jax.random.key(0), PARAMS, GammaParams(jnp.array([1.05]), jnp.array([0.05]))
    )
    assert np.isfinite(float(g))
    total = SMALL.num_samples * SMALL.num_episodes * SMALL.episode_length
    assert 0.2 * total < int(metrics.nonfinite_rollouts) < 0.8 * total
    assert int(metrics.kept_plan_steps) == 0

    # every rollout diverges: the plan is kept at every step, and the episode still runs
    g, metrics = evaluate(
        jax.random.key(0), PARAMS, GammaParams(jnp.array([1.5]), jnp.array([0.01]))
    )
    assert np.isfinite(float(g))
    assert int(metrics.nonfinite_rollouts) == total
    assert int(metrics.kept_plan_steps) == SMALL.num_episodes * SMALL.episode_length


def test_a_diverging_episode_is_a_failed_g_that_optimisers_skip():
    task = diverging_pendulum(threshold=0.5)  # the true system itself diverges
    g, _ = jax.jit(make_evaluate(task, SMALL))(
        jax.random.key(0), PARAMS, GammaParams(jnp.array([0.3]), jnp.array([0.01]))
    )
    assert not np.isfinite(float(g))

    optimiser = registry.make("random", task.space.ndim, 4)
    run = jax.jit(make_run(task, [optimiser], [0], 4, SMALL))
    result = run(jax.random.key(1))
    assert not bool(jnp.any(jnp.isfinite(result.g)))
    assert bool(jnp.all(jnp.isfinite(result.x)))
    state = optimiser.init(jax.random.key(0))
    for x, value in zip(result.x[0], result.g[0], strict=True):
        state = optimiser.tell(state, x, value)
    assert int(state.count) == 4 and not bool(jnp.any(valid_mask(state)))


# A minute of Half-Cheetah compile on 2 cores; the weighting and the counts are CI's through
# the pendulum tests above, this checks that MJX's overflow reaches them: pytest -m slow
@pytest.mark.slow
def test_mjx_rollouts_diverging_at_extreme_theta_get_zero_weight_and_are_counted():
    """Half-Cheetah: a mass scale near float32's maximum overflows MJX's dynamics to NaN.

    With psi = Gamma(mean 1e20, std 1e20), alpha = mu^2 / sigma^2 overflows too, so every
    theta draw and every rollout is non-finite: MPPI keeps its plan at every step, the
    count says so, and the true system (kappa_m = 1) still yields a finite g.
    """
    task = make("half_cheetah", impl="jax")
    state = jax.jit(task.env.reset)(jax.random.key(0), jnp.array([1.0]))
    thetas = jnp.array([[1.0], [3e38]])
    stepped = jax.jit(jax.vmap(task.env.step, in_axes=(None, None, 0)))(state, jnp.ones(6), thetas)
    finite = np.isfinite(np.asarray(stepped.qpos)).all(axis=1)
    assert finite.tolist() == [True, False]

    config = EvalConfig(num_samples=4, horizon=2, num_episodes=1, episode_length=3)
    evaluate = jax.jit(make_evaluate(task, config))
    total = config.num_samples * config.num_episodes * config.episode_length
    params = MPPIParams(jnp.asarray(0.1), jnp.asarray(0.5))
    g, metrics = evaluate(
        jax.random.key(1), params, GammaParams(jnp.array([1e20]), jnp.array([1e20]))
    )
    assert np.isfinite(float(g))
    assert int(metrics.nonfinite_rollouts) == total
    assert int(metrics.kept_plan_steps) == config.num_episodes * config.episode_length
    g, metrics = evaluate(
        jax.random.key(1), params, GammaParams(jnp.array([1.0]), jnp.array([0.01]))
    )
    assert np.isfinite(float(g)) and int(metrics.nonfinite_rollouts) == 0
