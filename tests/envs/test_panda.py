import chex
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from amppi.control import MPPIParams
from amppi.distributions import GammaParams
from amppi.envs import make
from amppi.envs.panda.kinematics import (
    attached_points,
    attachment_matrix,
    chain_from_model,
    franka_model,
    link_poses,
)
from amppi.envs.panda.reach import (
    OURS,
    RANGES,
    STORM,
    TRUE_BOX,
    BoxRanges,
    OursCost,
    PandaReachConfig,
    PandaState,
    StormCost,
    box_signed_distance,
    make_reach,
    panda_cost,
    panda_ranges,
    storm_remaining_times,
)
from amppi.outer_loop import make_controller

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
    assert float(reach.clearance(start, TRUE_THETA).min()) > OURS.collision_margin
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


START = np.asarray(CONFIG.start_qpos)
MIRRORED = START * np.array([-1, 1, -1, 1, -1, 1, 1])  # the start mirrored through the box


def state_at_clearance(reach, clearance_wanted, start=START, mirrored=MIRRORED, high=0.5):
    """On the joint-space line from ``start`` to ``mirrored`` (by default through the box),
    a configuration at rest whose closest sphere is ``clearance_wanted`` from the true box,
    between ``alpha = 0`` and ``high`` along the line."""
    clearance = jax.jit(reach.clearance)

    def gap(alpha):
        qpos = jnp.asarray(start + alpha * (mirrored - start), jnp.float32)
        return float(clearance(PandaState(qpos, jnp.zeros(7)), TRUE_THETA).min())

    low = 0.0
    assert gap(low) > clearance_wanted > gap(high)
    for _ in range(40):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if gap(mid) > clearance_wanted else (low, mid)
    return PandaState(jnp.asarray(start + low * (mirrored - start), jnp.float32), jnp.zeros(7))


@pytest.fixture(scope="module")
def grazing_state(reach):
    """The configuration whose closest sphere is 2 mm beyond the collision margin."""
    return state_at_clearance(reach, OURS.collision_margin + 0.002)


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


def test_config_validation():
    with pytest.raises(ValueError, match="start_qpos needs 7 angles"):
        PandaReachConfig(start_qpos=(0.0,) * 6)
    with pytest.raises(ValueError, match="max_joint_accel must be > 0"):
        PandaReachConfig(max_joint_accel=0.0)
    with pytest.raises(ValueError, match="outside the joint ranges"):
        make_reach(PandaReachConfig(start_qpos=(0.0,) * 7))


@pytest.fixture(scope="module")
def storm_reach():
    return make_reach(PandaReachConfig(cost=STORM))


def test_default_cost_is_ours_and_matches_its_formula(reach):
    """The default reward is the documented "ours" cost, term by term, on random states."""
    assert CONFIG.cost is OURS
    rng = np.random.default_rng(0)
    chain = reach.chain
    qpos = rng.uniform(chain.lower - 0.02, chain.upper + 0.02, (6, 7))
    qpos[:3] = np.asarray(state_at_clearance(reach, 0.004).qpos)  # touching the margin
    qvel, action = rng.uniform(-1, 1, (6, 7)), rng.normal(0.0, 3.0, (6, 7))
    thetas = np.asarray(TRUE_THETA) * rng.uniform(0.8, 1.2, (6, 3))
    thetas[:3] = TRUE_THETA
    batch = (PandaState(jnp.asarray(qpos, jnp.float32), jnp.asarray(qvel, jnp.float32)),)
    batch += (jnp.asarray(action, jnp.float32), jnp.asarray(thetas, jnp.float32))
    rewards = np.asarray(jax.jit(jax.vmap(make("panda_reach").env.reward))(*batch))
    ee = np.asarray(jax.jit(jax.vmap(reach.end_effector))(batch[0]))
    gaps = np.asarray(jax.jit(jax.vmap(reach.clearance))(batch[0], batch[2]))
    margin = OURS.joint_limit_margin
    beyond = np.maximum(chain.lower + margin - qpos, 0) + np.maximum(qpos - chain.upper + margin, 0)
    u = np.clip(action, -CONFIG.max_joint_accel, CONFIG.max_joint_accel)
    expected = -(
        100.0 * np.linalg.norm(ee - np.asarray(CONFIG.target), axis=-1)
        + 100.0 * np.maximum(0.01 - gaps, 0).sum(-1) / 0.01
        + 1000.0 * beyond.sum(-1)
        + 1.0 * (qvel**2).sum(-1)
        + 0.01 * (u**2).sum(-1)
    )
    assert np.all(np.maximum(0.01 - gaps, 0).sum(-1)[:3] > 0)  # the collision term is active
    np.testing.assert_allclose(rewards, expected, rtol=1e-5, atol=1e-3)


def test_storm_collision_starts_at_its_threshold(storm_reach):
    """A link 3 cm from the box costs 5000 (0.06 - gap) / 0.25; one 7 cm off costs nothing."""
    near = state_at_clearance(storm_reach, 0.03)
    far = state_at_clearance(storm_reach, 0.07, start=np.zeros(7), mirrored=START, high=1.0)
    cost = jax.jit(storm_reach.cost_terms)
    action = jnp.zeros(7)
    assert float(cost(far, action, TRUE_THETA)["collision"]) == 0.0
    gaps = np.asarray(jax.jit(storm_reach.clearance)(near, TRUE_THETA))
    link = storm_reach.spheres.link
    per_link = [gaps[link == index].min() for index in range(1, 7)]  # links 2..7
    expected = 5000.0 * np.clip(0.06 - np.array(per_link), 0.0, 0.2).sum() / 0.25
    assert expected > 5000.0 * 0.02 / 0.25  # the nearest link alone: 3 cm inside the threshold
    np.testing.assert_allclose(
        float(cost(near, action, TRUE_THETA)["collision"]), expected, rtol=1e-4
    )
    # our own cost does not see either: its margin is 1 cm
    ours = jax.jit(make_reach().cost_terms)
    assert float(ours(near, action, TRUE_THETA)["collision"]) == 0.0


def test_storm_underestimated_box_hides_a_near_miss(storm_reach):
    """Near the true box, a smaller theta costs less: the mechanism that makes psi matter."""
    near = state_at_clearance(storm_reach, 0.02)

    @jax.jit
    def collision(thetas):
        cost = jax.vmap(storm_reach.cost_terms, in_axes=(None, None, 0))
        return cost(near, jnp.zeros(7), thetas)["collision"]

    costs = np.asarray(collision(TRUE_THETA * jnp.array([[1.1], [1.0], [0.95], [0.9], [0.6]])))
    assert np.all(np.diff(costs) < 0), costs  # each smaller box looks farther away
    assert costs[1] > 1000.0 and costs[-1] == 0.0, costs


def test_storm_bound_and_stop_terms(storm_reach):
    times = np.asarray(storm_remaining_times())
    assert times.shape == (30,) and np.isclose(times[0], 2.175) and np.isclose(times[-1], 0.2)
    start = storm_reach.env.reset(jax.random.key(0), TRUE_THETA)
    cost = jax.jit(storm_reach.cost_terms)
    still = cost(start, jnp.zeros(7), TRUE_THETA)
    assert float(still["bound"]) == 0.0 and float(still["stop"]) == 0.0
    slow = cost(start._replace(qvel=jnp.full(7, 0.08)), jnp.zeros(7), TRUE_THETA)
    assert float(slow["stop"]) == 0.0  # stoppable within the last rollout step's 0.2 s
    # every joint at the speed limit 1 rad/s, 0.1 beyond the 10 % band; 4 rad/s^2 commands too
    fast = cost(start._replace(qvel=jnp.ones(7)), jnp.full(7, 9.0), TRUE_THETA)
    np.testing.assert_allclose(
        float(fast["bound"]), 100.0 * np.sqrt(7 * 0.1**2 + 7 * 0.4**2), rtol=1e-5
    )
    stop = 100.0 * 7 * np.mean(np.maximum(1.0 - 0.5 * times, 0.0) ** 2)
    np.testing.assert_allclose(float(fast["stop"]), stop, rtol=1e-5)
    reward = float(jax.jit(storm_reach.env.reward)(start, jnp.zeros(7), TRUE_THETA))
    np.testing.assert_allclose(reward, -sum(float(v) for v in still.values()), rtol=1e-6)


def test_cost_option_through_make():
    task = make("panda_reach", cost="storm", num_episodes=2)
    assert task.num_episodes == 2
    start = task.env.reset(jax.random.key(0), TRUE_THETA)
    storm = float(task.env.reward(start, jnp.zeros(7), TRUE_THETA))
    ours = float(make("panda_reach").env.reward(start, jnp.zeros(7), TRUE_THETA))
    assert storm < ours - 100.0  # the start is 4 cm from the box: inside STORM's threshold
    assert panda_cost("ours") is OURS and panda_cost(STORM) is STORM
    with pytest.raises(ValueError, match="unknown Panda cost 'stom'; valid names: ours, storm"):
        make("panda_reach", cost="stom")
    with pytest.raises(ValueError, match="PandaReachConfig.cost must be"):
        PandaReachConfig(cost="storm")
    with pytest.raises(ValueError, match="StormCost.collision_threshold must be > 0"):
        StormCost(collision_threshold=0.0)
    with pytest.raises(ValueError, match="OursCost.collision_margin must be > 0"):
        OursCost(collision_margin=0.0)
    with pytest.raises(ValueError, match="not links of the chain"):
        make_reach(PandaReachConfig(cost=StormCost(collision_links=("panda_hand",))))


def test_ranges_default_is_the_papers_table_1():
    """Without ``ranges=`` the space is Table 1's: every mean over [true, true + 0.02]."""
    space = make("panda_reach").space
    assert space.names == (
        "temperature",
        *(f"box_{a}_mean" for a in "xyz"),
        *(f"box_{a}_std" for a in "xyz"),
    )
    bounds = [(d.low, d.high) for d in space.dims]
    assert bounds == [
        (0.01, 2.0),
        (0.3, 0.32),
        (0.1, 0.12),
        (0.6, 0.62),
        (0.001, 0.05),
        (0.001, 0.01),
        (0.001, 0.03),
    ]
    assert make("panda_reach", ranges="paper").space == space
    assert RANGES["paper"] == BoxRanges(mean=space_means(space), std=space_stds(space))


def space_means(space):
    return tuple((d.low, d.high) for d in space.dims[1:4])


def space_stds(space):
    return tuple((d.low, d.high) for d in space.dims[4:7])


def test_wide_ranges_span_half_to_twice_each_true_dimension():
    """``ranges="wide"``: means over [0.5, 2] x true, the true box interior; stds Table 1's."""
    wide, paper = make("panda_reach", ranges="wide").space, make("panda_reach").space
    true = np.asarray(TRUE_BOX)
    np.testing.assert_allclose(np.asarray(space_means(wide)), np.stack([0.5 * true, 2 * true], 1))
    assert space_stds(wide) == space_stds(paper)
    assert wide.dims[0] == paper.dims[0]  # the temperature's range is untouched
    low, high = np.asarray(space_means(wide)).T
    assert np.all(low < true) and np.all(true < high)
    task = make("panda_reach", ranges="wide", num_episodes=2)
    _, psi = task.decode(jnp.full(task.space.ndim, 1 / 3))  # a third of the way up
    np.testing.assert_allclose(psi.mean, true, rtol=1e-6)
    assert task.num_episodes == 2 and task.true_theta == TRUE_BOX


def test_wide_height_range_ends_collide_and_detour(reach):
    """The geometry behind the wide z range: the straight start-target line clears a box
    of the range's smallest height but hits the true one; the largest's top is 0.3 m
    above the target."""
    start_ee = np.asarray(reach.end_effector(reach.env.reset(jax.random.key(0), TRUE_THETA)))
    line = start_ee + np.linspace(0, 1, 201)[:, None] * (np.asarray(CONFIG.target) - start_ee)
    centre = jnp.asarray(CONFIG.box_centre)
    (_, _, (z_low, z_high)) = RANGES["wide"].mean

    def line_clearance(size):
        return float(box_signed_distance(jnp.asarray(line.T), centre, jnp.asarray(size)).min())

    assert line_clearance(TRUE_THETA) < 0.0
    assert line_clearance([0.3, 0.1, z_low]) > 0.0
    assert CONFIG.box_centre[2] + z_high / 2 - CONFIG.target[2] == pytest.approx(0.3)


def test_unknown_ranges_name_raises_listing_the_valid_names():
    with pytest.raises(ValueError, match=r"unknown Panda ranges 'wdie'.*paper, wide"):
        make("panda_reach", ranges="wdie")
    with pytest.raises(ValueError, match="valid names"):
        panda_ranges(3)
    custom = BoxRanges(mean=((0.2, 0.4),) * 3, std=((0.001, 0.01),) * 3)
    assert space_means(make("panda_reach", ranges=custom).space) == custom.mean
