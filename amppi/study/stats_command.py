"""``python -m experiments.stats``: the statistics of sweep folders as one markdown file.

python -m experiments.stats results/pendulum results/panda_reach --out results/stats.md
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections.abc import Sequence
from pathlib import Path

from amppi.analysis.stats.bootstrap import DEFAULT_LEVEL, DEFAULT_RESAMPLES
from amppi.analysis.stats.markdown import report
from amppi.analysis.stats.significance import DEFAULT_ALPHA
from amppi.records import atomic
from amppi.records import rows as result_rows
from amppi.study.programs import program

__all__ = ["main", "read_final_choices"]

DESCRIPTION = (
    "Figure 3's end point and area under the curve, with intervals, rank tests and "
    "the paper's claims; the final choices' comparisons where a folder has "
    "final_choice.csv."
)


def read_final_choices(
    folders: Sequence[Path], without: Sequence[tuple[Path, frozenset[str]]] = ()
) -> tuple[list[dict], list[str]]:
    """The rows of every folder's ``final_choice.csv`` that exists, and each file's name.

    Args:
        folders: sweep folders; one without ``final_choice.csv`` adds nothing.
        without: ``(folder, methods)`` as for the results (those methods' final choices
            of that folder are left out too).

    Returns:
        ``(rows, sources)``: rows with ``system``, ``choice``, ``method``, ``seed``
        (int) and ``g_fresh`` (float); each file named as
        :func:`amppi.study.report.source` names a results file.

    Raises:
        ValueError: a file lacks one of those columns.
    """
    from amppi.study.report import source

    dropped: dict[Path, set[str]] = {}
    for folder, methods in without:
        dropped.setdefault(folder.resolve(), set()).update(methods)
    rows, sources = [], []
    for folder in folders:
        path = folder / "final_choice.csv"
        if not path.is_file():
            continue
        with path.open(newline="") as f:
            part = list(csv.DictReader(f))
        needed = {"system", "method", "seed", "g_fresh"}
        if part and not needed <= set(part[0]):
            raise ValueError(f"{path}: lacks {', '.join(sorted(needed - set(part[0])))}")
        left_out = dropped.get(folder.resolve(), set())
        kept = [
            {
                "system": r["system"],
                "choice": r.get("choice") or "best_observed",
                "method": r["method"],
                "seed": int(r["seed"]),
                "g_fresh": float(r["g_fresh"]),
            }
            for r in part
            if r["method"] not in left_out
        ]
        sources.append(source(path, len(kept), sorted(left_out & {r["method"] for r in part})))
        rows.extend(kept)
    return rows, sources


def main(argv: list[str] | None = None) -> None:
    """The command line (``python -m experiments.stats --help``).

    Writes :func:`amppi.analysis.stats.report` of the folders' ``results.csv`` (and of
    their ``final_choice.csv`` where one exists, :func:`read_final_choices`) to ``--out``;
    exits with ``error: ...`` on a missing or corrupt file or a bad ``--without``.
    """
    from amppi.study.report import add_without_argument, first_ask, read_sweeps

    parser = argparse.ArgumentParser(prog=program("stats"), description=DESCRIPTION)
    parser.add_argument("sweeps", nargs="+", type=Path, help="sweep folders with results.csv")
    parser.add_argument("--out", type=Path, required=True, help="the markdown file to write")
    parser.add_argument("--resamples", type=int, default=DEFAULT_RESAMPLES)
    parser.add_argument("--seed", type=int, default=0, help="the bootstrap's seed")
    parser.add_argument("--level", type=float, default=DEFAULT_LEVEL, help="interval coverage")
    parser.add_argument("--alpha", type=float, default=DEFAULT_ALPHA, help="rank test level")
    add_without_argument(parser)
    args = parser.parse_args(argv)
    try:
        rows, sources = read_sweeps(args.sweeps, args.without)
        choices, choice_sources = read_final_choices(args.sweeps, args.without)
        text = report(
            rows,
            sources,
            args.resamples,
            args.seed,
            args.level,
            args.alpha,
            first_ask(args.sweeps),
            final_choices=choices,
            final_sources=choice_sources,
        )
    except (result_rows.ResultsError, ValueError) as error:
        sys.exit(f"error: {error}")
    atomic.write_atomic(args.out, text)
    print(f"{len(rows)} rows; statistics in {args.out}", file=sys.stderr)
