import jax
import jax.numpy as jnp
import numpy as np
import pytest

from amppi.control import MPPIConfig, MPPIParams, mppi, mppi_weights, rollout_cost
from amppi.distributions import GammaParams
from amppi.envs import pendulum


def numpy_weights(costs, nominal, perturbed, temperature, noise_std):
    """Eq. (2) in float64: exp(-(C + (lambda / sigma^2) sum_t a*_t . v_t) / lambda), normalised."""
    score = costs + temperature / noise_std**2 * np.einsum("ta,kta->k", nominal, perturbed)
    score = score - score.min()
    w = np.exp(-score / temperature)
    return w / w.sum()


@pytest.mark.parametrize("temperature", [0.05, 1.0, 20.0])
def test_weights_match_numpy_reference(temperature):
    rng = np.random.default_rng(0)
    costs = rng.normal(10.0, 3.0, 64)
    nominal = rng.normal(size=(8, 2))
    perturbed = nominal + rng.normal(size=(64, 8, 2)) * 0.7
    got = mppi_weights(
        jnp.array(costs),
        jnp.array(nominal),
        jnp.array(perturbed),
        MPPIParams(jnp.asarray(temperature), jnp.asarray(0.7)),
    )
    np.testing.assert_allclose(
        got, numpy_weights(costs, nominal, perturbed, temperature, 0.7), rtol=1e-4, atol=1e-7
    )


def test_nonfinite_costs_get_zero_weight():
    costs = jnp.array([1.0, jnp.nan, 2.0, jnp.inf, -jnp.inf, 0.5])
    w = mppi_weights(
        costs,
        jnp.zeros((3, 1)),
        jnp.zeros((6, 3, 1)),
        MPPIParams(jnp.asarray(1.0), jnp.asarray(1.0)),
    )
    assert bool(jnp.all(jnp.isfinite(w)))
    np.testing.assert_allclose(w.sum(), 1.0, rtol=1e-6)
    np.testing.assert_array_equal(w[jnp.array([1, 3, 4])], 0.0)
    assert bool(jnp.all(w[jnp.array([0, 2, 5])] > 0))


def _toy_controller(cost_fn, num_samples=16):
    config = MPPIConfig(num_samples=num_samples, horizon=4, action_low=(-1.0,), action_high=(1.0,))
    return mppi(lambda s, a, th: s + a * th[0], cost_fn, config)


def test_all_nonfinite_keeps_plan_and_flags_it():
    ctrl = _toy_controller(lambda s, a, th: jnp.nan * jnp.sum(s))
    plan = jnp.array([[0.1], [0.2], [0.3], [0.4]])
    cstate = ctrl.init(jax.random.key(0))._replace(nominal=plan)
    params = MPPIParams(jnp.asarray(1.0), jnp.asarray(0.5))
    psi = GammaParams(jnp.array([1.0]), jnp.array([0.1]))
    action, new_state, info = jax.jit(ctrl.step)(
        jax.random.key(1), cstate, jnp.zeros(1), params, psi
    )
    assert bool(info.all_nonfinite) and int(info.num_nonfinite) == 16
    np.testing.assert_allclose(action, [0.1])
    np.testing.assert_allclose(new_state.nominal, [[0.2], [0.3], [0.4], [0.4]])


def test_step_moves_toward_lower_cost_within_bounds_and_samples_theta_per_rollout():
    seen = []

    def cost(s, a, th):
        seen.append(th.shape)
        return jnp.sum((s - 5.0) ** 2)

    ctrl = _toy_controller(cost, num_samples=256)
    params = MPPIParams(jnp.asarray(0.1), jnp.asarray(0.8))
    psi = GammaParams(jnp.array([1.0]), jnp.array([0.2]))
    step = jax.jit(ctrl.step)
    cstate = ctrl.init(jax.random.key(0))
    for i in range(5):
        action, cstate, info = step(jax.random.key(i), cstate, jnp.zeros(1), params, psi)
    # traced twice: once by the shape check, once under vmap (theta seen per rollout as (P,))
    assert seen == [(1,), (1,)]
    assert 0.5 < float(action[0]) <= 1.0
    assert bool(jnp.all(jnp.abs(cstate.nominal) <= 1.0))
    assert not bool(info.all_nonfinite)
    np.testing.assert_allclose(info.weights.sum(), 1.0, rtol=1e-5)


def _integrator(s, a, th):
    return s + a * th[0]


def _quadratic(s, a, th):
    return jnp.sum(s**2) + 0.01 * jnp.sum(a**2)


def test_rollout_cost_scores_the_states_after_each_step():
    """Eq. (1): c on s_{t+1} .. s_{t+T}, each with the action that led to it, plus q(s_{t+T})."""
    theta = jnp.array([1.0])

    def cost(actions, terminal=None):
        actions = jnp.asarray(actions)[:, None]
        return float(rollout_cost(_integrator, _quadratic, jnp.zeros(1), actions, theta, terminal))

    # states after each step 1, 2, 2: (1 + .01) + (4 + .01) + 4; the states before (0, 1, 2)
    # would give 5.02
    np.testing.assert_allclose(cost([1.0, 1.0, 0.0]), 9.02, rtol=1e-6)
    # the last action moves s_{t+T}: 1 + its penalty 0.01, not the penalty alone
    np.testing.assert_allclose(cost([0.0, 0.0, 1.0]) - cost([0.0, 0.0, 0.0]), 1.01, rtol=1e-6)
    np.testing.assert_allclose(
        cost([0.0, 0.0, 1.0], lambda s, th: 10.0 * th[0] * jnp.sum(s**2)), 11.01, rtol=1e-6
    )
    assert not np.isfinite(cost([0.0, 0.0, 1.0], lambda s, th: jnp.where(s[0] > 0, jnp.nan, 0.0)))


def test_last_planned_action_changes_the_pendulum_cost_through_the_dynamics():
    state, theta = jnp.array([jnp.pi - 0.3, 0.0]), jnp.array([1.0])
    zeros = jnp.zeros((5, 1))
    push = zeros.at[-1].set(2.0)

    def cost(actions):
        return rollout_cost(
            pendulum.step, lambda s, a, th: -pendulum.reward(s, a, th), state, actions, theta
        )

    penalty = 0.001 * 2.0**2
    assert abs(float(cost(push) - cost(zeros)) - penalty) > 1e-2


def test_horizon_one_plans_for_the_state_its_action_reaches():
    """With T = 1 the only planned action is the last: scored by its penalty alone, MPPI
    would have nothing to aim at."""
    config = MPPIConfig(num_samples=256, horizon=1, action_low=(-2.0,), action_high=(2.0,))
    ctrl = mppi(
        _integrator, lambda s, a, th: jnp.sum((s - 1.0) ** 2) + 0.01 * jnp.sum(a**2), config
    )
    params = MPPIParams(jnp.asarray(0.1), jnp.asarray(0.8))
    psi = GammaParams(jnp.array([1.0]), jnp.array([1e-3]))
    step = jax.jit(ctrl.step)
    cstate = ctrl.init(jax.random.key(0))
    for i in range(5):
        action, cstate, _ = step(jax.random.key(i), cstate, jnp.zeros(1), params, psi)
    assert 0.6 < float(action[0]) < 1.2


def test_terminal_cost_changes_the_chosen_action_and_sees_theta():
    """q penalises ending below theta (about 1): the plan then climbs; without q it stays put."""
    seen = []

    def below_theta(s, th):
        seen.append(th.shape)
        return 10.0 * jnp.sum(jnp.maximum(th[0] - s, 0.0) ** 2)

    config = MPPIConfig(num_samples=256, horizon=3, action_low=(-1.0,), action_high=(1.0,))
    params = MPPIParams(jnp.asarray(0.1), jnp.asarray(0.5))
    psi = GammaParams(jnp.array([1.0]), jnp.array([0.01]))
    penalty = lambda s, a, th: 0.01 * jnp.sum(a**2)  # noqa: E731

    def first_action(terminal_cost):
        ctrl = mppi(_integrator, penalty, config, terminal_cost=terminal_cost)
        step = jax.jit(ctrl.step)
        cstate = ctrl.init(jax.random.key(0))
        for i in range(5):
            action, cstate, _ = step(jax.random.key(i), cstate, jnp.zeros(1), params, psi)
        return float(action[0])

    assert abs(first_action(None)) < 0.15
    assert first_action(below_theta) > 0.2
    assert seen == [(1,), (1,)]  # the shape check's trace, then the rollouts'


def test_nonfinite_terminal_cost_gives_its_rollouts_zero_weight():
    """A NaN on s_{t+T} > 0 leaves only rollouts ending at or below 0 in the average."""
    config = MPPIConfig(num_samples=64, horizon=3, action_low=(-1.0,), action_high=(1.0,))
    ctrl = mppi(
        _integrator,
        lambda s, a, th: 0.01 * jnp.sum(a**2),
        config,
        terminal_cost=lambda s, th: jnp.where(s[0] > 0, jnp.nan, 0.0),
    )
    params = MPPIParams(jnp.asarray(1.0), jnp.asarray(0.5))
    psi = GammaParams(jnp.array([1.0]), jnp.array([1e-3]))
    cstate = ctrl.init(jax.random.key(0))
    action, new_state, info = jax.jit(ctrl.step)(
        jax.random.key(1), cstate, jnp.zeros(1), params, psi
    )
    nonfinite = ~jnp.isfinite(info.costs)
    assert 0 < int(info.num_nonfinite) == int(nonfinite.sum()) < 64
    np.testing.assert_array_equal(info.weights[nonfinite], 0.0)
    np.testing.assert_allclose(info.weights.sum(), 1.0, rtol=1e-5)
    plan = jnp.concatenate([action[None], new_state.nominal[:-1]])
    assert float(plan.sum()) <= 1e-6  # sum of actions = s_{t+T} from s_t = 0 at theta ~ 1


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(num_samples=0, horizon=5, action_low=(-1,), action_high=(1,)), "num_samples"),
        (dict(num_samples=4, horizon=0, action_low=(-1,), action_high=(1,)), "horizon"),
        (dict(num_samples=4.5, horizon=3, action_low=(-1,), action_high=(1,)), "num_samples"),
        (dict(num_samples=4, horizon=3, action_low=(2,), action_high=(1,)), r"action_low\[0\] = 2"),
        (dict(num_samples=4, horizon=3, action_low=(-1, -1), action_high=(1,)), "equal length"),
        (dict(num_samples=4, horizon=3, action_low=(), action_high=()), "non-empty"),
        (dict(num_samples=4, horizon=3, action_low=(float("-inf"),), action_high=(1,)), "finite"),
    ],
)
def test_config_validation(kwargs, message):
    with pytest.raises(ValueError, match=message):
        MPPIConfig(**kwargs)


@pytest.mark.parametrize(
    ("temperature", "noise_std", "message"),
    [
        (0.0, 1.0, "temperature"),
        (-1.0, 1.0, "temperature"),
        (1.0, 0.0, "noise_std"),
        (1.0, [1.0, -1.0], r"noise_std\[1\]"),
        (float("nan"), 1.0, "temperature"),
    ],
)
def test_params_validation(temperature, noise_std, message):
    with pytest.raises(ValueError, match=message):
        MPPIParams.create(temperature, noise_std)


def _tiny_controller(dynamics, running_cost, terminal_cost=None):
    from amppi.control import MPPIConfig, MPPIParams, mppi
    from amppi.distributions import GammaParams

    config = MPPIConfig(8, 4, action_low=[-1.0], action_high=[1.0])
    ctrl = mppi(dynamics, running_cost, config, terminal_cost)
    params = MPPIParams.create(1.0, 0.5)
    psi = GammaParams.create(mean=[1.0], std=[0.1])
    return ctrl, params, psi


def test_a_dynamics_that_changes_the_state_s_shape_is_named_with_the_shapes():
    def grow(state, action, theta):
        return jnp.concatenate([state, action])

    ctrl, params, psi = _tiny_controller(grow, lambda s, a, th: jnp.sum(s**2))
    step = jax.jit(ctrl.step)
    with pytest.raises(TypeError, match=r"dynamics .*grow must return a state of the shapes") as e:
        step(jax.random.key(0), ctrl.init(None), jnp.zeros(2), params, psi)
    assert "given ((2,), 'float32'), returned ((3,), 'float32')" in str(e.value)
    assert len(str(e.value).splitlines()) == 1


def test_a_cost_that_is_not_a_scalar_and_a_failing_model_are_named():
    ctrl, params, psi = _tiny_controller(lambda s, a, th: s + a[0], lambda s, a, th: s**2)
    with pytest.raises(TypeError, match=r"running_cost .*<lambda> must return a scalar.*\(2,\)"):
        ctrl.step(jax.random.key(0), ctrl.init(None), jnp.zeros(2), params, psi)

    def terminal(state, theta):
        return state @ jnp.ones(5)  # the wrong size

    ctrl, params, psi = _tiny_controller(
        lambda s, a, th: s + a[0], lambda s, a, th: jnp.sum(s), terminal
    )
    with pytest.raises(TypeError, match=r"terminal_cost .*terminal fails on state \(\(2,\)"):
        ctrl.step(jax.random.key(0), ctrl.init(None), jnp.zeros(2), params, psi)
    action, _, _ = ctrl.step(
        jax.random.key(0), ctrl.init(None), jnp.zeros(5), params, psi
    )  # a state the model fits still steps
    assert action.shape == (1,)
