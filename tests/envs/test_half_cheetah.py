"""Half-Cheetah in MJX: parity with C MuJoCo, the mass scale, and MPPI running forward."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from amppi.control import MPPIParams
from amppi.distributions import GammaParams
from amppi.envs import half_cheetah, make, mjx_common
from amppi.outer_loop import make_controller
from tests.envs.rollouts import batched_rollouts

PARITY_STEPS = 50
EPISODE = 40
BATCH = 3


def c_trajectory(mass_scale, qpos, qvel, actions, solver=half_cheetah.SOLVER):
    """gymnasium HalfCheetah-v5 stepping in C MuJoCo with masses/inertias scaled, mj_setConst.

    ``solver`` sets the same ``opt`` fields on the C model as the MJX side uses.
    """
    model = half_cheetah.load_model(solver)
    model.body_mass[:] *= mass_scale
    model.body_inertia[:] *= mass_scale
    data = mujoco.MjData(model)
    mujoco.mj_setConst(model, data)
    data.qpos[:], data.qvel[:] = qpos, qvel
    mujoco.mj_forward(model, data)
    qposs, qvels = [], []
    for action in actions:
        qvels.append(data.qvel.copy())
        data.ctrl[:] = action  # MuJoCo clamps to ctrlrange [-1, 1]
        mujoco.mj_step(model, data, nstep=half_cheetah.SUBSTEPS)
        qposs.append(data.qpos.copy())
    return np.array(qposs), np.array(qvels)


def rollout(env, state, actions, theta):
    """``(N, nq)`` positions after each step and ``(N,)`` rewards of an action sequence."""

    def body(s, a):
        after = env.step(s, a, theta)
        return after, (after.qpos, env.reward(s, a, theta))

    return jax.lax.scan(body, state, actions)[1]


@pytest.mark.parametrize(
    "solver", [half_cheetah.SOLVER, pytest.param("default", marks=pytest.mark.slow)]
)
def test_matches_c_mujoco_for_50_steps_at_two_mass_scales(solver):
    """MJX against C MuJoCo, both under the same solver options (the chosen or the XML's)."""
    rng = np.random.default_rng(0)
    model = half_cheetah.load_model(solver)
    qpos = model.qpos0 + rng.uniform(-0.1, 0.1, model.nq)
    qvel = 0.1 * rng.standard_normal(model.nv)
    actions = rng.uniform(-1.2, 1.2, (PARITY_STEPS, 6))  # beyond the bounds: clipping
    scales = (1.0, 2.0)
    with jax.enable_x64(True):
        env = half_cheetah.make_env(solver=solver, impl="jax")
        data = mujoco.MjData(model)
        data.qpos[:], data.qvel[:] = qpos, qvel
        mujoco.mj_forward(model, data)
        start = mjx_common.put_data(model, data)
        run = jax.jit(jax.vmap(lambda th: rollout(env, start, jnp.asarray(actions), th)))
        qposs, rewards = jax.device_get(run(jnp.array(scales)[:, None]))
    for i, scale in enumerate(scales):
        ref_qpos, ref_qvel = c_trajectory(scale, qpos, qvel, actions, solver)
        np.testing.assert_allclose(qposs[i], ref_qpos, atol=1e-6)
        ref_reward = ref_qvel[:, 0] - 0.1 * np.sum(np.clip(actions, -1, 1) ** 2, axis=1)
        np.testing.assert_allclose(rewards[i], ref_reward, atol=1e-6)


def test_model_without_the_deprecated_settotalmass_equals_the_xmls():
    """load_model replaces <compiler settotalmass="14"> by mj_setTotalmass + mj_setConst."""
    model = half_cheetah.load_model()
    path = mjx_common.installed_file(*half_cheetah._XML)
    reference = mujoco.MjModel.from_xml_path(str(path))  # prints MuJoCo's deprecation
    np.testing.assert_allclose(model.body_mass.sum(), 14.0, rtol=1e-12)
    for field in ("body_mass", "body_inertia", "body_subtreemass", "body_invweight0"):
        np.testing.assert_allclose(getattr(model, field), getattr(reference, field), rtol=1e-12)
    np.testing.assert_allclose(model.dof_invweight0, reference.dof_invweight0, rtol=1e-12)
    np.testing.assert_allclose(model.actuator_acc0, reference.actuator_acc0, rtol=1e-12)


def test_mass_scale_recomputes_invweights_like_mj_setconst():
    model = half_cheetah.load_model()
    with jax.enable_x64(True):
        nominal = mjx_common.put_model(model)
        basis = mjx_common.mass_basis(model)
        scaled = jax.jit(jax.vmap(lambda k: mjx_common.scale_mass(nominal, basis, k)))
        batch = scaled(jnp.array([0.2, 1.0, 2.0]))
    for i, scale in enumerate((0.2, 1.0, 2.0)):
        ref = half_cheetah.load_model()
        ref.body_mass[:] *= scale
        ref.body_inertia[:] *= scale
        mujoco.mj_setConst(ref, mujoco.MjData(ref))
        for field in ("body_mass", "body_inertia", "body_subtreemass", "body_invweight0"):
            np.testing.assert_allclose(getattr(batch, field)[i], getattr(ref, field), rtol=1e-10)
        np.testing.assert_allclose(batch.dof_invweight0[i], ref.dof_invweight0, rtol=1e-10)


@pytest.fixture(scope="module")
def env():
    return make("half_cheetah", impl="jax").env


@pytest.fixture(scope="module")
def rollouts(env):
    """Jitted ``(B, N, A)`` action sequences x ``(B, 1)`` thetas -> ``(B, N, 6)`` leg angles."""
    return batched_rollouts(env, lambda before, _: before.qpos[3:])


@pytest.fixture(scope="module")
def reset(env):
    return jax.jit(env.reset)


@pytest.fixture(scope="module")
def start(reset):
    return reset(jax.random.key(0), jnp.array([1.0]))


def test_reset_follows_gymnasium_noise(reset, start):
    model = half_cheetah.load_model()
    states = [start, reset(jax.random.key(1), jnp.array([1.0]))]
    for state in states:
        assert np.all(np.abs(np.asarray(state.qpos) - model.qpos0) <= 0.1)
        assert 0.0 < np.std(np.asarray(state.qvel)) < 0.3
    assert not np.allclose(states[0].qpos, states[1].qpos)


def test_heavier_cheetah_responds_less_to_the_same_push_without_recompiling(rollouts, start):
    scales = jnp.array([[0.5], [1.0], [2.0]])
    push = jnp.zeros((BATCH, 2, 6)).at[:, 0].set(1.0)
    pushed = rollouts(start, push, scales)
    coasting = rollouts(start, jnp.zeros_like(push), scales)
    # leg angles one control step after the push, relative to no push
    response = np.linalg.norm(np.asarray(pushed[:, 1] - coasting[:, 1]), axis=-1)
    assert response[0] > response[1] > response[2] > 0
    assert rollouts._cache_size() == 1


def gym_speed(model, data, actions):
    """gymnasium v5's forward speed (x_after - x_before) / dt of each step, C MuJoCo, in place."""
    speeds = []
    for action in actions:
        before = data.qpos[0]
        data.ctrl[:] = action
        mujoco.mj_step(model, data, nstep=half_cheetah.SUBSTEPS)
        speeds.append((data.qpos[0] - before) / (half_cheetah.SUBSTEPS * model.opt.timestep))
    return np.array(speeds)


def c_data(model, state):
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = np.asarray(state.qpos), np.asarray(state.qvel)
    mujoco.mj_forward(model, data)
    return data


@pytest.mark.slow  # minutes of MJX or Ray start-up on 2 cores: pytest -m slow
def test_mppi_with_the_true_mass_drives_gym_physics_forward(start):
    """MPPI plans with the MJX model; the system is gymnasium's physics in C MuJoCo."""
    task = make("half_cheetah", impl="jax")
    ctrl = make_controller(task)
    step = jax.jit(ctrl.step)
    params = MPPIParams(jnp.asarray(0.1), jnp.asarray(0.5))
    psi = GammaParams(jnp.array([1.0]), jnp.array([0.01]))
    model = half_cheetah.load_model()
    data = c_data(model, start)
    key = jax.random.key(2)
    cstate = ctrl.init(key)
    speeds = []
    for t in range(EPISODE):
        state = mjx_common.put_data(model, data)
        action, cstate, _ = step(jax.random.fold_in(key, t), cstate, state, params, psi)
        speeds.extend(gym_speed(model, data, np.asarray(action)[None]))
    rng = np.random.default_rng(0)
    random_speed = np.mean(
        [gym_speed(model, c_data(model, start), rng.uniform(-1, 1, (EPISODE, 6))) for _ in range(3)]
    )
    assert np.mean(speeds) > 0.8
    assert np.mean(speeds) > random_speed + 1.0
