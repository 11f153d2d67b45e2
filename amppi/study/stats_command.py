"""``python -m experiments.stats``: the statistics of sweep folders as one markdown file.

python -m experiments.stats results/pendulum results/panda_reach --out results/stats.md
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from amppi.analysis.stats.bootstrap import DEFAULT_LEVEL, DEFAULT_RESAMPLES
from amppi.analysis.stats.markdown import report
from amppi.analysis.stats.significance import DEFAULT_ALPHA
from amppi.records import atomic
from amppi.records import rows as result_rows
from amppi.study.programs import program

__all__ = ["main"]

DESCRIPTION = (
    "Figure 3's end point and area under the curve, with intervals, rank tests and "
    "the paper's claims."
)


def _initial_design_size(folder: Path) -> int | None:
    """The sweep's ``num_initial`` from its ``manifest.json`` (None if it has none)."""
    manifest = folder / "manifest.json"
    if not manifest.is_file():
        return None
    return json.loads(manifest.read_text()).get("config", {}).get("num_initial")


def main(argv: list[str] | None = None) -> None:
    """The command line (``python -m experiments.stats --help``)."""
    """The command line (``python -m experiments.stats --help``)."""
    from amppi.study.report import add_without_argument, read_sweeps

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
        designs = {_initial_design_size(folder) for folder in args.sweeps} - {None}
        first_ask = max(designs, default=None)
        text = report(rows, sources, args.resamples, args.seed, args.level, args.alpha, first_ask)
    except (result_rows.ResultsError, ValueError) as error:
        sys.exit(f"error: {error}")
    atomic.write_atomic(args.out, text)
    print(f"{len(rows)} rows; statistics in {args.out}", file=sys.stderr)
