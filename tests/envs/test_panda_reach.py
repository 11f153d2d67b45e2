import chex
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from amppi.control import MPPIParams
from amppi.distributions import GammaParams
from amppi.envs import make
from amppi.envs.panda_kinematics import (
    attached_points,
    attachment_matrix,
    chain_from_model,
    franka_model,
    link_poses,
)
from amppi.envs.panda_reach import (
    PandaReachConfig,
    PandaState,
    box_signed_distance,
    make_reach,
)
from amppi.loop import make_controller

TRUE_THETA = jnp.array([0.3, 0.1, 0.6])
CONFIG = PandaReachConfig()


@pytest.fixture(scope="module")
def model():
    return franka_model()


@pytest.fixture(scope="module")
def reach():
    return make_reach()


def mujoco_trajectory(model, chain, accelerations):
    """C MuJoCo along the same commands: NumPy velocity update, ``mj_integratePos``, FK."""
    data = mujoco.MjData(model)
    data.qpos[chain.qpos_index] = CONFIG.start_qpos
    qvel = np.zeros(model.nv)
    bodies = [model.body(name).id for name in chain.body_names]
    site = model.site("end_effector").id
    xpos, xmat, ee = [], [], []
    for u in accelerations:
        mujoco.mj_kinematics(model, data)
        xpos.append(data.xpos[bodies].copy())
        xmat.append(data.xmat[bodies].reshape(-1, 3, 3).copy())
        ee.append(data.site_xpos[site].copy())
        u = np.clip(u, -CONFIG.max_joint_accel, CONFIG.max_joint_accel)
        qvel[chain.qpos_index] = np.clip(
            qvel[chain.qpos_index] + CONFIG.dt * u, -CONFIG.max_joint_speed, CONFIG.max_joint_speed
        )
        mujoco.mj_integratePos(model, data.qpos, qvel, CONFIG.dt)
    return np.array(xpos), np.array(xmat), np.array(ee)


def test_kinematics_trajectory_matches_c_mujoco(model, reach):
    """60 steps of smooth random accelerations from the start: link poses and end effector."""
    chain = chain_from_model(model)
    times = np.arange(60)[:, None] * CONFIG.dt
    phases = np.random.default_rng(0).uniform(0, 2 * np.pi, (2, 7))
    accelerations = 3.0 * np.sin(4.0 * times + phases[0]) + 2.0 * np.cos(7.0 * times + phases[1])
    ref_xpos, ref_xmat, ref_ee = mujoco_trajectory(model, chain, accelerations)

    env = reach.env

    @jax.jit
    def trajectory(actions):
        def body(state, action):
            poses = link_poses(reach.chain, state.qpos)
            return env.step(state, action, TRUE_THETA), (*poses, reach.end_effector(state))

        return jax.lax.scan(body, env.reset(jax.random.key(0), TRUE_THETA), actions)[1]

    xpos, xmat, ee = trajectory(jnp.asarray(accelerations, jnp.float32))
    assert np.ptp(ref_ee, axis=0).max() > 0.1  # the arm really moves
    np.testing.assert_allclose(xpos, ref_xpos, atol=1e-5)
    np.testing.assert_allclose(xmat, ref_xmat, atol=1e-5)
    np.testing.assert_allclose(ee, ref_ee, atol=1e-5)


def test_collision_spheres_cover_the_collision_meshes(model, reach):
    """Every collision-mesh vertex and finger geom of a link lies inside one of its spheres."""
    chain, spheres = reach.chain, reach.spheres
    qpos = np.random.default_rng(1).uniform(chain.lower, chain.upper)
    data = mujoco.MjData(model)
    data.qpos[chain.qpos_index] = qpos
    mujoco.mj_kinematics(model, data)
    attachment = attachment_matrix(len(chain.body_names), spheres.link, spheres.centre)
    centres = np.asarray(attached_points(attachment, *link_poses(chain, jnp.asarray(qpos)))).T
    finger_bodies = {model.body("panda0_leftfinger").id, model.body("panda0_rightfinger").id}
    covered = 0
    for geom in range(model.ngeom):
        body = int(model.geom_bodyid[geom])
        is_mesh = model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_MESH
        if body in finger_bodies and not is_mesh:
            link, points = len(chain.body_names) - 1, data.geom_xpos[geom][None]
        elif model.body(body).name in chain.body_names and is_mesh and model.geom_contype[geom]:
            link = chain.body_names.index(model.body(body).name)
            mesh = model.geom_dataid[geom]
            start, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
            local = model.mesh_vert[start : start + count]
            points = data.geom_xpos[geom] + local @ data.geom_xmat[geom].reshape(3, 3).T
        else:
            continue
        mine = spheres.link == link
        depth = (
            np.linalg.norm(points[:, None] - centres[mine][None], axis=-1) - spheres.radius[mine]
        )
        assert depth.min(axis=1).max() < 1e-4, model.body(body).name
        covered += len(points)
    assert covered > 1000


def test_scene_start_is_free_and_the_straight_line_hits_the_box(reach):
    start = reach.env.reset(jax.random.key(0), TRUE_THETA)
    start_ee = np.asarray(reach.end_effector(start))
    np.testing.assert_allclose(start_ee, [0.45, -0.30, 0.45], atol=0.01)
    assert float(reach.clearance(start, TRUE_THETA).min()) > CONFIG.collision_margin
    line = start_ee + np.linspace(0, 1, 101)[:, None] * (np.asarray(CONFIG.target) - start_ee)
    distance = box_signed_distance(jnp.asarray(line.T), jnp.asarray(CONFIG.box_centre), TRUE_THETA)
    assert float(distance.min()) < 0.0
    assert float(distance[-1]) > 0.0


def test_box_signed_distance():
    centre, size = jnp.zeros(3), jnp.array([2.0, 4.0, 6.0])
    points = jnp.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [2.0, 3.0, 0.0], [0.5, 0.0, 2.0]])
    np.testing.assert_allclose(
        box_signed_distance(points.T, centre, size), [-1.0, 2.0, np.sqrt(2.0), -0.5], atol=1e-6
    )


@pytest.fixture(scope="module")
def grazing_state(reach):
    """On the joint-space line from the start to the mirrored start (through the box), the
    configuration whose closest sphere is 2 mm beyond the collision margin of the true box."""
    start = np.asarray(CONFIG.start_qpos)
    mirrored = start * np.array([-1, 1, -1, 1, -1, 1, 1])
    clearance = jax.jit(reach.clearance)

    def gap(alpha):
        qpos = jnp.asarray(start + alpha * (mirrored - start), jnp.float32)
        return float(clearance(PandaState(qpos, jnp.zeros(7)), TRUE_THETA).min())

    low, high = 0.0, 0.5
    assert gap(low) > CONFIG.collision_margin + 0.002 > gap(high)
    for _ in range(40):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if gap(mid) > CONFIG.collision_margin + 0.002 else (low, mid)
    return PandaState(jnp.asarray(start + low * (mirrored - start), jnp.float32), jnp.zeros(7))


def test_bigger_box_costs_more_under_vmap_without_retracing(reach, grazing_state):
    reward = reach.env.reward
    action = jnp.zeros(7)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def rewards(thetas):
        return jax.vmap(reward, in_axes=(None, None, 0))(grazing_state, action, thetas)

    scales = jnp.array([0.9, 1.0, 1.05, 1.1, 1.2])[:, None]
    first = np.asarray(rewards(TRUE_THETA * scales))
    np.testing.assert_allclose(first[0], first[1])  # no contact with the true or a smaller box
    assert np.all(np.diff(first[1:]) < 0)  # each bigger box overlaps more spheres, more deeply
    grown = TRUE_THETA + jnp.diag(jnp.full(3, 0.04))  # one edge at a time, 4 cm longer
    second = np.asarray(rewards(jnp.concatenate([TRUE_THETA[None], grown, 0.9 * TRUE_THETA[None]])))
    assert rewards._cache_size() == 1
    np.testing.assert_allclose(second[[0, 4]], first[[1, 1]])
    assert np.all(second[1:4] <= second[0]) and second[2] < second[0]  # the width y matters


def test_mppi_reaches_the_target_without_touching_the_box(reach):
    """K = 128, T = 30, 250 steps (5 s) with the true box, two seeds."""
    task = make("panda_reach")
    env = reach.env
    ctrl = make_controller(task, num_samples=128, horizon=30)
    params = MPPIParams(jnp.asarray(0.1), jnp.asarray(task.noise_std))
    psi = GammaParams(TRUE_THETA, jnp.full(3, 1e-3))

    @jax.jit
    def episode(key):
        def body(carry, k):
            state, cstate = carry
            action, cstate, _ = ctrl.step(k, cstate, state, params, psi)
            gap = reach.clearance(state, TRUE_THETA).min()
            return (env.step(state, action, TRUE_THETA), cstate), gap

        init = (env.reset(key, TRUE_THETA), ctrl.init(key))
        (final, _), gaps = jax.lax.scan(body, init, jax.random.split(key, 250))
        return reach.end_effector(final), gaps.min()

    ee, gap = jax.vmap(episode)(jax.random.split(jax.random.key(0), 2))
    distance = np.linalg.norm(np.asarray(ee) - np.asarray(CONFIG.target), axis=-1)
    assert distance.max() < 0.05, distance
    assert float(gap.min()) > 0.0


def test_task_metadata_matches_table_1():
    task = make("panda_reach")
    assert (task.horizon, task.num_samples, task.episode_length, task.num_episodes) == (
        150,
        20,
        480,
        10,
    )
    assert task.true_theta == (0.3, 0.1, 0.6)
    assert task.noise_std_range is None and task.noise_std == 1.0
    assert task.temperature_range == (0.01, 2.0)
    assert task.space.names == (
        "temperature",
        "box_x_mean",
        "box_y_mean",
        "box_z_mean",
        "box_x_std",
        "box_y_std",
        "box_z_std",
    )
    assert make("panda_reach", num_episodes=1).num_episodes == 1
    observation = task.env.observe(task.env.reset(jax.random.key(0), TRUE_THETA))
    assert observation.shape == (17,)


def test_config_validation():
    with pytest.raises(ValueError, match="start_qpos needs 7 angles"):
        PandaReachConfig(start_qpos=(0.0,) * 6)
    with pytest.raises(ValueError, match="max_joint_accel must be > 0"):
        PandaReachConfig(max_joint_accel=0.0)
    with pytest.raises(ValueError, match="outside the joint ranges"):
        make_reach(PandaReachConfig(start_qpos=(0.0,) * 7))
