"""The real-time controller: host arrays in and out, one compiled program, pure warm-up."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from amppi.control import MPPIConfig, MPPIParams, RealtimeCarry, mppi, realtime
from amppi.distributions import GammaParams

CONFIG = MPPIConfig(num_samples=8, horizon=3, action_low=(-1.0,), action_high=(1.0,))
PARAMS = MPPIParams(jnp.asarray(0.5), jnp.asarray(0.5))
PSI = GammaParams(jnp.array([1.0]), jnp.array([0.1]))


def _controller(cost=lambda s, a, th: jnp.sum((s - 1.0) ** 2)):
    return mppi(lambda s, a, th: s + a * th[0], cost, CONFIG)


@pytest.fixture(scope="module")
def rt():
    return realtime(_controller(), np.zeros(1, np.float32), PARAMS, PSI)


def test_step_takes_and_returns_host_arrays_and_matches_the_controller_step(rt):
    ctrl = rt.controller
    carry = rt.init(jax.random.key(3), PARAMS, PSI)
    observation = np.array([0.25])  # float64 on the host: converted in the one transfer
    action, next_carry = rt.step(carry, observation)
    assert isinstance(action, np.ndarray) and action.shape == (1,)
    key, step_key = jax.random.split(carry.key)
    expected, plan, _ = jax.jit(ctrl.step)(step_key, carry.plan, jnp.array([0.25]), PARAMS, PSI)
    np.testing.assert_allclose(action, expected, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(next_carry.plan.nominal, plan.nominal, rtol=1e-5, atol=1e-6)
    assert jnp.array_equal(jax.random.key_data(next_carry.key), jax.random.key_data(key))
    assert isinstance(next_carry, RealtimeCarry) and not bool(next_carry.all_nonfinite)


def test_warmup_leaves_the_carry_the_real_loop_starts_from(rt):
    carry = rt.init(jax.random.key(0), PARAMS, PSI)
    cold, _ = rt.step(carry, np.zeros(1, np.float32))
    rt.warmup(carry, np.zeros(1, np.float32), calls=2)
    warm, _ = rt.step(carry, np.zeros(1, np.float32))
    np.testing.assert_array_equal(cold, warm)
    with pytest.raises(TypeError):  # the program is compiled for the example's shapes
        rt.step(carry, np.zeros(2, np.float32))


def test_retune_changes_phi_and_psi_in_the_same_program(rt):
    carry = rt.init(jax.random.key(0), PARAMS, PSI)
    tuned = rt.retune(carry, MPPIParams(2.0, 0.01), GammaParams(jnp.array([2.0]), PSI.std))
    assert float(tuned.params.temperature) == 2.0 and float(tuned.psi.mean[0]) == 2.0
    small, _ = rt.step(tuned, np.zeros(1, np.float32))
    assert abs(float(small[0])) < 0.05  # sigma 0.01 around the zero plan


def test_all_nonfinite_is_carried_on_the_device():
    rt = realtime(
        _controller(lambda s, a, th: jnp.nan * jnp.sum(s)), np.zeros(1, np.float32), PARAMS, PSI
    )
    action, carry = rt.step(rt.init(jax.random.key(0), PARAMS, PSI), np.zeros(1, np.float32))
    assert bool(carry.all_nonfinite)
    np.testing.assert_array_equal(action, [0.0])  # the initial zero plan is kept


def test_predraw_gives_the_same_actions_and_redraws_theta_on_retune(rt):
    ahead = rt  # predraw is the default
    inside = realtime(_controller(), np.zeros(1, np.float32), PARAMS, PSI, predraw=False)
    plain = inside.init(jax.random.key(5), PARAMS, PSI)
    drawn = ahead.init(jax.random.key(5), PARAMS, PSI)
    assert plain.draws is None and inside.compiled_draw is None
    _, step_key = jax.random.split(drawn.key)
    expected = jax.jit(ahead.controller.draw)(step_key, PSI)
    np.testing.assert_array_equal(drawn.draws.normals, expected.normals)
    np.testing.assert_array_equal(drawn.draws.thetas, expected.thetas)
    observation = np.array([0.25], np.float32)
    for t in range(4):
        if t == 2:  # a new psi: the already drawn thetas must follow it
            psi = GammaParams(jnp.array([3.0]), jnp.array([0.2]))
            plain, drawn = inside.retune(plain, PARAMS, psi), ahead.retune(drawn, PARAMS, psi)
            assert float(jnp.mean(drawn.draws.thetas)) > 2.0
        a_plain, plain = inside.step(plain, observation)
        a_drawn, drawn = ahead.step(drawn, observation)
        np.testing.assert_allclose(a_drawn, a_plain, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(drawn.plan.nominal, plain.plan.nominal, rtol=1e-6, atol=1e-7)
        observation = observation + a_plain
