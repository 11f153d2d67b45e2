"""The paper's "BO homo and BO hetero perform similarly": a two-sided paired test, its own rows."""

from __future__ import annotations

import numpy as np
import pytest

from amppi.analysis import stats


def _rows(values: dict[tuple[str, str], np.ndarray], iterations: int = 4) -> list[dict]:
    """Results rows whose g is ``values[(system, method)][seed]`` at every iteration."""
    return [
        {"system": system, "method": method, "seed": s, "iteration": t, "g": float(v)}
        for (system, method), per_seed in values.items()
        for s, v in enumerate(per_seed)
        for t in range(iterations)
    ]


def _cells() -> dict[tuple[str, str], np.ndarray]:
    rng = np.random.default_rng(21)
    luck = rng.normal(-400.0, 80.0, 10)  # each seed's own luck, shared by the methods
    return {
        ("pendulum", "gp-homo"): luck + 20.0 + rng.uniform(0.0, 5.0, 10),  # ahead on every seed
        ("pendulum", "gp-hetero"): luck,
        ("pendulum", "gp-homo-map"): luck + rng.normal(0.0, 30.0, 10),  # alike
        ("pendulum", "gp-hetero-map"): luck + rng.normal(0.0, 30.0, 10),
        ("panda_reach", "gp-homo"): luck[:3] + 1.0,  # 3 seeds: p < 0.05 out of reach
        ("panda_reach", "gp-hetero"): luck[:3],
    }


def test_the_two_sided_paired_p_is_twice_the_smaller_one_sided_one() -> None:
    rng = np.random.default_rng(22)
    a, b = rng.normal(0.0, 1.0, 10), rng.normal(0.3, 1.0, 10)
    one = min(stats.paired_test_p(a, b), stats.paired_test_p(b, a))
    assert stats.paired_test_p(a, b, two_sided=True) == pytest.approx(2 * one)
    assert stats.paired_test_p(b, a, two_sided=True) == pytest.approx(2 * one)
    assert stats.min_attainable_p(10, 10, paired=True, two_sided=True) == pytest.approx(2.0**-9)


def test_homo_and_hetero_are_one_holm_family_per_system_and_pair() -> None:
    ranked = stats.rank_against_best(stats.seed_curves(_rows(_cells())), resamples=2000)
    found = stats.similar_claims(ranked)
    assert [(c.system, c.first, c.metric) for c in found] == [
        ("panda_reach", "gp-homo", "end"),
        ("panda_reach", "gp-homo", "auc"),
        ("pendulum", "gp-homo", "end"),
        ("pendulum", "gp-homo", "auc"),
        ("pendulum", "gp-homo-map", "end"),
        ("pendulum", "gp-homo-map", "auc"),
    ]
    by = {(c.system, c.first, c.metric): c for c in found}
    homo = by[("pendulum", "gp-homo", "end")]
    assert homo.paired and homo.p == pytest.approx(2 * 2.0**-10)  # two-sided, every seed
    assert homo.p_adjusted == pytest.approx(4 * 2.0**-10)  # Holm over end and AUC
    assert 20.0 < homo.low < homo.difference < homo.high < 25.0  # the paired interval
    assert homo.verdict == "differ: gp-homo ahead"
    flipped = stats.similar(ranked, "pendulum", "gp-hetero", "gp-homo")
    assert flipped.difference == pytest.approx(-homo.difference)
    assert flipped.verdict == "differ: gp-homo ahead"  # named by who leads, either order

    alike = by[("pendulum", "gp-homo-map", "end")]
    assert alike.p > 0.05 and alike.low < 0 < alike.high
    assert alike.verdict == "no difference shown"
    with pytest.raises(ValueError, match="metric"):
        stats.similar(ranked, "pendulum", "gp-homo", "gp-hetero", metric="best")

    table = stats.similarity_table(found)
    assert "| two-sided p | Holm p | verdict |" in table.splitlines()[0]
    cells = {
        tuple(c[:3]): c
        for c in ([x.strip() for x in line.split("|")[1:-1]] for line in table.splitlines()[2:])
    }
    claim = "gp-homo and gp-hetero perform similarly"
    paper = cells[("pendulum", f"{claim} (the paper's)", "end")]
    assert paper[5:] == ["paired, two-sided", "0.002", "0.0039", "differ: gp-homo ahead"]
    variants = cells[
        ("pendulum", "gp-homo-map and gp-hetero-map perform similarly (variants)", "end")
    ]
    assert variants[8] == "no difference shown"
    panda = cells[("panda_reach", f"{claim} (the paper's pair)", "end")]
    assert panda[8] == "no difference shown (p < 0.05 is out of reach of 3 vs 3 seeds)"


def test_the_report_has_the_similarity_section_only_where_both_methods_ran() -> None:
    cells = _cells()
    text = stats.report(_rows(cells), resamples=200)
    assert '## "BO homo and BO hetero perform similarly"' in text
    assert "gp-homo and gp-hetero perform similarly (the paper's)" in text
    without = {k: v for k, v in cells.items() if k[1] in ("gp-homo", "gp-homo-map")}
    assert "perform similarly" not in stats.report(_rows(without), resamples=200)
