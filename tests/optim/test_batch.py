import jax
import jax.numpy as jnp
import numpy as np
import pytest

from amppi.optim import registry
from amppi.optim.base import Observations, observing, record
from amppi.optim.batch import ask_batch, constant_liar, tell_batch, worst_finite


def seen_optimiser(dim: int = 2, budget: int = 8):
    """An ask that shows what it saw: x = (count / budget, last told g / 10)."""

    def ask(key, obs: Observations):
        del key
        last = obs.g[jnp.maximum(obs.count - 1, 0)]
        return jnp.stack([obs.count / budget, jnp.where(obs.count > 0, last, 0.0) / 10]), obs

    opt = observing(dim, budget, ask)
    return opt._replace(ask_batch=constant_liar(opt))


def told(opt, points, values):
    state = opt.init(jax.random.key(0))
    for x, g in zip(points, values, strict=True):
        state = opt.tell(state, jnp.asarray(x), jnp.asarray(g))
    return state


def test_the_constant_liar_tells_the_worst_finite_g_and_keeps_the_lies_out_of_the_state():
    opt = seen_optimiser()
    state = told(opt, [[0.1, 0.1], [0.2, 0.2], [0.3, 0.3]], [-2.0, jnp.nan, -5.0])
    assert float(worst_finite(state)) == -5.0
    xs, after = ask_batch(opt, jax.random.key(1), state, 3)
    # each later ask saw one more (lied) point, whose g is the worst finite one, -5
    np.testing.assert_allclose(xs, [[3 / 8, -0.5], [4 / 8, -0.5], [5 / 8, -0.5]])
    assert int(after.count) == 3  # the lies are not told
    after = tell_batch(opt, after, xs, jnp.array([1.0, 2.0, 3.0]))
    assert int(after.count) == 6 and after.g[3:6].tolist() == [1.0, 2.0, 3.0]


def test_one_point_is_the_plain_ask_and_tell_bit_for_bit():
    opt = registry.make("tpe", 2, 10, num_initial=2)
    state = told(opt, [[0.1, 0.9], [0.5, 0.5], [0.8, 0.2]], [-1.0, -0.5, -2.0])
    key = jax.random.key(3)
    xs, batched = ask_batch(opt, key, state, 1)
    x, plain = opt.ask(key, state)
    assert xs.shape == (1, 2) and np.array_equal(xs[0], x)
    g = jnp.array([0.25])
    for a, b in zip(
        jax.tree.leaves(tell_batch(opt, batched, xs, g)),
        jax.tree.leaves(opt.tell(plain, x, g[0])),
        strict=True,
    ):
        assert np.array_equal(a, b)
    with pytest.raises(ValueError, match="q must be an int >= 1, got 0"):
        ask_batch(opt, key, state, 0)


@pytest.mark.parametrize("name", ["random", "tpe", "cmaes"])
def test_independent_asks_give_q_distinct_points_of_the_cube(name):
    opt = registry.make(name, 3, 20, num_initial=3)
    state = told(opt, np.random.default_rng(0).uniform(size=(5, 3)), [-1.0, -2.0, -0.5, -3.0, -1.5])
    assert opt.ask_batch is None  # the independent rule
    xs, _ = jax.jit(lambda k, s: ask_batch(opt, k, s, 4))(jax.random.key(0), state)
    assert xs.shape == (4, 3) and bool(jnp.all((xs >= 0) & (xs <= 1)))
    assert len({tuple(np.round(p, 6)) for p in np.asarray(xs)}) == 4


def test_model_based_methods_batch_by_the_constant_liar():
    for name in ["bore-mlp", "bore-rf", "gp-homo", "gp-hetero"]:
        assert registry.make(name, 2, 10).ask_batch is not None, name


def test_an_empty_buffer_lies_with_zero():
    assert float(worst_finite(record(seen_optimiser().init(None), jnp.zeros(2), jnp.nan))) == 0.0


def test_bore_and_tpe_take_the_batch_rule_as_an_option_checked_by_name():
    assert registry.make("bore-mlp", 2, 10, batch_rule="independent").ask_batch is None
    assert registry.make("tpe", 2, 10).ask_batch is None  # Optuna's default: no liar
    assert registry.make("tpe", 2, 10, batch_rule="liar").ask_batch is not None
    for name in ["bore-rf", "tpe"]:
        with pytest.raises(ValueError, match="batch_rule must be one of liar, independent"):
            registry.make(name, 2, 10, batch_rule="penalty")
