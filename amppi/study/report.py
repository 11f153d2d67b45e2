"""``python -m experiments.report``: Figure 3, Table 2 and their statistics from sweeps' results.

Sweeps of different systems may use different settings (iterations, episode length)
and so live in different output folders; this merges their ``results.csv`` files and
writes ``figure3.png``, ``table2.md`` and ``stats.md`` (:func:`amppi.analysis.stats.report`:
end points and areas under the curves with bootstrap intervals, rank tests against the
best method, the paper's section 5.4 claims).

    python -m experiments.report results/pendulum results/panda_reach --out results

``--against evaluation`` draws Figure 3 against evaluations instead of iterations (they
differ for sweeps run with ``--batch Q``, which evaluate Q candidates per iteration).
``--without FOLDER=METHODS`` leaves those methods' rows of one folder out, so that a
method rerun in another folder (e.g. GP-BO under the paper's protocol) replaces them.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import importlib
import json
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

from amppi.analysis import plots, stats
from amppi.records import atomic
from amppi.records import rows as result_rows
from amppi.study.programs import program

__all__ = [
    "OUTPUTS",
    "add_without_argument",
    "first_ask",
    "main",
    "read_sweeps",
    "source",
    "write_outputs",
]

#: The files :func:`write_outputs` writes.
OUTPUTS = ("figure3.png", "table2.md", "stats.md")
#: What drawing the figure and testing the claims import (about 1-2 s on 2 cores), which
#: :func:`import_in_background` loads while a sweep's groups run.
REPORT_IMPORTS = ("scipy.stats", "matplotlib.figure", "matplotlib.backends.backend_agg")


def import_in_background(modules: Sequence[str] = REPORT_IMPORTS) -> threading.Thread:
    """A started daemon thread that imports ``modules``, so that :func:`write_outputs`
    finds them loaded: a sweep's programs run outside Python's lock meanwhile. An import
    that fails there is left to fail where the report needs it."""

    def load() -> None:
        for name in modules:
            with contextlib.suppress(Exception):
                importlib.import_module(name)

    thread = threading.Thread(target=load, name="report-imports", daemon=True)
    thread.start()
    return thread


def source(path: Path, rows: int, without: Sequence[str] = ()) -> str:
    """How ``stats.md`` names a results file it read: its path, rows and SHA-256 prefix
    (and the methods left out of it)."""
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:12]
    left_out = f", without {', '.join(sorted(without))}" if without else ""
    return f"`{path}` ({rows} rows, sha256 {digest}{left_out})"


def _without(text: str) -> tuple[Path, frozenset[str]]:
    folder, sep, methods = text.rpartition("=")
    names = frozenset(m for m in methods.split(",") if m)
    if not (sep and folder and names):
        raise argparse.ArgumentTypeError(f"expected FOLDER=METHOD[,METHOD...], got {text!r}")
    return Path(folder), names


def add_without_argument(parser: argparse.ArgumentParser) -> None:
    """``--without FOLDER=METHODS`` (repeatable): the ``without`` of :func:`read_sweeps`."""
    parser.add_argument(
        "--without",
        type=_without,
        action="append",
        default=[],
        metavar="FOLDER=METHOD[,METHOD...]",
        help="leave these methods' rows of that sweep folder out (repeatable), e.g. when "
        "another folder reruns them",
    )


def read_sweeps(
    folders: Sequence[Path], without: Sequence[tuple[Path, frozenset[str]]] = ()
) -> tuple[list[dict], list[str]]:
    """The rows of every folder's ``results.csv``, and each file named by :func:`source`.

    Args:
        folders: sweep folders.
        without: ``(folder, methods)`` pairs: those methods' rows of that folder are left
            out (the folder as given among ``folders``).

    Raises:
        ResultsError: a results file is missing or corrupt.
        ValueError: a ``without`` folder is not among ``folders``, or names a method
            that folder does not hold.
    """
    dropped: dict[Path, set[str]] = {}
    resolved = {folder.resolve(): folder for folder in folders}
    for folder, methods in without:
        if folder.resolve() not in resolved:
            raise ValueError(f"--without {folder}: not one of the sweep folders given")
        dropped.setdefault(folder.resolve(), set()).update(methods)
    rows, sources = [], []
    for folder in folders:
        path = folder / "results.csv"
        part = result_rows.read_results(path)
        left_out = dropped.get(folder.resolve(), set())
        unknown = left_out - {r["method"] for r in part}
        if unknown:
            raise ValueError(f"--without {folder}: it holds no {', '.join(sorted(unknown))}")
        kept = [r for r in part if r["method"] not in left_out]
        sources.append(source(path, len(kept), sorted(left_out)))
        rows.extend(kept)
    return rows, sources


def first_ask(folders: Sequence[Path]) -> int | None:
    """The first iteration the optimisers chose, after the shared initial design: the
    largest ``num_initial`` in the folders' ``manifest.json`` (None where none has one)."""
    designs = set()
    for folder in folders:
        manifest = folder / "manifest.json"
        if manifest.is_file():
            designs.add(json.loads(manifest.read_text()).get("config", {}).get("num_initial"))
    return max(designs - {None}, default=None)


def write_outputs(
    rows: list[dict],
    out_dir: Path,
    sources: Sequence[str] = (),
    against: str = "iteration",
    first_ask: int | None = None,
) -> None:
    """Write :data:`OUTPUTS` of ``rows`` into ``out_dir`` (the files atomically);
    Figure 3's x axis is ``against`` (:func:`amppi.analysis.plots.draw_figure3`);
    ``stats.md`` gives the asks at the bounds from iteration ``first_ask`` on (none if None).

    Raises:
        ValueError: a (system, method, seed, iteration, batch_index) appears twice, or a
            cell's seeds hold different iterations (:func:`amppi.analysis.stats.seed_curves`).
    """
    table = plots.table2(rows)
    text = stats.report(rows, sources=sources, first_ask=first_ask)
    figure = plots.draw_figure3(rows, against=against)
    atomic.write_atomic_figure(out_dir / "figure3.png", figure, dpi=120)
    atomic.write_atomic(out_dir / "table2.md", table)
    atomic.write_atomic(out_dir / "stats.md", text)


def main(argv: list[str] | None = None) -> None:
    """The command line (``python -m experiments.report --help``)."""
    parser = argparse.ArgumentParser(prog=program("report"), description=__doc__)
    parser.add_argument("sweeps", nargs="+", type=Path, help="sweep output folders")
    parser.add_argument("--out", type=Path, required=True, help=f"where {', '.join(OUTPUTS)} go")
    parser.add_argument(
        "--against",
        choices=stats.AGAINST,
        default="iteration",
        help="Figure 3's x axis: iterations (with --batch Q sweeps, each point over every "
        "evaluation up to that iteration) or evaluations (default: %(default)s)",
    )
    add_without_argument(parser)
    args = parser.parse_args(argv)
    try:
        rows, sources = read_sweeps(args.sweeps, args.without)
        keys = [
            (r["system"], r["method"], r["seed"], r["iteration"], r["batch_index"]) for r in rows
        ]
        if len(keys) != len(set(keys)):
            raise ValueError(
                "the sweeps overlap: a (system, method, seed, iteration) appears twice (to "
                "compare sweeps of other --batch, use python -m benchmarks.batch_sweeps)"
            )
        write_outputs(rows, args.out, sources, args.against, first_ask(args.sweeps))
    except (result_rows.ResultsError, ValueError) as error:
        sys.exit(f"error: {error}")
    print(f"{len(rows)} rows; {', '.join(OUTPUTS)} in {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
