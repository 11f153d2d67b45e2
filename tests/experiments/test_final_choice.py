"""The final choice re-evaluated on fresh episodes (experiments/final_choice.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from experiments import final_choice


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
