"""The Task and Env contract, checked for every registered system (``amppi.envs.NAMES``).

Each task must: lay out its search space as ``temperature, [noise_std], <theta>_mean...,
<theta>_std...`` over Table 1's ranges; decode the unit cube to those values and encode
them back; reset, step and reward with the documented shapes and finite values at the
true theta and at another one; and take theta as a traced argument (a new theta does not
retrace). The MJX systems compile for 10-25 s per function on the CPU, so a system compiles
two here, its reset and one (reward, step), each run at the true theta and at another.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from amppi import envs
from amppi.control import MPPIParams
from amppi.distributions import GammaParams
from amppi.envs.base import Task


@pytest.fixture(scope="module", params=envs.NAMES)
def task(request: pytest.FixtureRequest) -> Task:
    return envs.make(request.param)


def expected_layout(task: Task) -> list[tuple[str, tuple[float, float]]]:
    layout = [("temperature", task.temperature_range)]
    if task.noise_std_range is not None:
        layout.append(("noise_std", task.noise_std_range))
    layout += [
        (f"{n}_mean", r) for n, r in zip(task.theta_names, task.theta_mean_ranges, strict=True)
    ]
    layout += [
        (f"{n}_std", r) for n, r in zip(task.theta_names, task.theta_std_ranges, strict=True)
    ]
    return layout


def test_the_space_is_phi_then_psi_over_table_1_ranges(task: Task) -> None:
    layout = [(d.name, (d.low, d.high)) for d in task.space.dims]
    assert layout == expected_layout(task)
    p = len(task.theta_names)
    assert task.space.ndim == 1 + (task.noise_std_range is not None) + 2 * p
    assert len(task.true_theta) == p and all(np.isfinite(task.true_theta))
    assert len(task.action_low) == len(task.action_high) >= 1
    assert all(low < high for low, high in zip(task.action_low, task.action_high, strict=True))


def test_decode_gives_the_ranges_and_encode_inverts_it(task: Task) -> None:
    d, p = task.space.ndim, len(task.theta_names)
    corners = jnp.stack([jnp.zeros(d), jnp.ones(d)])
    params, psi = task.decode(corners)
    chex.assert_shape([params.temperature, params.noise_std], (2,))
    chex.assert_shape([psi.mean, psi.std], (2, p))
    np.testing.assert_allclose(params.temperature, task.temperature_range, rtol=1e-6)
    noise = task.noise_std_range or (task.noise_std, task.noise_std)
    np.testing.assert_allclose(params.noise_std, noise, rtol=1e-6)
    np.testing.assert_allclose(psi.mean, np.array(task.theta_mean_ranges).T, rtol=1e-6)
    np.testing.assert_allclose(psi.std, np.array(task.theta_std_ranges).T, rtol=1e-6)

    x = jax.random.uniform(jax.random.key(0), (5, d))
    params, psi = task.decode(x)
    np.testing.assert_allclose(task.encode(params, psi), x, atol=1e-5)
    one_params, one_psi = task.decode(x[3])  # a batch decodes as its points do
    chex.assert_trees_all_close(
        (one_params, one_psi), jax.tree.map(lambda a: a[3], (params, psi)), rtol=1e-6
    )

    named = task.named_values(x)
    assert list(named["phi"]) == ["temperature", "noise_std"]
    assert list(named["psi"]) == [f"{n}_{s}" for n in task.theta_names for s in ("mean", "std")]
    np.testing.assert_array_equal(named["phi"]["temperature"], params.temperature)
    for i, theta in enumerate(task.theta_names):
        np.testing.assert_array_equal(named["psi"][f"{theta}_mean"], psi.mean[:, i])
        np.testing.assert_array_equal(named["psi"][f"{theta}_std"], psi.std[:, i])


def test_encode_ignores_an_untuned_noise_std(task: Task) -> None:
    psi = GammaParams(
        jnp.asarray(task.true_theta), jnp.asarray([r[0] for r in task.theta_std_ranges])
    )
    x = task.encode(MPPIParams(jnp.asarray(task.temperature_range[0]), jnp.asarray(1.0)), psi)
    chex.assert_shape(x, (task.space.ndim,))
    assert float(x[0]) == pytest.approx(0.0, abs=1e-6)


# Stepping an MJX system compiles for 30-70 s on 2 cores; their own test files step them
# against C MuJoCo in CI, so here they run with the slow tests (pytest -m slow).
STEPPED = [
    pytest.param(n, marks=pytest.mark.slow) if n in envs.MJX_SYSTEMS else n for n in envs.NAMES
]


@pytest.mark.parametrize("name", STEPPED)
def test_reset_step_reward_are_finite_and_theta_is_traced(name: str) -> None:
    task = envs.make(name)
    env = task.env
    reset = jax.jit(env.reset)  # as the systems' own tests jit it (a persistent-cache hit there)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def transition(state, action, theta):
        return env.reward(state, action, theta), env.step(state, action, theta)

    true_theta = jnp.asarray(task.true_theta)
    other_theta = jnp.asarray([high for _, high in task.theta_mean_ranges])
    low, high = jnp.asarray(task.action_low), jnp.asarray(task.action_high)
    action = low + 0.75 * (high - low)
    chex.clear_trace_counter()
    for theta in (true_theta, other_theta):
        state = reset(jax.random.key(1), theta)
        reward, after = transition(state, action, theta)
        chex.assert_shape(reward, ())
        chex.assert_trees_all_equal_shapes_and_dtypes(state, after)  # step keeps the state's form
        chex.assert_tree_all_finite((state, reward, after))
    assert reset._cache_size() == 1  # a new theta did not recompile reset


TABLE_1 = {  # (T, K, episode steps, n_e), true theta, temperature and noise ranges, psi's ranges
    "pendulum": ((10, 10, 200, 10), (1.0,), None, None, None),
    "half_cheetah": (
        (15, 10, 200, 10), (1.0,), (0.01, 1.0), (0.05, 2.0), (((0.2, 2.0),), ((0.001, 0.1),)),
    ),
    "fetch_reach": (
        (12, 3, 200, 10), (1.0,), (0.01, 0.03), (0.001, 0.5), (((1.0, 50.0),), ((0.001, 0.6),)),
    ),
    "panda_reach": ((150, 20, 480, 10), (0.3, 0.1, 0.6), (0.01, 2.0), None, None),
}  # fmt: skip


@pytest.mark.parametrize("name", sorted(TABLE_1))
def test_task_settings_match_table_1(name):
    """None: a range Table 1 does not give (checked by the layout test above instead)."""
    sizes, true_theta, temperature, noise_std, psi_ranges = TABLE_1[name]
    task = envs.make(name)
    assert (task.horizon, task.num_samples, task.episode_length, task.num_episodes) == sizes
    assert task.true_theta == true_theta
    if temperature is not None:
        assert task.temperature_range == temperature
    if noise_std is not None:
        assert task.noise_std_range == noise_std
    if psi_ranges is not None:
        assert (task.theta_mean_ranges, task.theta_std_ranges) == psi_ranges
    if name == "panda_reach":  # sigma_eps is fixed at 1, not tuned
        assert task.noise_std_range is None and task.noise_std == 1.0
    assert envs.make(name, num_episodes=1).num_episodes == 1


def test_an_unknown_system_is_refused_with_the_valid_names():
    with pytest.raises(ValueError, match="unknown system 'pendulm'; valid names: pendulum"):
        envs.make("pendulm")
