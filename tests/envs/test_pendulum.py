import jax
import jax.numpy as jnp
import numpy as np
import pytest

from amppi.control import MPPIConfig, MPPIParams, mppi
from amppi.distributions import GammaParams
from amppi.envs import make, pendulum


def gym_pendulum_step(state, u, length):
    """A NumPy transcription of gymnasium 1.x PendulumEnv.step (g=10, m=1, dt=0.05)."""
    th, thdot = state
    g, m, dt = 10.0, 1.0, 0.05
    u = np.clip(u, -2.0, 2.0)[0]
    costs = (((th + np.pi) % (2 * np.pi)) - np.pi) ** 2 + 0.1 * thdot**2 + 0.001 * u**2
    newthdot = thdot + (3 * g / (2 * length) * np.sin(th) + 3.0 / (m * length**2) * u) * dt
    newthdot = np.clip(newthdot, -8.0, 8.0)
    return np.array([th + newthdot * dt, newthdot]), -costs


def test_gym_parity_on_random_states_and_actions():
    rng = np.random.default_rng(0)
    with jax.enable_x64(True):
        step = jax.jit(pendulum.step)
        reward = jax.jit(pendulum.reward)
        for _ in range(200):
            state = rng.uniform([-3 * np.pi, -8.0], [3 * np.pi, 8.0])
            u = rng.uniform(-3.0, 3.0, size=1)
            length = rng.uniform(0.5, 1.6)
            ref_state, ref_reward = gym_pendulum_step(state, u, length)
            theta = jnp.array([length])
            np.testing.assert_allclose(
                step(jnp.array(state), jnp.array(u), theta), ref_state, atol=1e-6
            )
            np.testing.assert_allclose(
                reward(jnp.array(state), jnp.array(u), theta), ref_reward, atol=1e-6
            )


def test_remainder_two_pi_is_jnp_remainder_bit_for_bit():
    """The fmod-free float32 remainder gives the same bits as ``value % (2 pi)``.

    Uniform samples within the exact range (|value| < 4096 * 2 pi) and near zero, every
    float32 multiple of 2 pi there with its three neighbours on each side (where the
    quotient's division rounds across an integer), signed zeros, infinities and NaN,
    and samples beyond the range up to 1e6.
    """
    two_pi = np.float32(2 * np.pi)
    rng = np.random.default_rng(0)
    turns = np.arange(-4095, 4096, dtype=np.float64)
    multiples = (turns * np.float64(two_pi)).astype(np.float32).view(np.int32)
    values = np.concatenate(
        [
            rng.uniform(-4096 * two_pi, 4096 * two_pi, 200_000).astype(np.float32),
            rng.uniform(-1e-3, 1e-3, 10_000).astype(np.float32),
            rng.uniform(4096 * two_pi, 1e6, 20_000) * rng.choice([-1, 1], 20_000),
            *[(multiples + d).view(np.float32) for d in range(-3, 4)],
            np.array([0.0, -0.0, np.pi, -np.pi, two_pi, -two_pi, np.inf, -np.inf, np.nan]),
        ]
    ).astype(np.float32)
    fast = np.asarray(jax.jit(pendulum.remainder_two_pi)(values))
    reference = np.asarray(jax.jit(lambda v: v % (2 * jnp.pi))(values))
    assert fast.dtype == reference.dtype == np.float32
    nan = np.isnan(reference)
    np.testing.assert_array_equal(np.isnan(fast), nan)  # NaN's sign bit may differ
    np.testing.assert_array_equal(fast[~nan].view(np.uint32), reference[~nan].view(np.uint32))


def test_angle_normalize_wraps_into_minus_pi_to_pi():
    angles = jnp.array([0.0, np.pi, -np.pi, 3 * np.pi + 0.5, -7.0, 100.0], jnp.float32)
    wrapped = np.asarray(pendulum.angle_normalize(angles))
    assert np.all((wrapped >= -np.pi) & (wrapped < np.pi))
    np.testing.assert_allclose(np.cos(wrapped), np.cos(np.asarray(angles)), atol=1e-5)


@pytest.fixture(scope="module")
def swing_up():
    """Mean cumulative reward over 5 seeds from hanging down: K=1000, T=15, 200 steps."""
    env = make("pendulum").env
    config = MPPIConfig(num_samples=1000, horizon=15, action_low=(-2.0,), action_high=(2.0,))
    ctrl = mppi(env.step, lambda s, a, th: -env.reward(s, a, th), config)
    theta = jnp.array([1.0])
    psi = GammaParams(jnp.array([1.0]), jnp.array([1e-3]))

    @jax.jit
    def episodes(keys, noise_std):
        params = MPPIParams(jnp.asarray(1.0), noise_std)

        def episode(key):
            def body(carry, k):
                state, cstate = carry
                action, cstate, _ = ctrl.step(k, cstate, state, params, psi)
                return (env.step(state, action, theta), cstate), env.reward(state, action, theta)

            init = (jnp.array([jnp.pi, 0.0]), ctrl.init(key))
            _, rewards = jax.lax.scan(body, init, jax.random.split(key, 200))
            return rewards.sum()

        return jax.vmap(episode)(keys)

    keys = jax.random.split(jax.random.key(0), 5)
    return lambda noise_std: float(episodes(keys, jnp.asarray(noise_std)).mean())


def test_swing_up_sigma_1(swing_up):
    assert swing_up(1.0) > -520.0


def test_swing_up_sigma_3(swing_up):
    assert swing_up(3.0) > -400.0
