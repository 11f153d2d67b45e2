import chex
import jax
import jax.extend.core
import jax.numpy as jnp
import numpy as np
import pytest

from amppi.control import MPPIParams
from amppi.distributions import GammaParams
from amppi.envs import make
from amppi.optim import registry
from amppi.outer_loop import (
    EvalConfig,
    concatenate,
    evaluations,
    make_chunked_run,
    make_evaluate,
    make_run,
    make_trajectory,
)


def test_decode_maps_the_cube_to_table_1_ranges():
    task = make("pendulum")
    x = jnp.array([0.0, 1.0, 0.0, 1.0])
    params, psi = task.decode(x)
    np.testing.assert_allclose([params.temperature, params.noise_std], [0.01, 10.0], rtol=1e-6)
    np.testing.assert_allclose([psi.mean[0], psi.std[0]], [0.5, 0.1], rtol=1e-6)


def test_evaluate_is_jittable_and_never_recompiles_for_new_candidates():
    task = make("pendulum")
    evaluate = make_evaluate(task, EvalConfig(num_episodes=3, episode_length=20))

    @jax.jit
    @chex.assert_max_traces(n=1)
    def objective(key, x):
        return evaluate(key, *task.decode(x))

    key = jax.random.key(0)
    values = []
    for x in jax.random.uniform(jax.random.key(1), (3, 4)):
        g, metrics = objective(key, x)
        values.append(float(g))
        assert metrics.returns.shape == (3,)
        np.testing.assert_allclose(g, metrics.returns.mean(), rtol=1e-6)
        assert int(metrics.nonfinite_rollouts) == 0
    assert len(set(values)) == 3
    assert all(np.isfinite(values)) and all(v < 0 for v in values)


def test_tuned_controller_beats_a_poor_one():
    task = make("pendulum")
    evaluate = jax.jit(make_evaluate(task, EvalConfig(num_samples=200, num_episodes=4)))
    key = jax.random.key(0)
    good = evaluate(key, *decode_values(temperature=1.0, noise_std=3.0, length=1.0))[0]
    poor = evaluate(key, *decode_values(temperature=50.0, noise_std=10.0, length=1.6))[0]
    assert float(good) > float(poor) + 100.0


def decode_values(temperature, noise_std, length):
    from amppi.control import MPPIParams

    return (
        MPPIParams(jnp.asarray(temperature), jnp.asarray(noise_std)),
        GammaParams(jnp.array([length]), jnp.array([0.01])),
    )


def test_a_run_in_chunks_equals_the_uninterrupted_run_bit_for_bit():
    task = make("pendulum")
    config = EvalConfig(num_samples=16, horizon=5, num_episodes=2, episode_length=10)
    optimisers = [registry.make("random", 4, 4), registry.make("cmaes", 4, 4)]
    keys = jnp.stack([jax.random.key(0), jax.random.key(1)])
    whole = jax.jit(jax.vmap(make_run(task, optimisers, [0, 6], 4, config)))(keys)

    chunks = make_chunked_run(task, optimisers, [0, 6], 4, config)
    carry, design = jax.jit(jax.vmap(chunks.init))(keys)
    advance = jax.jit(jax.vmap(lambda c: chunks.advance(c, 2)))
    carry, first = advance(carry)
    assert carry.iteration.tolist() == [2, 2]
    host = jax.device_get(carry)  # a resume starts from host arrays, keys as their data
    host = host._replace(
        ask_keys=jax.random.wrap_key_data(jax.random.key_data(host.ask_keys)),
        eval_key=jax.random.wrap_key_data(jax.random.key_data(host.eval_key)),
    )
    carry, second = advance(host)
    chunked = concatenate([design, first, second], axis=2)
    assert chunked.g.shape == whole.g.shape == (2, 2, 4)
    for field in whole._fields:
        np.testing.assert_array_equal(getattr(chunked, field), getattr(whole, field))
    assert len(set(np.asarray(whole.g).ravel().tolist())) == whole.g.size


def test_every_method_of_a_seed_starts_from_the_same_initial_design():
    """uniform: 3 shared design iterations, then each method's own asks; the design does not
    depend on which methods run. worst: one of those points, the lowest of g under
    iteration 0's key (so at most the uniform design's point 0), is iteration 0 for all."""
    task = make("pendulum")
    config = EvalConfig(num_samples=16, horizon=5, num_episodes=2, episode_length=10)
    key = jax.random.key(4)

    def history(names, num_initial, initial_design):
        told = 1 if initial_design == "worst" else num_initial
        optimisers = [registry.make(n, 4, 5, num_initial=told) for n in names]
        ids = [registry.NAMES.index(n) for n in names]
        run = make_run(task, optimisers, ids, 5, config, None, num_initial, initial_design)
        return jax.jit(run)(key)

    both = history(("random", "cmaes"), 3, "uniform")
    alone = history(("cmaes",), 3, "uniform")
    for field in both._fields:
        shared = np.asarray(getattr(both, field))[:, :3]
        np.testing.assert_array_equal(shared[0], shared[1])
        np.testing.assert_array_equal(shared[1], np.asarray(getattr(alone, field))[0, :3])
    assert not np.array_equal(both.x[0, 3:], both.x[1, 3:])

    worst = history(("random", "cmaes"), 3, "worst")
    np.testing.assert_array_equal(worst.x[0, 0], worst.x[1, 0])
    assert any(np.array_equal(worst.x[0, 0], point) for point in np.asarray(both.x[0, :3]))
    assert float(worst.g[0, 0]) <= float(both.g[0, 0])
    assert not np.array_equal(worst.x[0, 1], worst.x[1, 1])


def test_a_recorded_trajectory_is_the_evaluated_episode():
    task = make("pendulum")
    config = EvalConfig(num_samples=8, horizon=3, num_episodes=2, episode_length=5)
    params = MPPIParams(jnp.asarray(0.5), jnp.asarray(2.0))
    psi = GammaParams(jnp.array([1.0]), jnp.array([0.05]))
    key = jax.random.key(3)
    _, metrics = make_evaluate(task, config)(key, params, psi)
    trajectory = make_trajectory(task, config)(jax.random.split(key, 2)[1], params, psi)
    assert trajectory.states.shape == (5, 2) and trajectory.actions.shape == (5, 1)
    np.testing.assert_allclose(trajectory.rewards.sum(), metrics.returns[1], rtol=1e-6)


def test_the_progress_callback_waits_for_the_iteration_s_evaluation():
    """XLA orders a callback only by its operands: it must take the evaluated g."""
    task = make("pendulum")
    config = EvalConfig(num_samples=4, horizon=2, num_episodes=1, episode_length=2)
    optimisers = [registry.make("random", 4, 2), registry.make("random", 4, 2)]
    chunks = make_chunked_run(task, optimisers, [0, 1], 2, config, on_iteration=lambda t, g: None)
    carry, _ = chunks.init(jax.random.key(0))
    jaxpr = jax.make_jaxpr(lambda c: chunks.advance(c, 2))(carry)
    (scan,) = [e for e in jaxpr.eqns if e.primitive.name == "scan"]
    body = scan.params["jaxpr"].jaxpr
    (callback,) = [e for e in body.eqns if e.primitive.name == "debug_callback"]
    made_by = {v: e for e in body.eqns for v in e.outvars}

    def ancestors(var, seen):
        eqn = made_by.get(var)
        if eqn is None or id(eqn) in seen:
            return seen
        seen.add(id(eqn))
        for v in eqn.invars:
            if not isinstance(v, jax.extend.core.Literal):
                ancestors(v, seen)
        return seen

    upstream = set()
    for v in callback.invars:
        upstream |= ancestors(v, set())
    rollouts = [e for e in body.eqns if e.primitive.name in ("scan", "while") and id(e) in upstream]
    assert rollouts, "the callback does not depend on the episodes' scan"


def test_a_batch_of_q_evaluates_q_distinct_candidates_per_method_in_one_call():
    """q = 3: rows are evaluations (design, then 3 per iteration); every method's
    optimiser is told every row; candidate j of iteration t shares its key across methods."""
    task = make("pendulum")
    config = EvalConfig(num_samples=4, horizon=2, num_episodes=1, episode_length=3)
    budget = evaluations(4, 2, batch=3)
    assert budget == 8
    names = ["random", "cmaes"]  # the liar's own test: tests/optim/test_batch.py
    optimisers = [registry.make(n, 4, budget, num_initial=2) for n in names]
    chunks = make_chunked_run(task, optimisers, [0, 1], 4, config, num_initial=2, batch=3)
    carry, design = jax.jit(chunks.init)(jax.random.key(0))
    carry, rows = jax.jit(lambda c: chunks.advance(c, 2))(carry)
    assert design.g.shape == (2, 2) and rows.g.shape == (2, 6) and rows.x.shape == (2, 6, 4)
    assert int(carry.iteration) == 4
    assert int(carry.states[0].count) == 8  # design 2 + 2 x 3, nothing lost
    assert int(carry.states[1].generation) == 3  # CMA-ES: 6 told points, 3 generations of 2
    np.testing.assert_array_equal(carry.states[0].x[2:], rows.x[0])
    x = np.asarray(rows.x)
    assert len({tuple(p) for p in x.reshape(-1, 4).round(6)}) == 12  # distinct candidates
    assert np.all(np.isfinite(np.asarray(rows.g)))
    with pytest.raises(ValueError, match="batch must be an int >= 1, got 0"):
        make_chunked_run(task, optimisers, [0, 1], 4, config, batch=0)


#: A GP-BO fitted once on 6 pre-collected points beside random search, at the smallest sizes:
#: the two pre-collection tests build the same programs, which the compile cache shares.
FAST_PRETRAINED = dict(pretrain_points=6, fit_restarts=1, fit_steps=5, acq_samples=16)
FAST_PRETRAINED |= dict(acq_restarts=1, acq_steps=2, num_initial=2)


def _pretrained_run(task):
    config = EvalConfig(num_samples=4, horizon=3, num_episodes=1, episode_length=5)
    optimisers = [
        registry.make("gp-homo", task.space.ndim, 4, **FAST_PRETRAINED),
        registry.make("random", task.space.ndim, 4, num_initial=2),
    ]
    return make_chunked_run(task, optimisers, (3, 0), iterations=4, config=config, num_initial=2)


def test_the_run_pretrains_the_paper_gp_once_before_its_design_and_leaves_others_alone():
    run = _pretrained_run(make("pendulum"))
    carry, design = run.init(jax.random.key(1))
    assert bool(carry.states[0].pretrained)  # fitted on the 6 points, held fixed
    assert design.g.shape == (2, 2)  # the pre-collected points are not history rows
    carry, history = run.advance(carry, 2)
    assert bool(carry.states[0].pretrained) and np.all(np.isfinite(history.g))


def test_a_pre_collection_in_chunks_gives_the_run_of_one_batched_call():
    """collect's rows depend only on (key, row): chunked, checkpointable pre-collection
    fits and runs as init's own one-call pre-collection does."""
    run = _pretrained_run(make("pendulum"))
    assert run.pretrain_size == 6
    key = jax.random.key(1)
    collect = jax.jit(run.collect, static_argnums=2)
    chunked = jnp.concatenate([collect(key, jnp.int32(start), 2) for start in (0, 2, 4)])
    whole = collect(key, 0, 6)
    np.testing.assert_allclose(chunked, whole, rtol=1e-6)
    from_chunks = run.advance(run.init(key, chunked)[0], 2)[1]
    at_once = run.advance(run.init(key)[0], 2)[1]
    np.testing.assert_allclose(from_chunks.x, at_once.x, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(from_chunks.g, at_once.g, rtol=1e-5)
    with pytest.raises(ValueError, match="the pre-collection has 6 rows"):
        run.init(key, chunked[:4])
