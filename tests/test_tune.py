"""amppi.tune: the sweep's compiled loop on one system, its result, and its input errors."""

import dataclasses
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import amppi
from amppi.envs import Env, pendulum

TINY = dict(num_samples=4, horizon=3, episode_length=5, num_episodes=1, iterations=3, seeds=1)
SMALL_BORE = dict(epochs=5, hidden=(8,), num_candidates=16, num_starts=2, ascent_steps=2)


def _in_range(value: float, bounds: tuple[float, float]) -> bool:
    return bounds[0] - 1e-5 <= value <= bounds[1] + 1e-5


def test_pendulum_best_in_ranges_controller_steps_and_new_ranges_do_not_recompile(monkeypatch):
    from amppi.tuning import stored

    monkeypatch.setattr(stored, "folder", lambda: None)  # traced here, not loaded
    traced = []  # the functions JAX traces (then lowers and compiles, or loads from cache)
    listening = [True]

    def listener(event, duration, **kwargs):
        if listening[0] and event == "/jax/core/compile/jaxpr_trace_duration":
            traced.append(kwargs.get("fun_name"))

    jax.monitoring.register_event_duration_secs_listener(listener)
    result = amppi.tune(
        "pendulum",
        ["random", "bore-mlp"],
        num_initial=0,
        options={"bore-mlp": {**SMALL_BORE, "num_initial": 1}},
        progress=False,
        **TINY,
    )
    task = result.task
    assert result.methods == ("random", "bore-mlp") and result.seeds == (0,)
    assert result.history.x.shape == (2, 1, 3, 4) and result.history.g.shape == (2, 1, 3)
    for m, method in enumerate(result.methods):
        best = result.best[method]
        assert best.g == np.max(result.history.g[m])
        assert np.array_equal(best.x, result.history.x[m, 0, best.iteration])
        assert _in_range(best.phi["temperature"], task.temperature_range)
        assert _in_range(best.phi["noise_std"], task.noise_std_range)
        assert _in_range(best.psi["length_mean"], task.theta_mean_ranges[0])
        assert _in_range(best.psi["length_std"], task.theta_std_ranges[0])
    assert result.best_method in result.methods

    tuned = result.controller("bore-mlp")
    assert float(tuned.params.temperature) == pytest.approx(
        result.best["bore-mlp"].phi["temperature"]
    )
    cstate = tuned.init(jax.random.key(0))
    action, cstate, info = tuned.step(jax.random.key(1), cstate, jnp.array([3.0, 0.0]))
    assert action.shape == (1,) and bool(jnp.all(jnp.abs(action) <= pendulum.MAX_TORQUE))
    assert cstate.nominal.shape == (3, 1) and info.weights.shape == (4,)
    rt, carry = tuned.realtime(jax.random.key(1), np.array([3.0, 0.0], np.float32))
    host_action, carry = rt.step(carry, np.array([3.0, 0.0], np.float32))
    assert isinstance(host_action, np.ndarray) and host_action.shape == (1,)
    assert float(carry.params.temperature) == float(tuned.params.temperature)

    first = len(traced)
    narrow = amppi.tune(
        "pendulum",
        ["random", "bore-mlp"],
        num_initial=0,
        options={"bore-mlp": {**SMALL_BORE, "num_initial": 1}},
        progress=False,
        theta_mean_ranges=[(0.9, 1.1)],
        temperature_range=(1.0, 2.0),
        **TINY,
    )
    listening[0] = False
    assert traced[:first].count("_advance") == 1
    assert "_init" not in traced[first:] and "_advance" not in traced[first:]
    # the same asks (random's do not depend on g), decoded into the new ranges
    np.testing.assert_array_equal(narrow.history.x[0], result.history.x[0])
    assert _in_range(narrow.best["random"].psi["length_mean"], (0.9, 1.1))
    assert _in_range(narrow.best["random"].phi["temperature"], (1.0, 2.0))


def test_a_batch_of_two_gives_a_row_per_evaluation_and_the_best_over_them():
    result = amppi.tune("pendulum", "random", num_initial=1, batch=2, progress=False, **TINY)
    assert result.history.g.shape == (1, 1, 1 + 2 * 2) and result.batch == 2
    assert result.iteration.tolist() == [0, 1, 1, 2, 2]
    g = result.history.g[0, 0]
    best = result.best["random"]
    assert best.g == np.max(g) and best.iteration == result.iteration[best.evaluation]
    np.testing.assert_array_equal(best.x, result.history.x[0, 0, best.evaluation])
    assert not np.array_equal(result.history.x[0, 0, 1], result.history.x[0, 0, 2])
    running = np.maximum.accumulate(g)
    np.testing.assert_array_equal(result.best_so_far("evaluation")[0, 0], running)
    np.testing.assert_array_equal(result.best_so_far()[0, 0], running[[0, 2, 4]])
    assert "3 iterations (2 candidates each, 5 evaluations)" in result.summary()


@pytest.mark.parametrize("batch", [0, -1, 2.0, True, "2"])
def test_a_bad_batch_is_named(batch):
    with pytest.raises(ValueError, match=r"batch must be an int >= 1, got "):
        amppi.tune("pendulum", "random", batch=batch)


def test_import_amppi_is_light_and_tune_is_callable():
    code = "import sys, amppi; assert not {'jax', 'amppi.tuning'} & set(sys.modules)"
    subprocess.run([sys.executable, "-c", code], check=True)
    assert callable(amppi.tune) and amppi.tune is amppi.tuning.tune


def test_range_with_low_above_high_names_the_field():
    with pytest.raises(ValueError, match=r"theta_mean_ranges\[0\] \(length_mean\): low"):
        amppi.tune("pendulum", "random", theta_mean_ranges=[(1.6, 0.5)])
    with pytest.raises(ValueError, match=r"temperature_range \(temperature\): low"):
        amppi.tune("pendulum", "random", temperature_range=(50.0, 0.01))


def test_theta_of_the_wrong_length_names_true_theta():
    with pytest.raises(ValueError, match="true_theta has 2 entries"):
        amppi.tune("pendulum", "random", true_theta=(1.0, 2.0))

    def step(state, action, theta):  # two parameters; the caller gives one
        mass, length = theta
        return state + action / (mass * length)

    env = Env(
        reset=lambda key, theta: jnp.zeros(1), step=step, reward=lambda s, a, th: -(s[0] ** 2)
    )
    with pytest.raises(ValueError, match=r"env.step failed .*true_theta has 1 entries"):
        amppi.tune(env, "random", **_own_fields())


def test_env_whose_step_changes_the_state_shape_is_refused():
    env = Env(
        reset=lambda key, theta: jnp.zeros(2),
        step=lambda state, action, theta: jnp.concatenate([state, action]),
        reward=lambda state, action, theta: -jnp.sum(state**2),
    )
    with pytest.raises(ValueError, match=r"env.step must return a state of the shape"):
        amppi.tune(env, "random", **_own_fields())


def test_unknown_method_and_option_are_named():
    with pytest.raises(ValueError, match=r"methods: unknown optimiser 'bore-nope'"):
        amppi.tune("pendulum", ["random", "bore-nope"])
    with pytest.raises(ValueError, match=r"options\['random'\]: unknown option 'epochs'"):
        amppi.tune("pendulum", "random", options={"random": {"epochs": 3}})
    with pytest.raises(ValueError, match=r"a user's Env needs the Task field\(s\) true_theta"):
        fields = _own_fields()
        del fields["true_theta"]
        amppi.tune(
            Env(lambda k, th: jnp.zeros(1), lambda s, a, th: s, lambda s, a, th: s[0]), **fields
        )


def _own_fields() -> dict:
    return dict(
        action_low=[-1.0],
        action_high=[1.0],
        true_theta=[1.0],
        temperature_range=(0.1, 1.0),
        noise_std_range=(0.1, 1.0),
        theta_mean_ranges=[(0.5, 1.5)],
        theta_std_ranges=[(0.01, 0.1)],
    )


@pytest.mark.parametrize("system", ["pendulum", "panda_reach"])
def test_the_traced_space_decodes_as_the_task_does(system):
    """tune compiles against a task whose ranges are arrays; its decoding must stay
    Box.decode's (log scales, clipping, the Panda's fixed noise std)."""
    from amppi import envs
    from amppi.tuning import user_task as tuning

    task = envs.make(system)
    x = jax.random.uniform(jax.random.key(0), (7, task.space.ndim), minval=-0.1, maxval=1.1)
    traced = tuning._TracedTask(
        **{f.name: getattr(task, f.name) for f in dataclasses.fields(task)},
        values=tuning._values(task),
    )
    for ours, theirs in zip(traced.decode(x), task.decode(x), strict=True):
        for a, b in zip(ours, theirs, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-5)


def test_the_initial_design_must_fit_the_iterations_by_the_sweep_s_rule():
    with pytest.raises(ValueError, match=r"num_initial=5 points takes 5 iterations, more than "):
        amppi.tune("pendulum", "random", iterations=3)


def test_progress_shows_compiling_then_one_final_line_with_counts_and_best_g():
    import io

    from amppi.tuning.progress import Progress, run_label

    assert run_label("pendulum", 1, 1) == "pendulum (1 method x 1 seed)"
    assert run_label("pendulum", 2, 3, 4).startswith("pendulum (2 methods x 3 seeds, 4 cand")
    times = iter([0.0, 5.0, 5.0, 6.0, 7.0, 8.0, 8.0])  # compile 0-5 s, then runs
    stream = io.StringIO()
    progress = Progress(3, "run", True, clock=lambda: next(times), stream=stream)
    with progress.compiling():
        pass
    progress.start()
    progress(np.array([0, 0]), np.array([[-3.0, np.nan], [-1.0, -2.0]]))  # two seeds
    progress(1, np.array([-5.0]))
    progress(2, np.array([-4.0]))
    line = progress.close()
    assert progress.compile_s == 5.0 and progress.done == 3
    np.testing.assert_array_equal(progress.finished, [1.0, 2.0, 3.0])
    assert line == (
        "run: 3/3 iterations, run 3.0 s, compile 5.0 s, best g -1, failed g: 1/6 (16.7 %)"
    )
    assert (progress.evaluations, progress.failed) == (6, 1)
    assert stream.getvalue().startswith("run: compiling\n")
    assert stream.getvalue().count(line) == 1 and progress.close() == ""


def test_tune_host_asks_what_tune_asks_and_takes_a_python_g():
    """random's asks ignore g: the host loop must ask tune's points with tune's keys."""
    sizes = dict(num_samples=4, horizon=3, episode_length=5, num_episodes=1)
    compiled = amppi.tune(
        "pendulum", "random", iterations=3, seeds=2, num_initial=1, progress=False, **sizes
    )
    calls = []

    def evaluate(phi, psi):  # a plain Python g: no JAX in it
        calls.append((phi, psi))
        return -abs(float(phi.temperature) - 1.0) - float(np.sum(psi.mean))

    host = amppi.tune_host(
        evaluate, "pendulum", "random", iterations=3, seeds=2, num_initial=1, progress=False
    )
    np.testing.assert_array_equal(host.history.x, compiled.history.x)
    assert host.history.g.shape == (1, 2, 3) and len(calls) == 2 * 3
    assert isinstance(calls[0][0].temperature, float) and calls[0][1].mean.shape == (1,)
    best = host.best["random"]
    assert best.g == np.max(host.history.g) and np.isnan(host.history.g_std).all()
    with pytest.raises(ValueError, match=r"evaluate\(phi, psi\) must return a number"):
        amppi.tune_host(
            lambda phi, psi: "bad",
            "pendulum",
            "random",
            iterations=1,
            num_initial=0,
            progress=False,
        )
    with pytest.raises(ValueError, match="num_initial=5 points takes 5 iterations"):
        amppi.tune_host(evaluate, "pendulum", "random", iterations=2)


class _Stop(Exception):
    """What the test's callback raises to stop a run, as Ctrl-C would."""


def test_a_run_into_out_stops_resumes_and_returns_the_uninterrupted_history(tmp_path):
    from amppi.outer_loop import checkpoint
    from amppi.tuning import storage

    run = dict(
        system="pendulum",
        methods=["random", "bore-mlp"],
        iterations=4,
        seeds=2,
        num_initial=1,
        options={"bore-mlp": SMALL_BORE},
        num_samples=4,
        horizon=3,
        episode_length=5,
        num_episodes=2,
        progress=False,
    )
    # no folder, the same chunks (one compiled program for all three calls); that chunks
    # equal one chunk is tests/test_outer_loop.py's test_a_run_in_chunks_equals_...
    whole = amppi.tune(**run, chunk_iterations=1)
    out = tmp_path / "run"
    seen = []

    def stop_at_2(iteration, g):
        seen.append((iteration, g.shape))
        if iteration == 2:
            raise _Stop

    with pytest.raises(_Stop):
        amppi.tune(**run, chunk_iterations=1, out=out, callback=stop_at_2)
    assert seen == [(1, (2, 2, 1)), (2, (2, 2, 2))]  # after the design, then each chunk
    assert checkpoint.read_manifest(out / storage.CHECKPOINT_FILE)["iteration"] == 2

    seen.clear()
    resumed = amppi.tune(**run, chunk_iterations=1, out=out, callback=lambda *a: seen.append(a))
    assert [t for t, _ in seen] == [3, 4]
    np.testing.assert_array_equal(seen[-1][1], whole.history.g)  # the values so far
    for field, values in whole.history._asdict().items():
        np.testing.assert_array_equal(getattr(resumed.history, field), values)
    assert {m: resumed.best[m].g for m in run["methods"]} == {
        m: whole.best[m].g for m in run["methods"]
    }
    assert amppi.tuning.TuneResult.load(out).best["bore-mlp"].g == whole.best["bore-mlp"].g

    seen.clear()  # complete: the same result again, nothing computed
    again = amppi.tune(**run, out=out, callback=lambda *a: seen.append(a))
    assert seen == [] and np.array_equal(again.history.x, whole.history.x)

    with pytest.raises(checkpoint.CheckpointError, match=r"evaluation.num_episodes: 2 there, 1"):
        amppi.tune(**{**run, "num_episodes": 1}, out=out)
    with pytest.raises(checkpoint.CheckpointError, match=r"methods.bore-mlp.options.epochs: 5"):
        amppi.tune(**{**run, "options": {"bore-mlp": {**SMALL_BORE, "epochs": 6}}}, out=out)
    (tmp_path / "file").write_text("")
    with pytest.raises(ValueError, match=r"out='.*file' is a file; out names the run's folder"):
        amppi.tune(**run, out=tmp_path / "file")
    whole.save(tmp_path / "saved")
    with pytest.raises(checkpoint.CheckpointError, match=r"results of another run"):
        amppi.tune(**run, out=tmp_path / "saved")


def test_evaluate_rescores_the_best_points_on_fresh_episodes():
    result = amppi.tune("pendulum", ["random", "tpe"], num_initial=1, progress=False, **TINY)
    fresh = result.evaluate(num_episodes=3, key=7)
    assert list(fresh) == ["random", "tpe"]
    for method, scored in fresh.items():
        assert scored.returns.shape == (3,) and np.isfinite(scored.returns).all()
        assert np.isfinite([scored.g, scored.g_std, scored.g_sem]).all()
        assert scored.g == pytest.approx(np.mean(scored.returns))
        assert scored.reported_g == result.best[method].g
        assert scored.g != scored.reported_g  # episodes the run did not see
        assert "on 3 fresh episodes; the run reported" in str(scored)
    again = result.evaluate(num_episodes=3, key=jax.random.key(7), methods="tpe")
    assert list(again) == ["tpe"]
    np.testing.assert_array_equal(again["tpe"].returns, fresh["tpe"].returns)
    default = result.evaluate(num_episodes=1, methods=["random"])["random"]
    assert np.isnan(default.g_sem) and default.num_episodes == 1  # one episode: no s.e.

    calls = []

    def objective(phi, psi):  # a tune_host objective: Python floats and NumPy arrays
        calls.append((phi.temperature, psi.mean))
        return -float(phi.temperature)

    host = result.evaluate(num_episodes=2, methods="random", objective=objective)["random"]
    assert len(calls) == 2 and isinstance(calls[0][0], float) and calls[0][1].shape == (1,)
    assert host.g == pytest.approx(-result.best["random"].phi["temperature"], rel=1e-6)
    with pytest.raises(ValueError, match=r"num_episodes must be an int >= 1, got 0"):
        result.evaluate(num_episodes=0)
    with pytest.raises(ValueError, match=r"methods: 'cmaes' not tuned; tuned: random, tpe"):
        result.evaluate(methods=["cmaes"])
