"""``python -m experiments.report``: Figure 3, Table 2 and their statistics from sweeps' results.

Sweeps of different systems may use different settings (iterations, episode length)
and so live in different output folders; this merges their ``results.csv`` files and
writes ``figure3.png``, ``table2.md`` and ``stats.md`` (:func:`experiments.stats.report`:
end points and areas under the curves with bootstrap intervals, rank tests against the
best method, the paper's section 5.4 claims).

    python -m experiments.report results/pendulum results/panda_reach --out results

``--against evaluation`` draws Figure 3 against evaluations instead of iterations (they
differ for sweeps run with ``--batch Q``, which evaluate Q candidates per iteration).
"""

from __future__ import annotations

import argparse
import hashlib
import sys
from collections.abc import Sequence
from pathlib import Path

from experiments import plots, result_rows, stats

__all__ = ["OUTPUTS", "main", "read_sweeps", "source", "write_outputs"]

OUTPUTS = ("figure3.png", "table2.md", "stats.md")


def source(path: Path, rows: int) -> str:
    """How ``stats.md`` names a results file it read: its path, rows and SHA-256 prefix."""
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:12]
    return f"`{path}` ({rows} rows, sha256 {digest})"


def read_sweeps(folders: Sequence[Path]) -> tuple[list[dict], list[str]]:
    """The rows of every folder's ``results.csv``, and each file named by :func:`source`.

    Raises:
        ResultsError: a results file is missing or corrupt.
    """
    paths = [folder / "results.csv" for folder in folders]
    parts = [result_rows.read_results(path) for path in paths]
    sources = [source(path, len(part)) for path, part in zip(paths, parts, strict=True)]
    return [row for part in parts for row in part], sources


def write_outputs(
    rows: list[dict], out_dir: Path, sources: Sequence[str] = (), against: str = "iteration"
) -> None:
    """Write :data:`OUTPUTS` of ``rows`` into ``out_dir`` (the files atomically);
    Figure 3's x axis is ``against`` (:func:`experiments.plots.figure3`).

    Raises:
        ValueError: a (system, method, seed, iteration, batch_index) appears twice, or a
            cell's seeds hold different iterations (:func:`experiments.stats.seed_curves`).
    """
    table, text = plots.table2(rows), stats.report(rows, sources=sources)
    plots.figure3(rows, out_dir / "figure3.png", against=against)
    result_rows.write_atomic(out_dir / "table2.md", table)
    result_rows.write_atomic(out_dir / "stats.md", text)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m experiments.report", description=__doc__)
    parser.add_argument("sweeps", nargs="+", type=Path, help="sweep output folders")
    parser.add_argument("--out", type=Path, required=True, help=f"where {', '.join(OUTPUTS)} go")
    parser.add_argument(
        "--against",
        choices=stats.AGAINST,
        default="iteration",
        help="Figure 3's x axis: iterations (with --batch Q sweeps, each point over every "
        "evaluation up to that iteration) or evaluations (default: %(default)s)",
    )
    args = parser.parse_args(argv)
    try:
        rows, sources = read_sweeps(args.sweeps)
        keys = [
            (r["system"], r["method"], r["seed"], r["iteration"], r["batch_index"]) for r in rows
        ]
        if len(keys) != len(set(keys)):
            raise ValueError(
                "the sweeps overlap: a (system, method, seed, iteration) appears twice (to "
                "compare sweeps of other --batch, use python -m benchmarks.batch_sweeps)"
            )
        write_outputs(rows, args.out, sources, args.against)
    except (result_rows.ResultsError, ValueError) as error:
        sys.exit(f"error: {error}")
    print(f"{len(rows)} rows; {', '.join(OUTPUTS)} in {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
