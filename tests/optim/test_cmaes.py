"""CMA-ES: convergence on a quadratic, mirrored bounds, and robustness to failed points."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from amppi.optim.cmaes import make_cmaes, mirror

OPTIMUM = jnp.array([0.3, 0.7])


def _sphere(x):
    return -jnp.sum((x - OPTIMUM) ** 2)


def _run(opt, key, objective, num_steps):
    """Ask/tell ``num_steps`` times under ``lax.scan``; returns the final state and points."""

    def body(state, key):
        x, state = opt.ask(key, state)
        return opt.tell(state, x, objective(x)), x

    return jax.lax.scan(body, opt.init(key), jax.random.split(key, num_steps))


def test_mirror_folds_into_the_cube():
    x = jnp.array([-0.2, 0.4, 1.3, 2.5, -1.7])
    np.testing.assert_allclose(mirror(x), [0.2, 0.4, 0.7, 0.5, 0.3], atol=1e-6)


@pytest.mark.parametrize("popsize", [2, 6])
def test_converges_on_a_quadratic(popsize):
    opt = make_cmaes(2, 200, popsize=popsize)
    run = jax.jit(jax.vmap(lambda key: _run(opt, key, _sphere, 240)))
    states, points = run(jax.random.split(jax.random.key(0), 4))
    assert bool(jnp.all((points >= 0) & (points <= 1)))
    np.testing.assert_allclose(states.mean, jnp.broadcast_to(OPTIMUM, (4, 2)), atol=2e-2)
    assert bool(jnp.all(states.sigma < 0.05))
    best = jnp.max(jax.vmap(jax.vmap(_sphere))(points), axis=1)
    assert bool(jnp.all(best > -1e-4))


def test_failed_points_never_move_the_distribution():
    opt = make_cmaes(2, 50)

    def failing(x):
        return jnp.where(x[0] > 0.5, jnp.nan, jnp.where(x[1] > 0.8, jnp.inf, _sphere(x)))

    states, points = jax.jit(lambda key: _run(opt, key, failing, 60))(jax.random.key(1))
    finite = jax.tree.map(lambda leaf: bool(jnp.all(jnp.isfinite(leaf))), states._asdict())
    del finite["fitness"], finite["design_best"]  # -inf marks failed or no points by design
    assert all(finite.values()), finite
    assert bool(jnp.all((points >= 0) & (points <= 1)))

    # A generation whose points all fail leaves mean, step size and covariance as they were.
    ask, tell = jax.jit(opt.ask), jax.jit(opt.tell)
    state = opt.init(jax.random.key(2))
    for key in jax.random.split(jax.random.key(3), 2):
        x, state = ask(key, state)
        state = tell(state, x, jnp.nan)
    fresh = opt.init(jax.random.key(2))
    for name in ("mean", "sigma", "cov", "path_sigma", "path_c", "generation"):
        np.testing.assert_array_equal(getattr(state, name), getattr(fresh, name), err_msg=name)
    assert int(state.told) == 0


def test_one_failed_point_in_a_generation_ranks_last():
    opt = make_cmaes(2, 50)
    ask, tell = jax.jit(opt.ask), jax.jit(opt.tell)
    state = opt.init(jax.random.key(0))
    x1, state = ask(jax.random.key(1), state)
    state = tell(state, x1, jnp.nan)
    x2, state = ask(jax.random.key(2), state)
    state = tell(state, x2, jnp.asarray(-1.0))
    # mu = 1: the mean moves onto the finite candidate alone.
    np.testing.assert_allclose(state.mean, x2, rtol=1e-5)
    assert int(state.generation) == 1


@pytest.mark.parametrize(
    ("options", "field"),
    [
        ({"popsize": 1}, "popsize"),
        ({"sigma0": 0.0}, "sigma0"),
        ({"sigma0": float("nan")}, "sigma0"),
        ({"num_initial": 20}, "num_initial"),
        ({"popsize": True}, "popsize"),
        ({"sigma0": True}, "sigma0"),
    ],
)
def test_invalid_options_raise(options, field):
    with pytest.raises(ValueError, match=field):
        make_cmaes(2, 10, **options)


def _tell_design(opt, xs, gs):
    tell = jax.jit(opt.tell)
    state = opt.init(jax.random.key(0))
    for x, g in zip(xs, gs, strict=True):
        state = tell(state, x, jnp.asarray(g, jnp.float32))
    return state


DESIGN = jnp.array([[0.1, 0.9], [0.35, 0.65], [0.8, 0.2], [0.6, 0.6]])


def test_a_told_design_centres_the_first_generation_at_its_best_point():
    opt = make_cmaes(2, 50, num_initial=4, sigma0=0.05)
    state = _tell_design(opt, DESIGN, jax.vmap(_sphere)(DESIGN))
    # The design enters no generation; the mean is the best design point.
    np.testing.assert_array_equal(state.mean, DESIGN[1])
    assert int(state.told) == 0 and int(state.generation) == 0
    np.testing.assert_array_equal(state.cov, jnp.eye(2))
    keys = jax.random.split(jax.random.key(1), 256)
    points, _ = jax.jit(jax.vmap(opt.ask, in_axes=(0, None)))(keys, state)
    np.testing.assert_allclose(jnp.mean(points, axis=0), DESIGN[1], atol=0.01)
    np.testing.assert_allclose(jnp.std(points, axis=0), [0.05, 0.05], rtol=0.15)
    # After the design, tells fill generations again: popsize 2 completes one.
    ask, tell = jax.jit(opt.ask), jax.jit(opt.tell)
    for key in jax.random.split(jax.random.key(2), 2):
        x, state = ask(key, state)
        state = tell(state, x, _sphere(x))
    assert int(state.generation) == 1


def test_a_non_finite_design_value_never_becomes_the_mean():
    opt = make_cmaes(2, 50, num_initial=4)
    state = _tell_design(opt, DESIGN, [jnp.nan, jnp.inf, -1.0, -2.0])
    np.testing.assert_array_equal(state.mean, DESIGN[2])
    failed = _tell_design(opt, DESIGN, [jnp.nan, jnp.inf, -jnp.inf, jnp.nan])
    np.testing.assert_array_equal(failed.mean, [0.5, 0.5])  # no finite point: the centre


def test_the_design_asks_are_uniform_and_without_a_design_nothing_changes():
    # Asked (not told) design points are uniform: spread over the cube, not at the centre.
    opt = make_cmaes(2, 50, num_initial=3, sigma0=0.01)
    state = opt.init(jax.random.key(0))
    keys = jax.random.split(jax.random.key(3), 128)
    points, _ = jax.jit(jax.vmap(opt.ask, in_axes=(0, None)))(keys, state)
    assert float(jnp.min(jnp.std(points, axis=0))) > 0.2
    # num_initial = 0: the first ask samples around the centre with sigma0.
    plain = make_cmaes(2, 50, sigma0=0.01)
    points, _ = jax.jit(jax.vmap(plain.ask, in_axes=(0, None)))(keys, plain.init(keys[0]))
    np.testing.assert_allclose(jnp.mean(points, axis=0), [0.5, 0.5], atol=0.005)
