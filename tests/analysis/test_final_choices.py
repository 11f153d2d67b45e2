"""Final choices: the best method against each other, paired, Holm-corrected per family."""

from __future__ import annotations

import numpy as np
import pytest

from amppi.analysis import stats


def _rows(values: dict[tuple[str, str], np.ndarray]) -> list[dict]:
    return [
        {"system": "pendulum", "choice": choice, "method": m, "seed": s, "g_fresh": float(v)}
        for (choice, m), per_seed in values.items()
        for s, v in enumerate(per_seed)
    ]


def test_the_best_against_each_other_is_one_holm_family_per_choice() -> None:
    rng = np.random.default_rng(31)
    luck = rng.normal(-250.0, 40.0, 10)  # a seed's fresh episodes, shared by its choices
    values = {
        ("best_observed", "bore-mlp"): luck + 10.0,
        ("best_observed", "gp-homo"): luck + 8.0 + rng.normal(0.0, 5.0, 10),  # close
        ("best_observed", "random"): luck - rng.uniform(20.0, 30.0, 10),  # behind on every seed
        ("model_ranked", "tpe"): luck,
        ("model_ranked", "cmaes"): luck - rng.uniform(1.0, 2.0, 10),
    }
    found = stats.final_choice_comparisons(_rows(values), resamples=1000)
    assert [(c.choice, c.method) for c in found] == [
        ("best_observed", "bore-mlp"),
        ("best_observed", "gp-homo"),
        ("best_observed", "random"),
        ("model_ranked", "tpe"),
        ("model_ranked", "cmaes"),
    ]
    best, close, behind, alone_best, alone = found
    assert best.best == best.method == "bore-mlp" and best.verdict == "" and np.isnan(best.p)
    np.testing.assert_allclose(
        [close.p_adjusted, behind.p_adjusted], stats.holm_adjust(np.array([close.p, behind.p]))
    )
    assert behind.p == pytest.approx(2.0**-10) and behind.p_adjusted == pytest.approx(2 * 2.0**-10)
    assert behind.verdict == "behind the best" and 20.0 < behind.low < behind.high < 41.0
    assert behind.difference == pytest.approx(
        np.mean(values[("best_observed", "bore-mlp")] - values[("best_observed", "random")])
    )
    assert close.verdict == "not shown"
    # model_ranked is its own family of one: its Holm p is its raw p
    assert alone_best.method == "tpe" and alone.p_adjusted == alone.p == pytest.approx(2.0**-10)
    assert 1.0 < alone.low < alone.high < 2.0  # paired: the seeds' luck cancels

    table = stats.final_choice_table(found)
    assert "| p best ahead (paired) | Holm p | verdict |" in table.splitlines()[0]
    assert "| pendulum | best_observed | **bore-mlp** (best) | 10 |" in table
    assert "| 0.00098 | 0.002 | behind the best |" in table


def test_a_method_missing_seeds_is_paired_on_the_seeds_it_shares() -> None:
    values = {("best_observed", "a"): np.arange(10.0) + 5.0, ("best_observed", "b"): np.arange(6.0)}
    best, other = stats.final_choice_comparisons(_rows(values), resamples=200)
    assert (other.seeds, other.pairs) == (6, 6) and other.difference == pytest.approx(5.0)
    assert "| 6 |" in stats.final_choice_table([best, other])
    with pytest.raises(ValueError, match="appears twice"):
        stats.final_choice_comparisons(_rows(values) + _rows(values)[:1])
