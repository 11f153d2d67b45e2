"""How sure is a ranking of optimisers? Bootstrap their mean regrets from the per-seed JSON.

Run from the repository root on the ``.json`` files that :mod:`benchmarks.optimisers`
writes (rows of several files are merged)::

    .venv/bin/python -m benchmarks.compare_regrets \\
        benchmarks/results/optimisers/optimisers_hetero_branin_40.json --reference gp-hetero

For one problem at a time, it prints each method's mean regret with its standard error
and median, sorted by the mean, and the share of bootstrap resamples (seeds drawn with
replacement, independently per method) in which the reference method's mean regret is
the lower one: near 0.5 the two are not told apart by these seeds. Regrets are heavy-
tailed (a few runs keep a lucky point far from the optimum), so it also prints the
one-sided p-value of a Mann-Whitney U test that the reference's regrets tend to be the
lower ones, which ranks the seeds and is not moved by a few large values.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy.stats import mannwhitneyu


def compare(
    regrets: dict[str, np.ndarray], reference: str, resamples: int = 20_000, seed: int = 0
) -> str:
    """A markdown table of ``regrets`` (method -> per-seed regrets) against ``reference``."""
    if reference not in regrets:
        raise ValueError(f"reference {reference!r} is not among {sorted(regrets)}")
    rng = np.random.default_rng(seed)

    def means(values: np.ndarray) -> np.ndarray:
        draws = rng.integers(0, len(values), (resamples, len(values)))
        return values[draws].mean(axis=1)

    reference_means = means(regrets[reference])
    lines = [
        f"| method | seeds | regret mean ± s.e. | median | P({reference} has the lower mean) "
        f"| rank test p ({reference} lower) |",
        "|---|---|---|---|---|---|",
    ]
    for method, values in sorted(regrets.items(), key=lambda item: item[1].mean()):
        se = values.std(ddof=1) / np.sqrt(len(values)) if len(values) > 1 else float("nan")
        if method == reference:
            share = rank_p = "—"
        else:
            share = f"{np.mean(reference_means < means(values)):.2f}"
            p = mannwhitneyu(regrets[reference], values, alternative="less").pvalue
            rank_p = f"{p:.2g}"
        lines.append(
            f"| {method} | {len(values)} | {values.mean():.3f} ± {se:.3f} | "
            f"{np.median(values):.3f} | {share} | {rank_p} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "results", type=Path, nargs="+", help=".json files written by benchmarks.optimisers"
    )
    parser.add_argument("--reference", required=True, help="the method the others are set against")
    parser.add_argument("--problem", help="which problem (needed when the file holds several)")
    args = parser.parse_args()

    rows = [row for path in args.results for row in json.loads(path.read_text())]
    problems = sorted({row["problem"] for row in rows})
    problem = args.problem or (problems[0] if len(problems) == 1 else None)
    if problem not in problems:
        parser.error(f"--problem must be one of {problems}")
    regrets: dict[str, np.ndarray] = {}
    for row in rows:
        if row["problem"] == problem:
            if row["method"] in regrets:
                parser.error(f"{row['method']} on {problem} appears in more than one row")
            regrets[row["method"]] = np.asarray(row["regrets"])
    print(f"{problem}, {', '.join(map(str, args.results))}:\n")
    print(compare(regrets, args.reference))


if __name__ == "__main__":
    main()
