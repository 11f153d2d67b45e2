"""MJX solver settings: validation, selection by name, and closed-loop agreement with the default.

The closed-loop checks run MPPI (Eq. (2)) at one fixed (phi, psi) on each MJX system
twice, with the chosen ``"fast"`` solver and with the model's default Newton solver,
on the same keys (common random numbers: the same reset, noise and theta draws), and
compare the episode returns.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from amppi import envs
from amppi.control import MPPIParams
from amppi.distributions import GammaParams
from amppi.envs import fetch_reach, half_cheetah, mjx_common
from amppi.outer_loop import EvalConfig, make_evaluate


def test_settings_validate_their_fields():
    with pytest.raises(ValueError, match="solver must be one of"):
        mjx_common.SolverSettings(solver="pgs")
    with pytest.raises(ValueError, match="ls_iterations must be an int >= 1"):
        mjx_common.SolverSettings(ls_iterations=0)
    with pytest.raises(ValueError, match="tolerance"):
        mjx_common.SolverSettings(tolerance=-1.0)


def test_apply_sets_only_the_given_fields():
    model = half_cheetah.load_model("default")
    tolerance = model.opt.tolerance
    mjx_common.SolverSettings(solver="cg", iterations=3).apply(model)
    assert model.opt.solver == mujoco.mjtSolver.mjSOL_CG
    assert (model.opt.iterations, model.opt.ls_iterations) == (3, 50)
    assert model.opt.tolerance == tolerance


@pytest.mark.parametrize("module", [half_cheetah, fetch_reach])
def test_default_preset_is_the_xml_solver_and_the_chosen_one_is_cheaper(module):
    xml = mjx_common.load_model(*module._XML)
    default = mjx_common.solver_options(module.load_model("default"))
    assert default == mjx_common.solver_options(xml)
    assert (default["solver"], default["iterations"], default["ls_iterations"]) == (
        "newton",
        100,
        50,
    )
    chosen = mjx_common.solver_options(module.load_model())
    assert module.SOLVER == "fast"
    assert chosen["iterations"] * chosen["ls_iterations"] < 100 * 50


def test_make_picks_a_solver_by_name_and_refuses_the_rest():
    assert envs.solver_settings("half_cheetah")["preset"] == "fast"
    assert envs.solver_settings("fetch_reach", "default")["iterations"] == 100
    assert envs.solver_settings("pendulum") is None
    custom = mjx_common.SolverSettings(iterations=7)
    assert envs.solver_settings("half_cheetah", custom)["iterations"] == 7
    with pytest.raises(ValueError, match="unknown solver setting 'newest'"):
        envs.make("half_cheetah", solver="newest")
    with pytest.raises(ValueError, match="'pendulum' has no MJX solver"):
        envs.make("pendulum", solver="default")
    assert envs.make("pendulum").name == "pendulum"


def cheetah_qpos(solver, mass_scale=1.0, trials=8, steps=15):
    """``(trials, steps, nq)`` C MuJoCo cheetah qpos under random actions from gym resets."""
    rng = np.random.default_rng(1)
    model = half_cheetah.load_model(solver)
    model.body_mass[:] *= mass_scale
    model.body_inertia[:] *= mass_scale
    data = mujoco.MjData(model)
    mujoco.mj_setConst(model, data)
    out = []
    for _ in range(trials):
        mujoco.mj_resetData(model, data)
        data.qpos[:] = model.qpos0 + rng.uniform(-0.1, 0.1, model.nq)
        data.qvel[:] = 0.1 * rng.standard_normal(model.nv)
        for action in rng.uniform(-1.0, 1.0, (10, 6)):  # into motion and contact
            data.ctrl[:] = action
            mujoco.mj_step(model, data, nstep=half_cheetah.SUBSTEPS)
        trajectory = []
        for action in rng.uniform(-1.0, 1.0, (steps, 6)):
            data.ctrl[:] = action
            mujoco.mj_step(model, data, nstep=half_cheetah.SUBSTEPS)
            trajectory.append(data.qpos.copy())
        out.append(trajectory)
    return np.array(out)


def fetch_grips(solver, damping_scale=1.0, trials=3, steps=15):
    """``(trials, steps, 3)`` C MuJoCo Fetch grip positions under random mocap actions."""
    rng = np.random.default_rng(1)
    model = fetch_reach.load_model(solver)
    model.dof_damping[:] *= damping_scale
    gripper = model.body("robot0:gripper_link").id
    grip = model.site("robot0:grip").id
    fingers = [model.joint(name).qposadr[0] for name in fetch_reach.FINGERS]
    out = []
    for _ in range(trials):
        data = fetch_reach.initial_data(model)
        trajectory = []
        for action in rng.uniform(-1.0, 1.0, (steps, 3)):
            data.mocap_pos[0] = data.xpos[gripper] + fetch_reach.MAX_DISPLACEMENT * action
            data.mocap_quat[0] = data.xquat[gripper] + np.asarray(fetch_reach.GRIPPER_ROTATION)
            mujoco.mj_step(model, data, nstep=fetch_reach.SUBSTEPS)
            data.qpos[fingers] = 0.0
            mujoco.mj_forward(model, data)
            trajectory.append(data.site_xpos[grip].copy())
        out.append(trajectory)
    return np.array(out)


@pytest.mark.parametrize(
    ("trajectories", "theta_nudge"), [(cheetah_qpos, 1.01), (fetch_grips, 1.01)]
)
def test_chosen_solver_tracks_the_default_over_a_horizon_closer_than_a_1pct_theta_change(
    trajectories, theta_nudge
):
    """C MuJoCo (float64), 15 control steps (a planning horizon) of random actions.

    Open loop and C-side only, so it runs in a second: the chosen setting must stay
    closer to the default solver than the default solver does to itself with theta
    scaled by 1.01 (smaller than most of Table 1's psi std range). Measured here (median
    over trials of the largest coordinate difference after the 15 steps): cheetah, 1 %
    mass 0.10, iterations 4 / ls 4 exactly 0, 2 / 4 0.080 (fails); Fetch, 1 % damping
    8.9e-6 m, 4 / 6 and 2 / 4 (``fast``) exactly 0, 1 / 4 1.6e-3 m (fails). C's line
    search stops early while MJX's always runs ``ls_iterations`` steps, so this screens
    iterations, not ls.
    """
    default = trajectories("default")
    nudged = trajectories("default", theta_nudge)
    chosen = trajectories("fast")
    theta_gap = np.median(np.abs(nudged - default).max(axis=-1)[:, -1])
    solver_gap = np.median(np.abs(chosen - default).max(axis=-1)[:, -1])
    assert theta_gap > 0
    assert solver_gap < 0.1 * theta_gap


def episode_returns(system: str, solver: str, config: EvalConfig, params, psi, keys):
    """``(len(keys) * n_e,)`` MPPI episode returns of ``system`` under a solver preset."""
    task = envs.make(system, solver=solver)
    evaluate = make_evaluate(task, config)
    run = jax.jit(jax.vmap(lambda key: evaluate(key, params, psi)[1].returns))
    return np.asarray(run(keys)).ravel()


def assert_fast_matches_default(
    system: str, config: EvalConfig, temperature: float, min_spread: float
) -> None:
    """MPPI at (temperature, sigma 0.3), psi = (1, 0.05), one key: under ``fast`` the mean
    return lies within 0.1 and every episode within 0.25 of the default's episode std."""
    params = MPPIParams(jnp.asarray(temperature), jnp.asarray(0.3))
    psi = GammaParams(jnp.array([1.0]), jnp.array([0.05]))
    keys = jax.random.split(jax.random.key(0), 1)
    fast = episode_returns(system, "fast", config, params, psi, keys)
    default = episode_returns(system, "default", config, params, psi, keys)
    spread = np.std(default)
    assert spread > min_spread
    assert abs(np.mean(fast) - np.mean(default)) < 0.1 * spread
    assert np.max(np.abs(fast - default)) < 0.25 * spread


@pytest.mark.slow
def test_cheetah_closed_loop_returns_match_the_default_solver():
    """Half-Cheetah, K = 32, T = 5, 8-step episodes, 6 episodes, phi = (0.1, 0.3), psi = (1, 0.05).

    Tolerance: the mean return within 0.1 and every episode within 0.25 of the default
    solver's episode std. Measured (CPU, float32): default mean 2.678, std 0.801;
    ``fast`` (4 / 4) and 4 / 6 the same six returns to 1e-4; 3 / 4 and 3 / 6 mean 2.697, one
    episode off by 0.113 (would pass); 2 / 4 mean 2.763, largest 0.434 (fails both bounds).
    Slow: two MJX MPPI programs compile for about 1 CPU-minute each (2 min 16 s CPU,
    8 min 20 s wall on this shared 2-core VM), too much for CI's 7-minute budget.
    """
    config = EvalConfig(num_samples=32, horizon=5, num_episodes=6, episode_length=8)
    assert_fast_matches_default("half_cheetah", config, temperature=0.1, min_spread=0.1)


@pytest.mark.slow
def test_fetch_closed_loop_returns_match_the_default_solver():
    """FetchReach, K = 32, T = 4, 6-step episodes, 4 episodes, phi = (0.02, 0.3), psi = (1, 0.05).

    Tolerance as for the cheetah (mean within 0.1, every episode within 0.25 of the
    default's episode std). Not yet run to completion here (the shared CPU was too
    loaded); on an H100 the sweep's program at 30-step episodes gave 90 candidates' mean
    returns within 0.019 of the default's under ``fast`` (2 / 4; episode std 0.64,
    ``fetch_reach.SOLVERS``). Slow for the same compile cost as the cheetah's.
    """
    config = EvalConfig(num_samples=32, horizon=4, num_episodes=4, episode_length=6)
    assert_fast_matches_default("fetch_reach", config, temperature=0.02, min_spread=1e-3)
