"""The final choice re-evaluated on fresh episodes (amppi/study/final_choice.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from amppi.study import final_choice


def _row(method, seed, iteration, g, x):
    return {
        "system": "pendulum",
        "method": method,
        "seed": seed,
        "iteration": iteration,
        "g": g,
        "x": x,
    }


def test_the_best_observed_point_is_the_largest_finite_g() -> None:
    rows = [
        _row("tpe", 0, 0, -300.0, [0.1, 0.1, 0.1, 0.1]),
        _row("tpe", 0, 1, float("nan"), [0.9, 0.9, 0.9, 0.9]),
        _row("tpe", 0, 2, -200.0, [0.2, 0.2, 0.2, 0.2]),
        _row("tpe", 1, 0, -100.0, [0.3, 0.3, 0.3, 0.3]),
    ]
    best = final_choice.best_observed(rows)
    assert list(best) == [("pendulum", "tpe", 0), ("pendulum", "tpe", 1)]
    assert best[("pendulum", "tpe", 0)]["x"] == [0.2, 0.2, 0.2, 0.2]
    with pytest.raises(ValueError, match="no finite g"):
        final_choice.best_observed([_row("tpe", 2, 0, float("nan"), [0.5] * 4)])


def test_every_method_of_a_seed_meets_the_same_fresh_episodes() -> None:
    x = [0.02, 0.3, 0.45, 0.2]
    choices = {
        ("pendulum", "bore-mlp", 0): _row("bore-mlp", 0, 3, -150.0, x),
        ("pendulum", "tpe", 0): _row("tpe", 0, 4, -180.0, x),  # the same point: the same g
        ("pendulum", "tpe", 1): _row("tpe", 1, 4, -180.0, x),  # another seed: other episodes
    }
    config = {"num_samples": 4, "horizon": 3, "episode_length": 6, "system_options": []}
    rows = final_choice.reevaluate(choices, config, episodes=3)
    by = {(r["method"], r["seed"]): r for r in rows}
    assert by[("bore-mlp", 0)]["g_fresh"] == by[("tpe", 0)]["g_fresh"]
    assert by[("tpe", 0)]["g_fresh"] != by[("tpe", 1)]["g_fresh"]
    assert all(np.isfinite(r["g_fresh"]) and r["episodes"] == 3 for r in rows)
    assert json.loads(by[("tpe", 1)]["x"]) == pytest.approx(x)
    assert by[("tpe", 1)]["g_observed"] == -180.0


def test_the_table_ranks_methods_by_the_fresh_mean_and_pairs_the_seeds() -> None:
    rows = []
    for seed in range(6):
        luck = 10.0 * seed
        for method, fresh in (("bore-mlp", -100.0), ("tpe", -120.0)):
            rows.append(
                {
                    "system": "pendulum",
                    "method": method,
                    "seed": seed,
                    "g_observed": fresh + 50.0,
                    "g_fresh": fresh + luck,
                    "g_fresh_std": 1.0,
                    "episodes": 100,
                }
            )
    text = final_choice.markdown(rows, resamples=200)
    body = [line for line in text.splitlines() if line.startswith("| ")][1:]
    assert body[0].startswith("| **bore-mlp** (best) | 6 | -75.0 [")
    assert body[1].startswith("| tpe | 6 | -95.0 [")
    assert body[1].endswith("| -70.0 | 0.016 |")  # ahead on 6 of 6 pairs: 2^-6
    assert "re-evaluated on 100 fresh episodes" in text


TINY_SWEEP = (
    "--systems pendulum --methods random,tpe,cmaes --seeds 2 --iterations 8 --num-initial 3 "
    "--num-episodes 2 --num-samples 4 --horizon 3 --episode-length 6 --no-progress "
    "--system-option pendulum.temperature_range=(0.01,50.0,True)"
)


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory):
    from amppi.study import sweep

    out = tmp_path_factory.mktemp("sweep")
    sweep.main([*TINY_SWEEP.split(), "--out", str(out)])
    return out


@pytest.mark.xdist_group("final_choice_tiny_sweep")  # one worker runs the sweep
def test_the_model_ranked_choice_is_what_the_runs_own_final_state_recommends(tiny_sweep) -> None:
    """Rebuilding the states from the history (init keys, rows told in order) gives the
    states the run itself ended with: the same recommendation, seed by seed."""
    import jax

    from amppi.records import rows as result_rows
    from amppi.study.sweep import run_plan

    rows = result_rows.read_results(tiny_sweep / "results.csv")
    config = json.loads((tiny_sweep / "manifest.json").read_text())["config"]
    ranked = final_choice.model_ranked(rows, config)
    assert {m for _, m, _ in ranked} == {"tpe", "cmaes"}  # random search has no model

    sweep_config = final_choice._sweep_config(config)
    plan = run_plan(sweep_config, ["cmaes", "random", "tpe"])
    task = sweep_config.task("pendulum")
    run = plan.chunked_run(task, sweep_config.eval_config())
    optimisers = plan.optimisers(task.space.ndim)
    init = jax.jit(run.init)
    advance = jax.jit(run.advance, static_argnums=1)
    for seed in (0, 1):
        key = jax.random.key(seed)
        carry, _ = init(key)
        carry, _ = advance(carry, run.iterations - run.design_size)
        base = jax.random.fold_in(key, final_choice.RECOMMEND_STREAM)
        for i, method in enumerate(plan.names):
            if optimisers[i].recommend is None:
                continue
            own = optimisers[i].recommend(
                jax.random.fold_in(base, plan.methods[i].stream), carry.states[i]
            )
            assert np.asarray(own) == pytest.approx(ranked[("pendulum", method, seed)]["x"])
    for seed in (0, 1):  # TPE ranks the told points: its choice is one, with its observed g
        assert np.isfinite(ranked[("pendulum", "tpe", seed)]["g"])


@pytest.mark.xdist_group("final_choice_tiny_sweep")  # one worker runs the sweep
def test_the_command_writes_both_choices(tiny_sweep, tmp_path) -> None:
    final_choice.main([str(tiny_sweep), "--episodes", "3", "--out", str(tmp_path)])
    import csv

    with open(tmp_path / "final_choice.csv") as f:
        written = list(csv.DictReader(f))
    kinds = {(r["choice"], r["method"]) for r in written}
    assert {("best_observed", m) for m in ("random", "tpe", "cmaes")} <= kinds
    assert {("model_ranked", "tpe"), ("model_ranked", "cmaes")} <= kinds
    assert ("model_ranked", "random") not in kinds
    text = (tmp_path / "final_choice.md").read_text()
    assert "pendulum: best observed point" in text
    assert "pendulum: the point its model ranks best" in text


def test_a_saved_tune_result_s_listed_seeds_read_as_a_sweep_s_count() -> None:
    """amppi.tune's manifest lists its seeds; final_choice reads 0..n-1 as the sweep's n."""
    config = {"systems": ["pendulum"], "methods": ["random"], "seeds": [0, 1], "iterations": 6}
    assert final_choice._sweep_config(config).seeds == 2
    with pytest.raises(ValueError, match=r"this run's seeds are \[3, 7\]"):
        final_choice._sweep_config(config | {"seeds": [3, 7]})
