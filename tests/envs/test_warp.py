"""MuJoCo Warp as an MJX system's implementation: the option, its errors, and parity.

Parity is checked three ways, at the systems' chosen solver preset (``fast``) with
per-world theta batched under ``vmap``: Warp against MJX-JAX (both float32) and against
C MuJoCo (float64) after 100 physics steps, and closed loop (MPPI returns at one fixed
(phi, psi) under both implementations, on the same keys). The tests that need warp-lang
skip without it (CI installs ``.[dev,ray]``); those that compile a Warp program are
slow as well (Warp's first CPU compile of the cheetah's kernels takes about a minute).
"""

import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from amppi.control import MPPIParams
from amppi.distributions import GammaParams
from amppi.envs import fetch_reach, half_cheetah, make, mjx_common
from amppi.outer_loop import EvalConfig, make_evaluate
from tests.envs.test_fetch_reach import c_trajectory, step_without_jdotv

CONTROL_STEPS = {"half_cheetah": 20, "fetch_reach": 5}  # x SUBSTEPS = 100 physics steps


def test_an_unknown_impl_is_refused():
    with pytest.raises(ValueError, match="impl must be one of jax, warp, c, got 'cuda'"):
        mjx_common.check_impl("cuda")
    with pytest.raises(ValueError, match="impl must be one of"):
        half_cheetah.make_env(impl="cpp")


def test_warp_without_warp_lang_names_the_extra(monkeypatch):
    monkeypatch.setattr(mjx_common, "_warp_installed", lambda: False)
    with pytest.raises(ValueError, match=r"pip install 'amppi\[warp\]'"):
        make("fetch_reach", impl="warp")
    assert mjx_common.check_impl("jax") == "jax"


def test_warp_buffers_are_sized_for_a_batch_of_worlds():
    cheetah = half_cheetah.load_model()
    assert mjx_common._warp_sizes(cheetah, 100, 16) == {"naconmax": 1600}
    assert mjx_common._warp_sizes(fetch_reach.load_model(), 100, 16) == {"naconmax": 0}
    with pytest.raises(ValueError, match="worlds must be an int >= 1"):
        mjx_common._warp_sizes(cheetah, 0, 16)


ABSENT_WARP = textwrap.dedent(
    """
    import importlib.abc, sys

    class Absent(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path, target=None):
            if name == "warp" or name.startswith("warp."):
                raise ModuleNotFoundError(f"No module named {name!r}", name=name)

    sys.meta_path.insert(0, Absent())
    from amppi.envs import half_cheetah
    half_cheetah.load_model()
    """
)


def test_the_systems_load_quietly_where_warp_lang_is_absent():
    """No "Failed to import warp" lines from MJX, no settotalmass deprecation from MuJoCo."""
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    done = subprocess.run(
        [sys.executable, "-c", ABSENT_WARP], capture_output=True, text=True, env=env, check=True
    )
    assert done.stdout == ""
    assert "settotalmass" not in done.stderr
    assert "Failed to import" not in done.stderr


def qpos_after(env, start_of, thetas, actions):
    """``(B, nq)`` qpos after the action sequence, one world per theta, jitted and vmapped."""

    def world(theta):
        state = start_of(theta)
        return jax.lax.fori_loop(
            0, len(actions), lambda t, s: env.step(s, actions[t], theta), state
        ).qpos

    return np.asarray(jax.jit(jax.vmap(world))(thetas))


def cheetah_c_qpos(scale, start, actions):
    model = half_cheetah.load_model()
    model.body_mass[:] *= scale
    model.body_inertia[:] *= scale
    data = mujoco.MjData(model)
    mujoco.mj_setConst(model, data)
    data.qpos[:], data.qvel[:] = np.asarray(start.qpos), np.asarray(start.qvel)
    for action in np.asarray(actions):
        data.ctrl[:] = action
        mujoco.mj_step(model, data, nstep=half_cheetah.SUBSTEPS)
    return data.qpos.copy()


@pytest.mark.slow  # Warp's CPU compile of the cheetah's kernels: about a minute
def test_cheetah_under_warp_matches_jax_and_c_mujoco_after_100_steps():
    """Four mass scales (0.5, 1, 1.5, 2), one reset, 20 random control steps (100 physics steps).

    Float32 against C MuJoCo's float64, largest qpos difference per scale, measured (CPU):
    Warp 6.0e-3 / 1.1e-4 / 1.1e-5 / 1.7e-4, MJX-JAX 1.7e-3 / 4.3e-5 / 8.7e-6 / 1.2e-4
    (Warp against MJX-JAX at most 4.3e-3), while the scales move qpos by 0.26-0.71 from
    scale 1. Tolerance: Warp closer to C than C is to itself at 1 % more mass, and within
    5x MJX-JAX's float32 error. (From rest, under one constant action, the first CPU try
    had Warp within 2.4e-6 of MJX-JAX: contacts under random actions amplify round-off.)
    """
    pytest.importorskip("warp")
    thetas = jnp.array([[0.5], [1.0], [1.5], [2.0]])
    actions = jax.random.uniform(jax.random.key(1), (CONTROL_STEPS["half_cheetah"], 6), minval=-1)
    qposs, starts = {}, {}
    for impl in ("jax", "warp"):
        env = half_cheetah.make_env(impl=impl, warp_worlds=len(thetas))
        starts[impl] = jax.jit(env.reset)(jax.random.key(0), thetas[1])
        qposs[impl] = qpos_after(
            env, lambda th, e=env: e.reset(jax.random.key(0), th), thetas, actions
        )
    np.testing.assert_allclose(starts["warp"].qpos, starts["jax"].qpos, atol=1e-6)
    ref = np.array([cheetah_c_qpos(k, starts["jax"], actions) for k in thetas[:, 0]])
    nudged = np.array([cheetah_c_qpos(1.01 * k, starts["jax"], actions) for k in thetas[:, 0]])
    nudge_gap = np.abs(nudged - ref).max(axis=-1)
    gaps = {impl: np.abs(qposs[impl] - ref).max(axis=-1) for impl in qposs}
    print(f"1 % mass {nudge_gap}, warp-C {gaps['warp']}, jax-C {gaps['jax']}")
    assert np.all(gaps["warp"] < nudge_gap)
    assert gaps["warp"].max() < 5 * max(gaps["jax"].max(), 1e-5)


def fetch_c_trajectory(scale, actions, substep):
    """``(N, 3)`` grip positions and ``(N, nq)`` qpos of C MuJoCo's FetchReach."""
    model = fetch_reach.load_model()
    data = fetch_reach.initial_data(model)
    model.dof_damping[:] *= scale
    return c_trajectory(model, data, actions, substep)


@pytest.mark.slow  # compiles the Fetch program under both implementations
def test_fetch_under_warp_matches_c_mujoco_with_the_welds_jdot_v_term():
    """Three damping scales, 5 random control steps (100 physics steps) from the fixed start.

    MuJoCo Warp, like C's ``mj_step`` and unlike MJX-JAX, adds ``Jdot * qvel`` to the
    weld's reference acceleration: Warp matches ``mj_step`` and differs from MJX-JAX as
    much as ``mj_step`` does from ``mj_step`` without the term. Measured (CPU): Warp
    against ``mj_step`` at most 1.1e-4 in qpos and 2.4e-5 m at the grip; MJX-JAX against
    ``mj_step`` without the term 7.3e-5 and 7.0e-5 m; the term itself moves qpos by
    8.6e-3 at scale 1 (2.0e-3 m at the grip).
    """
    pytest.importorskip("warp")
    scales = (1.0, 5.0, 20.0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.0, 1.0, (CONTROL_STEPS["fetch_reach"], 3))
    env = fetch_reach.make_env(impl="warp")
    grip = fetch_reach.load_model().site("robot0:grip").id

    def world(theta):
        def body(state, action):
            after = env.step(state, action, theta)
            return after, (after.site_xpos[grip], after.qpos)

        return jax.lax.scan(body, env.reset(None, theta), jnp.asarray(actions, jnp.float32))[1]

    grips, qposs = jax.device_get(jax.jit(jax.vmap(world))(jnp.array(scales)[:, None]))
    for i, scale in enumerate(scales):
        ref_grip, ref_qpos = fetch_c_trajectory(scale, actions, mujoco.mj_step)
        np.testing.assert_allclose(grips[i], ref_grip, atol=2e-4)
        np.testing.assert_allclose(qposs[i], ref_qpos, atol=1e-3)
    _, without_term = fetch_c_trajectory(1.0, actions, step_without_jdotv)
    assert np.abs(qposs[0] - without_term).max() > 5e-3


def episode_returns(system, impl, config, params, psi, **options):
    """``(n_e,)`` MPPI episode returns of ``system`` under ``impl``, key 0."""
    task = make(system, impl=impl, **options)
    evaluate = make_evaluate(task, config)
    returns = jax.jit(lambda key: evaluate(key, params, psi)[1].returns)(jax.random.key(0))
    return np.asarray(returns).ravel()


def assert_warp_matches_jax(system, config, temperature, min_spread, **options):
    """MPPI at (temperature, sigma 0.3), psi = (1, 0.05), common random numbers: under
    Warp the mean return lies within 0.1 and every episode within 0.25 of MJX-JAX's
    episode std (the solver presets' closed-loop tolerance, ``test_solver``)."""
    params = MPPIParams(jnp.asarray(temperature), jnp.asarray(0.3))
    psi = GammaParams(jnp.array([1.0]), jnp.array([0.05]))
    on_jax = episode_returns(system, "jax", config, params, psi)
    on_warp = episode_returns(system, "warp", config, params, psi, **options)
    print(f"{system}: jax {on_jax}, warp {on_warp}")
    spread = np.std(on_jax)
    assert spread > min_spread
    assert abs(np.mean(on_warp) - np.mean(on_jax)) < 0.1 * spread
    assert np.max(np.abs(on_warp - on_jax)) < 0.25 * spread


@pytest.mark.slow
def test_cheetah_closed_loop_returns_under_warp_match_jax():
    """Half-Cheetah, K = 32, T = 5, 8-step episodes x 6, phi = (0.1, 0.3), psi = (1, 0.05).

    Measured (CPU, float32): MJX-JAX mean return 1.9817 (episode std 1.087), Warp 1.9820;
    the largest episode difference 0.0067 (tolerance 0.27), the means' 0.0003 (0.109).
    About 2.5 minutes on this 2-core machine with Warp's kernels cached.
    """
    pytest.importorskip("warp")
    config = EvalConfig(num_samples=32, horizon=5, num_episodes=6, episode_length=8)
    assert_warp_matches_jax(
        "half_cheetah", config, temperature=0.1, min_spread=0.1, warp_worlds=6 * 32
    )


@pytest.mark.slow
def test_fetch_closed_loop_returns_under_warp_match_jax():
    """FetchReach, K = 32, T = 4, 6-step episodes x 4, phi = (0.02, 0.3), psi = (1, 0.05).

    The plan models differ by the weld's Jdot * qvel term (Warp has it, MJX-JAX not).
    """
    pytest.importorskip("warp")
    config = EvalConfig(num_samples=32, horizon=4, num_episodes=4, episode_length=6)
    assert_warp_matches_jax("fetch_reach", config, temperature=0.02, min_spread=1e-3)
