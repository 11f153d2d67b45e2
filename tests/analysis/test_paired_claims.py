"""Claims tested by a paired rank test get paired-bootstrap intervals and their own reversed p."""

from __future__ import annotations

import numpy as np
import pytest

from amppi.analysis import stats


def _ranked(values: dict[str, np.ndarray], iterations: int = 4) -> dict:
    """``rank_against_best`` of pendulum cells whose g is ``values[method][seed]`` throughout."""
    rows = [
        {"system": "pendulum", "method": method, "seed": s, "iteration": t, "g": float(v)}
        for method, per_seed in values.items()
        for s, v in enumerate(per_seed)
        for t in range(iterations)
    ]
    return stats.rank_against_best(stats.seed_curves(rows), resamples=2000)


def _seed_luck() -> tuple[np.ndarray, np.ndarray]:
    """Ten seeds whose own luck (std 100) dwarfs a lead of 5 that every seed shows."""
    rng = np.random.default_rng(11)
    luck = rng.normal(-500.0, 100.0, 10)
    return luck + 5.0 + rng.uniform(0.5, 1.5, 10), luck


def test_paired_bootstrap_resamples_both_methods_with_the_same_seeds() -> None:
    a = np.arange(10.0)
    first, second = stats.paired_bootstrap_means(np.random.default_rng(0), a, a + 3.0, 500)
    assert first.shape == second.shape == (500,)
    np.testing.assert_allclose(second - first, 3.0)  # same indices: the difference never moves
    assert first.std() > 0.5  # while each mean does
    with pytest.raises(ValueError, match="paired"):
        stats.paired_bootstrap_means(np.random.default_rng(0), a, a[:5])


def test_a_seed_wise_lead_gets_a_paired_interval_above_0_where_independent_ones_cross_it() -> None:
    lead, luck = _seed_luck()
    ranked = _ranked({"bore-mlp": lead, "gp-homo": luck})
    by_method = {s.method: s.end for s in ranked["pendulum"]}
    a, b = by_method["bore-mlp"], by_method["gp-homo"]
    independent = stats.percentile_interval(a.draws - b.draws, 0.95)
    assert independent[0] < 0 < independent[1]  # two independent bootstraps: crosses 0

    c = stats.claim(ranked, "pendulum", "bore-mlp", "gp-homo")
    assert c.paired and c.p == pytest.approx(2.0**-10)
    assert 4.5 < c.low < c.difference < c.high < 6.5  # paired: the lead of 5 to 6
    assert c.difference == pytest.approx(np.mean(lead - luck))
    assert c.verdict == "holds"
    assert c.rel_low > 0  # the relative interval is paired as well
    again = stats.claim(ranked, "pendulum", "bore-mlp", "gp-homo")
    assert (again.low, again.high) == (c.low, c.high)  # seeded: reproducible


def test_the_paired_difference_is_over_the_seeds_both_methods_hold() -> None:
    lead, luck = _seed_luck()
    lead[0] = np.nan  # a failed seed: left out of the pairs
    ranked = _ranked({"bore-mlp": lead, "gp-homo": luck})
    c = stats.claim(ranked, "pendulum", "bore-mlp", "gp-homo")
    assert (c.n_ahead, c.n_behind) == (9, 10)
    assert c.difference == pytest.approx(np.mean(lead[1:] - luck[1:]))
    assert c.p == pytest.approx(2.0**-9) and c.low > 4.5


def test_reversed_rows_print_the_reversed_tests_p_and_its_holm_adjustment() -> None:
    lead, luck = _seed_luck()
    rng = np.random.default_rng(12)
    # gp-homo ahead of bore-mlp on every seed; tpe only noisily so.
    ranked = _ranked({"bore-mlp": luck, "gp-homo": lead, "tpe": luck + rng.normal(0, 30, 10)})
    claims = stats.paper_claims(ranked, metrics=("end",))
    by_behind = {c.behind: c for c in claims}
    homo, tpe = by_behind["gp-homo"], by_behind["tpe"]
    assert homo.verdict == "reversed" and homo.other_leads
    assert homo.p > 0.99 and homo.p_reversed == pytest.approx(2.0**-10)
    assert homo.p_reversed_adjusted == pytest.approx(2 * 2.0**-10)  # Holm over 2 reversals
    assert homo.high < 0

    table = stats.claims_table(claims)
    row = next(line for line in table.splitlines() if "ahead of gp-homo" in line)
    cells = [cell.strip() for cell in row.split("|")[1:-1]]
    assert cells[6:] == ["paired, reversed: gp-homo ahead", "0.00098", "0.002", "reversed"]
    assert f"{homo.p:.2g}" not in cells[7:9]  # never the forward p on a reversed row

    # tpe leads by 5.6 only descriptively (not shown): still read by the reversed test
    assert tpe.verdict == "not shown" and tpe.difference < 0 and tpe.other_leads
    assert tpe.p == pytest.approx(0.6875) and tpe.p_reversed == pytest.approx(0.34765625)
    row = next(line for line in table.splitlines() if "ahead of tpe" in line)
    cells = [cell.strip() for cell in row.split("|")[1:-1]]
    assert cells[6:] == ["paired, reversed: tpe ahead", "0.35", "0.35", "not shown"]


def test_a_holding_claim_prints_its_forward_p() -> None:
    lead, luck = _seed_luck()
    ranked = _ranked({"bore-mlp": lead, "gp-homo": luck})
    (c,) = stats.paper_claims(ranked, metrics=("end",))
    assert c.verdict == "holds" and not c.other_leads
    assert "| paired | 0.00098 | 0.00098 | holds |" in stats.claims_table([c])
