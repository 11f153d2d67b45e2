"""FetchReach in MJX: parity with C MuJoCo, the damping scale, contacts, and MPPI reaching."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from amppi.control import MPPIParams
from amppi.distributions import GammaParams
from amppi.envs import fetch_reach, make, mjx_common
from amppi.outer_loop import make_controller
from tests.envs.rollouts import batched_rollouts

STEPS = 50
SEEDS = 3
DAMPING_SCALES = (1.0, 5.0, 20.0)


def step_without_jdotv(model, data):
    """``mj_step`` without the Jdot*v term C MuJoCo adds to weld reference accelerations.

    MJX leaves that term out (its own tests say so); everything else is ``mj_step``.
    """
    mujoco.mj_fwdPosition(model, data)
    mujoco.mj_sensorPos(model, data)
    mujoco.mj_fwdVelocity(model, data)
    kbip = data.efc_KBIP.reshape(-1, 4)
    data.efc_aref[:] = -kbip[:, 1] * data.efc_vel - kbip[:, 0] * kbip[:, 2] * (
        data.efc_pos - data.efc_margin
    )
    mujoco.mj_fwdActuation(model, data)
    mujoco.mj_fwdAcceleration(model, data)
    mujoco.mj_fwdConstraint(model, data)
    mujoco.mj_Euler(model, data)


def gym_step(model, data, action, substep):
    """gymnasium-robotics FetchReach ``step`` (block_gripper) on C MuJoCo, in place."""
    gripper = model.body("robot0:gripper_link").id
    data.mocap_pos[0] = data.xpos[gripper] + 0.05 * np.clip(action, -1.0, 1.0)
    data.mocap_quat[0] = data.xquat[gripper] + np.array([1.0, 0.0, 1.0, 0.0])
    for _ in range(20):
        substep(model, data)
    for finger in ("robot0:r_gripper_finger_joint", "robot0:l_gripper_finger_joint"):
        data.qpos[model.joint(finger).qposadr[0]] = 0.0
    mujoco.mj_forward(model, data)


def c_trajectory(model, data, actions, substep):
    """``(N, 3)`` grip positions and ``(N, nq)`` qpos after each of the actions."""
    grip = model.site("robot0:grip").id
    grips, qposs = [], []
    for action in actions:
        gym_step(model, data, action, substep)
        grips.append(data.site_xpos[grip].copy())
        qposs.append(data.qpos.copy())
    return np.array(grips), np.array(qposs)


def gym_model():
    """reach.xml exactly as gymnasium-robotics compiles it (contacts on, geom margins 1 mm)."""
    model = mujoco.MjModel.from_xml_path(
        str(mjx_common.installed_file("gymnasium_robotics", "envs/assets/fetch/reach.xml"))
    )
    model.eq_data[0, :7] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    return model


@pytest.fixture(scope="module")
def env():
    return make("fetch_reach", solver=fetch_reach.SOLVER, impl="jax").env


@pytest.fixture(scope="module")
def start(env):
    return env.reset(jax.random.key(0), jnp.array([1.0]))


@pytest.fixture(scope="module")
def rollouts(env):
    """Jitted ``(B, N, 3)`` actions x ``(B, 1)`` thetas -> grip position, qpos, qvel per step."""
    grip = fetch_reach.load_model().site("robot0:grip").id
    return batched_rollouts(env, lambda _, after: (after.site_xpos[grip], after.qpos, after.qvel))


# Both tests below share the compiled rollouts: one xdist worker runs them (--dist loadgroup)
@pytest.mark.xdist_group("fetch_reach_rollouts")
def test_matches_c_mujoco_for_50_steps_at_three_damping_scales(rollouts, start):
    """MJX against C MuJoCo, both under the chosen solver options (``fetch_reach.SOLVER``)."""
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.2, 1.2, (STEPS, 3))  # beyond the bounds: clipping
    batch = jnp.broadcast_to(jnp.asarray(actions, jnp.float32), (3, STEPS, 3))
    thetas = jnp.array(DAMPING_SCALES)[:, None]
    grips, qposs, _ = jax.device_get(rollouts(start, batch, thetas))
    for i, scale in enumerate(DAMPING_SCALES):
        model = fetch_reach.load_model(fetch_reach.SOLVER)
        data = fetch_reach.initial_data(model)
        model.dof_damping[:] *= scale
        ref_grip, ref_qpos = c_trajectory(model, data, actions, step_without_jdotv)
        np.testing.assert_allclose(grips[i], ref_grip, atol=5e-4)
        np.testing.assert_allclose(qposs[i], ref_qpos, atol=1e-3)
    # mj_step proper adds Jdot*v to the weld; it moves the grip by about 1 cm in 50 steps.
    model = fetch_reach.load_model(fetch_reach.SOLVER)
    ref_grip, _ = c_trajectory(model, fetch_reach.initial_data(model), actions, mujoco.mj_step)
    assert np.max(np.abs(grips[0] - ref_grip)) < 0.03


@pytest.mark.xdist_group("fetch_reach_rollouts")
def test_more_damping_slows_the_arm_without_recompiling(rollouts, start):
    push = jnp.zeros((3, STEPS, 3)).at[:, :, 0].set(1.0)
    thetas = jnp.array(DAMPING_SCALES)[:, None]
    grips, _, qvels = jax.device_get(rollouts(start, push, thetas))
    grip = fetch_reach.load_model().site("robot0:grip").id
    travel = np.linalg.norm(grips[:, 4] - np.asarray(start.site_xpos[grip]), axis=-1)
    arm_speed = np.linalg.norm(qvels[:, :5, 6:13], axis=-1).mean(axis=1)
    assert travel[0] > travel[1] > travel[2] > 0
    assert arm_speed[0] > arm_speed[1] > arm_speed[2]
    rollouts(start, push, thetas * 2.0)
    assert rollouts._cache_size() == 1


def test_disabling_contacts_moves_the_grip_under_a_millimetre():
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1.0, 1.0, (60, 3))
    with_contacts = gym_model()
    ref_grip, _ = c_trajectory(
        with_contacts, fetch_reach.initial_data(with_contacts), actions, mujoco.mj_step
    )
    model = fetch_reach.load_model()
    grip, _ = c_trajectory(model, fetch_reach.initial_data(model), actions, mujoco.mj_step)
    assert np.max(np.abs(grip - ref_grip)) < 1e-3


def test_start_and_goal(env, start):
    model = gym_model()
    data = fetch_reach.initial_data(model)
    start_grip = np.asarray(start.site_xpos[model.site("robot0:grip").id])
    np.testing.assert_allclose(start_grip, data.site_xpos[model.site("robot0:grip").id], atol=2e-4)
    np.testing.assert_allclose(start_grip, (1.3418, 0.7491, 0.5347), atol=2e-4)
    distance = -float(env.reward(start, jnp.zeros(3), jnp.array([1.0])))
    np.testing.assert_allclose(
        distance, np.linalg.norm(fetch_reach.FetchReachConfig().goal_offset), rtol=1e-5
    )


@pytest.mark.slow  # minutes of MJX or Ray start-up on 2 cores: pytest -m slow
def test_mppi_with_the_true_damping_drives_gym_physics_to_the_goal():
    """MPPI plans with the MJX model; the system is the same model under C MuJoCo's mj_step.

    So the plan model lacks the weld's Jdot*v term that the system has. The grip starts
    0.17 m from the goal; each seed's mean distance over the last 10 of 50 steps must fall
    under 0.06 m. With K = 8 (Table 1's K = 3 leaves the final distance at seed-noise level
    around 0.05) these means were 0.027-0.035 m for key 0 and 0.032-0.049 m for key 1.
    """
    task = make("fetch_reach", impl="jax")
    ctrl = make_controller(task, num_samples=8)
    step = jax.jit(jax.vmap(ctrl.step, in_axes=(0, 0, 0, None, None)))
    params = MPPIParams(jnp.asarray(0.02), jnp.asarray(0.4))
    psi = GammaParams(jnp.array([1.0]), jnp.array([0.01]))
    model = fetch_reach.load_model()
    grip = model.site("robot0:grip").id
    systems = [fetch_reach.initial_data(model) for _ in range(SEEDS)]
    goal = systems[0].site_xpos[grip] + np.asarray(fetch_reach.FetchReachConfig().goal_offset)
    keys = jax.random.split(jax.random.key(0), SEEDS)
    cstate = jax.vmap(ctrl.init)(keys)
    distances = []
    for t in range(STEPS):
        states = [mjx_common.put_data(model, data) for data in systems]
        state = jax.tree.map(lambda *x: jnp.stack(x), *states)
        step_keys = jax.vmap(jax.random.fold_in, in_axes=(0, None))(keys, t)
        actions, cstate, _ = step(step_keys, cstate, state, params, psi)
        for data, action in zip(systems, np.asarray(actions), strict=True):
            gym_step(model, data, action, mujoco.mj_step)
        distances.append([np.linalg.norm(data.site_xpos[grip] - goal) for data in systems])
    distances = np.array(distances)
    assert distances[-10:].mean(axis=0).max() < 0.06
