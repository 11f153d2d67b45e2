"""C MuJoCo behind the Env (impl="c"): exact parity with mj_step, per-world theta, batching."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from amppi.envs import c_mujoco, fetch_reach, half_cheetah, make
from amppi.outer_loop import EvalConfig, make_evaluate

STEPS = 12


def cheetah_reference(scale, physics, actions):
    """``(nstate,)`` gymnasium's cheetah stepped by ``mj_step`` at mass scale ``scale``."""
    model = half_cheetah.load_model()
    data = mujoco.MjData(model)
    model.body_mass[:] *= scale
    model.body_inertia[:] *= scale
    mujoco.mj_setConst(model, data)
    mujoco.mj_setState(model, data, np.asarray(physics, np.float64), c_mujoco.FULL_PHYSICS)
    for action in actions:
        data.ctrl[:] = np.clip(action, -1.0, 1.0)
        mujoco.mj_step(model, data, nstep=half_cheetah.SUBSTEPS)
    return c_mujoco.state_vector(model, data)


def fetch_reference(scale, actions):
    """``(nstate,)``, ``(3,)``: gymnasium-robotics' FetchReach step on ``mj_step``."""
    model = fetch_reach.load_model()
    data = fetch_reach.initial_data(model)
    model.dof_damping[:] *= scale
    gripper, grip = model.body("robot0:gripper_link").id, model.site("robot0:grip").id
    fingers = [model.joint(name).qposadr[0] for name in fetch_reach.FINGERS]
    for action in actions:
        data.mocap_pos[0] = data.xpos[gripper] + 0.05 * np.clip(action, -1.0, 1.0)
        data.mocap_quat[0] = data.xquat[gripper] + np.array(fetch_reach.GRIPPER_ROTATION)
        mujoco.mj_step(model, data, nstep=fetch_reach.SUBSTEPS)
        data.qpos[fingers] = 0.0
        mujoco.mj_forward(model, data)
    return c_mujoco.state_vector(model, data), data.site_xpos[grip].copy()


def batched_trajectory(env, starts, actions, thetas):
    """``vmap`` over worlds of a ``scan`` over ``(STEPS, A)`` actions: the final states."""

    def one(start, theta):
        def body(state, action):
            return env.step(state, action, theta), None

        return jax.lax.scan(body, start, actions)[0]

    return jax.jit(jax.vmap(one))(starts, thetas)


def test_cheetah_matches_mj_step_per_world_theta():
    """Three worlds at mass scales 0.5 / 1 / 2, one batched host call per step, in float64:
    each equals its own mj_step trajectory up to the solver's warm start (which the state
    does not carry; 1e-9 allowed, measured 3e-12 after 30 steps)."""
    with jax.enable_x64(True):
        env = half_cheetah.make_env(impl="c", threads=2)
        thetas = jnp.array([[0.5], [1.0], [2.0]])
        starts = jax.vmap(env.reset)(jax.random.split(jax.random.key(0), 3), thetas)
        actions = jax.random.uniform(jax.random.key(1), (STEPS, 6), minval=-1.2, maxval=1.2)
        final = batched_trajectory(env, starts, actions, thetas)
        for world, scale in enumerate(thetas[:, 0]):
            ref = cheetah_reference(float(scale), starts.physics[world], np.asarray(actions))
            np.testing.assert_allclose(final.physics[world], ref, atol=1e-9)
        # the scales move the state far more than the tolerance
        assert np.abs(final.physics[0] - final.physics[2]).max() > 0.1


def test_fetch_matches_mj_step_with_its_mocap_and_fingers():
    """Damping scales 1 / 20, float64: the physics and the grip site the reward reads equal
    gymnasium-robotics' step on mj_step (mocap from the hand, fingers pinned)."""
    with jax.enable_x64(True):
        env = fetch_reach.make_env(impl="c", threads=2)
        thetas = jnp.array([[1.0], [20.0]])
        starts = jax.vmap(env.reset)(jax.random.split(jax.random.key(0), 2), thetas)
        actions = jax.random.uniform(jax.random.key(2), (STEPS, 3), minval=-1.2, maxval=1.2)
        final = batched_trajectory(env, starts, actions, thetas)
        for world, scale in enumerate(thetas[:, 0]):
            physics, grip = fetch_reference(float(scale), np.asarray(actions))
            np.testing.assert_allclose(final.physics[world], physics, atol=1e-9)
            np.testing.assert_allclose(final.readout[world, 7:], grip, atol=1e-12)
        assert np.abs(final.readout[0, 7:] - final.readout[1, 7:]).max() > 1e-3
        reward = jax.vmap(env.reward, in_axes=(0, None, 0))(final, actions[0], thetas)
        assert reward.shape == (2,) and np.all(reward < 0)


def test_a_world_does_not_depend_on_its_batch():
    """A world stepped alone, beside others, or in pool-sized chunks gives the same state:
    C MuJoCo steps each world on its own (the rows of a cell do not depend on the batch)."""
    model = half_cheetah.load_model()
    nominal = model.body_mass.copy()

    def set_theta(copy, theta):
        copy.body_mass[:] = nominal * theta[0]

    data = mujoco.MjData(model)
    start = np.tile(c_mujoco.state_vector(model, data), (5, 1))
    controls = np.random.default_rng(0).uniform(-1, 1, (5, model.nu))
    thetas = np.linspace(0.5, 2.0, 5)[:, None]
    whole = c_mujoco.HostRollout(model, 5, mujoco.mjtState.mjSTATE_CTRL, set_theta, threads=2)
    chunked = c_mujoco.HostRollout(
        model, 5, mujoco.mjtState.mjSTATE_CTRL, set_theta, threads=1, max_pool_bytes=1
    )
    assert chunked.max_pool == 1
    together, readout = whole.step(start, controls, thetas)
    assert readout.shape == (5, 0)
    np.testing.assert_array_equal(chunked.step(start, controls, thetas)[0], together)
    alone = whole.step(start[3:4], controls[3:4], thetas[3:4])[0]
    np.testing.assert_array_equal(alone[0], together[3])
    # theta reached each world: the stepped states differ
    assert len({row.tobytes() for row in together}) == 5


def test_bad_sizes_are_refused():
    model = half_cheetah.load_model()
    with pytest.raises(ValueError, match="threads must be an int >= 1"):
        c_mujoco.HostRollout(model, 5, mujoco.mjtState.mjSTATE_CTRL, lambda m, t: None, threads=0)
    with pytest.raises(ValueError, match="impl must be one of jax, warp, c"):
        half_cheetah.make_env(impl="cuda")


def closed_loop_returns(system, impl, sizes, x):
    """``(n_e,)`` MPPI's episode returns on ``system`` under ``impl`` at unit-cube point ``x``."""
    task = make(system, impl=impl)
    params, psi = task.decode(jnp.asarray(x, jnp.float32))
    _, metrics = jax.jit(make_evaluate(task, sizes))(jax.random.key(3), params, psi)
    return np.asarray(metrics.returns)


def test_mppi_runs_on_c_mujoco_under_jit_vmap_and_scan():
    """Algorithm 3's objective on the C cheetah: episodes vmapped, steps and the horizon
    scanned, K rollouts vmapped, each its own theta: finite returns that depend on phi."""
    sizes = EvalConfig(num_samples=4, horizon=3, num_episodes=2, episode_length=4)
    low = closed_loop_returns("half_cheetah", "c", sizes, [0.1, 0.1, 0.5, 0.5])
    high = closed_loop_returns("half_cheetah", "c", sizes, [0.9, 0.9, 0.5, 0.5])
    assert low.shape == (2,) and np.all(np.isfinite(low)) and np.all(np.isfinite(high))
    assert not np.allclose(low, high)


@pytest.mark.slow  # MJX-JAX's closed loop: about a minute of CPU compile and run
def test_cheetah_closed_loop_return_matches_mjx_jax():
    """Table 1's K = 10 and T = 15, 10 episodes of 20 steps, the same keys: the mean return
    under C MuJoCo equals MJX-JAX's within the paired episodes' noise (3 standard errors)."""
    sizes = EvalConfig(num_episodes=10, episode_length=20)
    x = [0.1, 0.13, 0.45, 0.5]  # phi = (0.11, 0.30), psi = (1.01, 0.05)
    c = closed_loop_returns("half_cheetah", "c", sizes, x)
    mjx = closed_loop_returns("half_cheetah", "jax", sizes, x)
    difference = c - mjx
    error = difference.std(ddof=1) / np.sqrt(len(difference))
    print(f"C {c.mean():.3f} MJX-JAX {mjx.mean():.3f} (episode std {mjx.std(ddof=1):.2f})")
    assert abs(difference.mean()) < 3 * error + 1e-3


def test_a_diverging_world_is_nan_not_reset():
    """C MuJoCo resets a world whose physics blows up; the host makes it NaN instead (as
    MJX), so MPPI gives it zero weight; the other worlds of the batch are untouched."""
    env = half_cheetah.make_env(impl="c", threads=1)
    state = env.reset(jax.random.key(0), jnp.array([1.0]))
    thetas = jnp.array([[1.0], [1e-30], [jnp.nan]])
    step = jax.jit(jax.vmap(env.step, in_axes=(None, None, 0)))
    stepped = step(state, jnp.ones(6), thetas)
    finite = np.isfinite(np.asarray(stepped.physics)).all(axis=1)
    assert finite.tolist() == [True, False, False]
    again = step(jax.tree.map(lambda x: x[1], stepped), jnp.ones(6), thetas)
    assert not np.isfinite(np.asarray(again.physics)).any()  # NaN in, NaN out


def test_the_physics_a_system_runs_on_is_named_for_records():
    from amppi import envs

    assert envs.physics("half_cheetah") == ("c" if jax.default_backend() == "cpu" else "jax")
    assert envs.physics("fetch_reach", "jax") == "jax"
    assert envs.physics("pendulum") is None
    with pytest.raises(ValueError, match="has one physics"):
        envs.physics("pendulum", "c")
    with pytest.raises(ValueError, match="impl must be one of"):
        envs.physics("fetch_reach", "mjx")
