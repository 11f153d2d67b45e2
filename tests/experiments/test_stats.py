"""Figure 3's statistics: curves, bootstrap intervals, rank tests, claims (amppi/analysis)."""

from __future__ import annotations

import csv
import json
import re
from dataclasses import replace

import numpy as np
import pytest

from amppi.analysis import stats
from amppi.records import rows as result_rows
from amppi.study import stats_command


def _rows(cells: dict[tuple[str, str], np.ndarray]) -> list[dict]:
    """Results rows (only the fields stats reads) from ``(system, method) -> (S, n)`` g."""
    return [
        {"system": system, "method": method, "seed": s, "iteration": t, "g": float(value)}
        for (system, method), g in cells.items()
        for s, seed_g in enumerate(np.atleast_2d(g))
        for t, value in enumerate(seed_g)
    ]


def _table(text: str) -> list[list[str]]:
    """The body rows of the first markdown table in ``text``, cells stripped."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("|"))
    end = next((i for i in range(start, len(lines)) if not lines[i].startswith("|")), len(lines))
    return [[c.strip() for c in line.split("|")[1:-1]] for line in lines[start + 2 : end]]


def test_end_point_and_area_equal_hand_computed_values_and_failed_g_is_left_out() -> None:
    g = np.array([[1.0, 3.0, 5.0], [np.nan, 2.0, 4.0], [np.nan, np.nan, np.nan]])
    cell = stats.seed_curves(_rows({("pendulum", "a"): g}))[("pendulum", "a")]
    np.testing.assert_array_equal(cell.seeds, [0, 1, 2])
    np.testing.assert_allclose(cell.curves[:2], [[1.0, 2.0, 3.0], [np.nan, 2.0, 3.0]])
    assert np.isnan(cell.curves[2]).all()
    np.testing.assert_allclose(stats.end_points(cell.curves), [3.0, 3.0, np.nan])
    np.testing.assert_allclose(stats.areas(cell.curves), [2.0, 2.5, np.nan])  # (2 + 3) / 2

    (summary,) = stats.rank_against_best(stats.seed_curves(_rows({("p", "a"): g})))["p"]
    assert (summary.seeds, summary.end.n, summary.end.failed) == (3, 2, 1)
    assert summary.end.mean == 3.0 and summary.auc.mean == 2.25
    assert summary.end.low == summary.end.high == 3.0  # both finite seeds end at 3
    assert _table(stats.markdown_table({"p": [summary]}))[0][2] == "3 (1 failed)"


def test_missing_or_duplicate_rows_are_refused() -> None:
    rows = _rows({("pendulum", "a"): np.ones((2, 3))})
    with pytest.raises(ValueError, match="seed 1 has 2 of iterations 0..2"):
        stats.seed_curves(rows[:-1])
    with pytest.raises(ValueError, match="appears twice"):
        stats.seed_curves([*rows, rows[0]])


def test_with_several_evaluations_per_iteration_the_curve_is_over_every_evaluation_so_far():
    # a design of one evaluation, then two per iteration: rows (0, 0), (1, 0), (1, 1), ...
    index = result_rows.row_index(3, design=1, batch=2)
    g = np.array([[1.0, 2.0, 6.0, 3.0, np.nan], [0.0, 0.0, 0.0, 0.0, 4.0]])
    rows = [
        {"system": "p", "method": "a", "seed": s, "iteration": t, "batch_index": j, "g": v}
        for s, seed_g in enumerate(g)
        for (t, j), v in zip(index, seed_g, strict=True)
    ]
    cell = stats.seed_curves(rows[::-1])[("p", "a")]  # in any order
    assert cell.batch == 2 and cell.iteration.tolist() == [0, 1, 1, 2, 2]
    np.testing.assert_array_equal(cell.g, g)
    np.testing.assert_allclose(cell.evaluation_curves[0], [1.0, 1.5, 3.0, 3.0, 3.0])
    np.testing.assert_allclose(cell.curves, [[1.0, 3.0, 3.0], [0.0, 0.0, 0.8]])
    mean, _, _ = stats.mean_curve_interval(cell, resamples=10, against="evaluation")
    assert mean.shape == (5,)
    assert "(q = 2)" in stats.report(rows, resamples=10)
    with pytest.raises(ValueError, match="seed 1 has 4 of the 5 evaluations of iterations 0..2"):
        stats.seed_curves(rows[:-1])
    with pytest.raises(ValueError, match="iteration 1 batch_index 1 appears twice"):
        stats.seed_curves([*rows, rows[2]])
    one = stats.seed_curves(_rows({("p", "a"): g}))[("p", "a")]  # no batch_index: one each
    assert one.batch == 1 and one.iteration is None
    np.testing.assert_array_equal(one.curves, one.evaluation_curves)


def test_the_interval_covers_the_true_mean_in_most_repetitions_and_narrows_with_seeds() -> None:
    rng = np.random.default_rng(0)
    true_mean, repetitions = 1.0, 200
    covered = {10: 0, 40: 0}
    width = {10: 0.0, 40: 0.0}
    for _ in range(repetitions):
        for n in covered:
            values = rng.normal(true_mean, 2.0, n)
            low, high = stats.bootstrap_interval(rng, values, resamples=1000)
            covered[n] += bool(low <= true_mean <= high)
            width[n] += (high - low) / repetitions
    # Nominal 0.95; the percentile bootstrap under-covers a little with 10 seeds.
    assert 0.85 <= covered[10] / repetitions <= 0.99
    assert 0.88 <= covered[40] / repetitions <= 0.99
    # Width ~ 1/sqrt(n): four times the seeds, about half the width.
    assert 0.4 < width[40] / width[10] < 0.6


def test_the_mean_curve_band_brackets_the_mean_and_is_deterministic() -> None:
    g = np.random.default_rng(3).normal(0.0, 1.0, (10, 20))
    cell = stats.seed_curves(_rows({("pendulum", "a"): g}))[("pendulum", "a")]
    mean, low, high = stats.mean_curve_interval(cell, resamples=500, seed=7)
    np.testing.assert_allclose(mean, cell.curves.mean(axis=0))
    assert mean.shape == low.shape == high.shape == (20,)
    assert np.all(low < mean) and np.all(mean < high)
    again = stats.mean_curve_interval(cell, resamples=500, seed=7)
    np.testing.assert_array_equal(again[1], low)
    assert not np.array_equal(stats.mean_curve_interval(cell, resamples=500, seed=8)[1], low)


def test_the_rank_test_separates_10_seeds_and_not_identical_distributions() -> None:
    rng = np.random.default_rng(1)
    good, bad = rng.normal(1.0, 0.3, 10), rng.normal(0.0, 0.3, 10)
    assert stats.rank_test_p(good, bad) <= 0.05
    assert stats.rank_test_p(bad, good) > 0.95
    assert stats.rank_test_p(bad, good, higher_is_better=False) <= 0.05  # regrets
    same_a, same_b = rng.normal(0.0, 1.0, 10), rng.normal(0.0, 1.0, 10)
    assert stats.rank_test_p(same_a, same_b) > 0.05
    assert stats.rank_test_p(same_a, same_a.copy()) > 0.05
    # Three seeds against three: completely separated still gives p = 0.05, never below.
    assert stats.min_attainable_p(3, 3) == pytest.approx(0.05)
    assert stats.rank_test_p(np.array([10.0, 11, 12]), np.array([0.0, 1, 2])) == pytest.approx(0.05)
    assert stats.min_attainable_p(10, 10) < 1e-5


def _separated(seeds: int = 10) -> dict[str, list[stats.CellStats]]:
    rng = np.random.default_rng(2)
    n = 8
    bore = rng.normal(-100.0, 5.0, (seeds, n))
    cells = {
        ("pendulum", "bore-mlp"): bore,
        ("pendulum", "gp-homo"): rng.normal(-200.0, 5.0, (seeds, n)),
        # tied: the same values a hair behind, paired with other seeds' (no seed-wise lead)
        ("pendulum", "tpe"): bore[::-1] - 0.01,
    }
    return stats.rank_against_best(stats.seed_curves(_rows(cells)), resamples=500)


def test_the_table_is_sorted_by_end_point_with_the_best_marked() -> None:
    ranked = _separated()
    text = stats.markdown_table(ranked)
    header = text.splitlines()[0]
    assert header == (
        "| system | method | seeds | end point mean [95 % CI] | AUC mean [95 % CI] "
        "| p vs best (end) | p vs best (AUC) | P(beats best) |"
    )
    body = _table(text)
    assert [row[1] for row in body] == ["**bore-mlp** (best)", "tpe", "gp-homo"]
    assert body[0][5:] == ["—", "—", "—"]
    means = []
    for row in body:
        match = re.fullmatch(r"(-?[\d.]+) \[(-?[\d.]+), (-?[\d.]+)\]", row[3])
        assert match, row[3]
        mean, low, high = map(float, match.groups())
        assert low <= mean <= high
        means.append(mean)
    assert means == sorted(means, reverse=True)
    assert float(body[2][5]) == pytest.approx(2.0**-10, rel=0.01)  # behind on every seed
    assert float(body[2][7]) == 0.0  # gp-homo far behind
    assert float(body[1][5]) > 0.05 and 0.1 < float(body[1][7]) < 0.9  # tpe tied


def test_a_claim_holds_is_reversed_or_is_not_shown() -> None:
    ranked = _separated()
    ahead = stats.claim(ranked, "pendulum", "bore-mlp", "gp-homo")
    assert ahead.verdict == "holds" and ahead.p == pytest.approx(2.0**-10)
    assert ahead.low < ahead.difference < ahead.high and ahead.low > 80
    assert ahead.rel_low > 0.4  # about +100 over |-200|
    assert stats.claim(ranked, "pendulum", "gp-homo", "bore-mlp", "auc").verdict == "reversed"
    assert stats.claim(ranked, "pendulum", "bore-mlp", "tpe").verdict == "not shown"
    with pytest.raises(ValueError, match="metric"):
        stats.claim(ranked, "pendulum", "bore-mlp", "tpe", metric="best")

    three = _separated(seeds=3)
    tiny = stats.claim(three, "pendulum", "bore-mlp", "gp-homo")
    assert tiny.paired  # a sweep's seeds are matched: Wilcoxon's floor 2^-3
    assert tiny.low > 0 and tiny.p == pytest.approx(0.125) and tiny.verdict == "not shown"
    assert "out of reach of 3 vs 3 seeds" in stats.claims_table([tiny])


def test_the_paper_claims_and_the_largest_gap_on_the_panda() -> None:
    rng = np.random.default_rng(4)
    cells = {}
    for system, gap in (("pendulum", 10.0), ("panda_reach", 100.0)):
        for method, mean in (("bore-mlp", -1000.0 + gap), ("gp-homo", -1000.0), ("tpe", -1000.0)):
            cells[(system, method)] = rng.normal(mean, 3.0, (10, 5))
    ranked = stats.rank_against_best(stats.seed_curves(_rows(cells)), resamples=500)
    claims = stats.paper_claims(ranked, metrics=("end",))
    assert {(c.system, c.ahead, c.behind) for c in claims} == {
        (s, "bore-mlp", b) for s in ("pendulum", "panda_reach") for b in ("gp-homo", "tpe")
    }
    assert all(c.verdict == "holds" for c in claims)
    assert stats.largest_gap(claims) == [("bore-mlp", "gp-homo", "end", "holds")]
    assert stats.largest_gap(claims, system="pendulum") == [
        ("bore-mlp", "gp-homo", "end", "reversed: larger on panda_reach")
    ]


def test_the_paired_test_sees_a_seed_wise_lead_that_the_unpaired_test_misses() -> None:
    rng = np.random.default_rng(7)
    luck = rng.normal(0.0, 50.0, 10)  # each seed's own luck, shared by both methods
    lead = luck + 5.0 + rng.normal(0.0, 1.0, 10)
    assert stats.paired_test_p(lead, luck) == pytest.approx(2.0**-10)
    assert stats.rank_test_p(lead, luck) > 0.2
    assert stats.paired_test_p(luck, lead) > 0.99
    assert stats.paired_test_p(luck, lead, higher_is_better=False) == pytest.approx(2.0**-10)
    assert np.isnan(stats.paired_test_p(luck, luck.copy()))  # no non-zero difference
    with_failure = lead.copy()
    with_failure[0] = np.nan  # the pair is left out: 9 pairs
    assert stats.paired_test_p(with_failure, luck) == pytest.approx(2.0**-9)
    with pytest.raises(ValueError, match="paired"):
        stats.paired_test_p(lead, luck[:5])


def test_holm_adjusts_a_family_step_down_and_keeps_its_order() -> None:
    p = np.array([0.01, 0.04, 0.03, 0.005, np.nan])
    adjusted = stats.holm_adjust(p)
    np.testing.assert_allclose(adjusted[:4], [0.03, 0.06, 0.06, 0.02])
    assert np.isnan(adjusted[4])
    assert stats.holm_adjust(np.array([0.2, 0.9])).tolist() == [0.4, 0.9]  # m p, then monotone
    assert stats.holm_adjust(np.array([0.6, 0.7])).tolist() == [1.0, 1.0]


def test_sixteen_claims_are_one_family_and_the_verdict_uses_the_adjusted_p() -> None:
    rng = np.random.default_rng(8)
    methods = ("bore-mlp", "bore-rf", "gp-homo", "gp-hetero", "tpe", "cmaes")
    cells = {
        ("pendulum", m): rng.normal(-100.0 - 10.0 * i, 3.0, (10, 5)) for i, m in enumerate(methods)
    }
    ranked = stats.rank_against_best(stats.seed_curves(_rows(cells)), resamples=500)
    claims = stats.paper_claims(ranked)
    assert len(claims) == 16  # 2 BORE x 4 behind x 2 metrics
    np.testing.assert_allclose(
        [c.p_adjusted for c in claims], stats.holm_adjust(np.array([c.p for c in claims]))
    )
    assert all(c.paired for c in claims)

    # A lead that holds alone (p 0.02) is not shown among 16 such; a p of 0.001 still is.
    alone = replace(claims[0], p=0.02, p_adjusted=0.02)
    assert alone.low > 0 and alone.verdict == "holds"
    family = stats.adjust_family([alone] * 15 + [replace(alone, p=0.001)])
    assert [c.verdict for c in family] == ["not shown"] * 15 + ["holds"]
    assert family[0].p_adjusted == pytest.approx(0.3) and family[0].p == 0.02
    assert family[-1].p_adjusted == pytest.approx(0.016)
    table = stats.claims_table(family)
    assert "| test | p | Holm p | verdict |" in table.splitlines()[0]
    assert "| paired | 0.02 | 0.3 | not shown |" in table


def test_a_cells_interval_does_not_depend_on_the_other_cells() -> None:
    g = np.random.default_rng(5).normal(0.0, 1.0, (5, 4))
    alone = stats.rank_against_best(stats.seed_curves(_rows({("s", "a"): g})), resamples=300)
    more = stats.rank_against_best(
        stats.seed_curves(_rows({("s", "a"): g, ("s", "b"): g + 1.0})), resamples=300
    )
    (a_alone,) = alone["s"]
    (a_more,) = [c for c in more["s"] if c.method == "a"]
    assert (a_alone.end.low, a_alone.end.high) == (a_more.end.low, a_more.end.high)


def test_the_command_line_writes_the_table_and_the_claims(tmp_path) -> None:
    rng = np.random.default_rng(6)
    run = tmp_path / "run"
    run.mkdir()
    with (run / "results.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=result_rows.COLUMNS, lineterminator="\n")
        writer.writeheader()
        for method, mean in (("bore-mlp", -100.0), ("gp-homo", -150.0)):
            for seed in range(3):
                for iteration in range(4):
                    g = float("nan") if (method, seed, iteration) == ("gp-homo", 0, 0) else mean
                    writer.writerow(
                        {
                            "system": "pendulum",
                            "method": method,
                            "seed": seed,
                            "iteration": iteration,
                            "batch_index": 0,
                            "g": g + rng.normal(0.0, 1.0),
                            "g_std": 1.0,
                            "x": json.dumps([0.5]),
                            "phi": json.dumps({"temperature": 0.1}),
                            "psi": json.dumps({"length_mean": 1.0}),
                            "nonfinite_rollouts": 0,
                            "kept_plan_steps": 0,
                            "elapsed_s": 1.0,
                        }
                    )
    out = tmp_path / "stats.md"
    stats_command.main([str(run), "--out", str(out), "--resamples", "200"])
    text = out.read_text()
    assert "results.csv` (24 rows, sha256 " in text
    assert "3 seeds: 0.12" in text
    body = _table(text)
    assert [row[1] for row in body] == ["**bore-mlp** (best)", "gp-homo"]
    assert body[1][5] == "0.12"  # paired: ahead on all 3 seeds
    assert "| pendulum | bore-mlp ahead of gp-homo | end | 3 vs 3 |" in text
    assert "## The paper's section 5.4 claims" in text
    assert "largest gap" not in text  # one system: nothing to compare the Panda's gap with
    assert "## Final choices" not in text  # the folder has no final_choice.csv

    with (run / "final_choice.csv").open("w", newline="") as f:
        f.write("system,choice,method,seed,x,g_observed,g_fresh,g_fresh_std,episodes\n")
        for method, g in (("bore-mlp", -200.0), ("gp-homo", -210.0), ("tpe", -300.0)):
            for seed in range(3):
                f.write(f"pendulum,best_observed,{method},{seed},[0.5],{g},{g - seed},1.0,10\n")
    stats_command.main([str(run), "--out", str(out), "--resamples", "200"])
    text = out.read_text()
    assert "final_choice.csv` (9 rows, sha256 " in text
    section = text[text.index("## Final choices") :]
    assert "| pendulum | best_observed | **bore-mlp** (best) | 3 |" in section
    assert "| gp-homo | 3 | -211.0 | 10.0 [10.0, 10.0] | 0.12 | 0.25 | not shown |" in section
    assert "| tpe | 3 | -301.0 | 100.0 [100.0, 100.0] | 0.12 | 0.25 | not shown |" in section
    rows, (name,) = stats_command.read_final_choices([run], [(run, frozenset({"tpe"}))])
    assert {r["method"] for r in rows} == {"bore-mlp", "gp-homo"} and "without tpe)" in name
    with pytest.raises(SystemExit, match="error: .*results.csv"):
        stats_command.main([str(tmp_path / "missing"), "--out", str(out)])


def test_the_boundary_share_counts_asks_at_each_bound_after_the_design() -> None:
    def row(method, iteration, x, noise_std=1.0):
        return {
            "system": "panda_reach",
            "method": method,
            "seed": 0,
            "iteration": iteration,
            "x": x,
            "phi": {"temperature": x[0], "noise_std": noise_std},  # noise_std held fixed
            "psi": {"box_x_mean": x[1]},
        }

    rows = [row("bore-mlp", 0, [0.0, 0.0]), row("tpe", 0, [0.0, 0.0])]  # the shared design
    rows += [row("bore-mlp", t, [0.004, 0.5 + 0.1 * t]) for t in (1, 2, 3)]
    rows += [row("bore-mlp", 4, [0.995, 0.5])]
    rows += [row("tpe", t, [0.5, 0.5]) for t in (1, 2, 3, 4)]
    bore, tpe = stats.boundary_shares(rows, first_ask=1)
    assert bore.dimensions == ("temperature", "box_x_mean") and bore.asks == 4
    np.testing.assert_allclose(bore.low, [0.75, 0.0])
    np.testing.assert_allclose(bore.high, [0.25, 0.0])
    np.testing.assert_allclose(bore.either, [1.0, 0.0])
    np.testing.assert_allclose(tpe.either, [0.0, 0.0])
    table = stats.boundary_table([bore, tpe])
    assert "| bore-mlp | 4 | 75 % / 25 % | 0 % / 0 % |" in table
    with pytest.raises(ValueError, match="tolerance"):
        stats.boundary_shares(rows, first_ask=1, tolerance=0.5)
