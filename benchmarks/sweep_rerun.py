"""The README's default sweep end to end, cold and rerun warm, before and after a change.

Run from the repository root::

    .venv/bin/python -m benchmarks.sweep_rerun --before 647deb2 --rounds 3

``python -m experiments.sweep`` (pendulum, random and BORE-MLP, 2 seeds, 10 iterations)
runs from two source trees: *before*, the revision ``--before`` exported to a temporary
folder (``git archive``), and *after*, this checkout. Each round runs, per tree, *cold*
(``JAX_CACHE_DIR`` a fresh folder) then *warm* (a second process on the cache the cold
one left, the same command into a fresh ``--out``); the rounds alternate which tree goes
first. Wall s is the process's, from outside; compile s the sweep's closing line. Every
results.csv is compared with the first one in every column but ``elapsed_s``. The
machine and its load average are printed first; the table goes to stdout and ``--out``.
"""

from __future__ import annotations

import argparse
import csv
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _rows(path: Path) -> list[dict]:
    """``path``'s results.csv rows without ``elapsed_s``."""
    with open(path / "results.csv", newline="") as file:
        return [{k: v for k, v in row.items() if k != "elapsed_s"} for row in csv.DictReader(file)]


def timed_sweep(tree: Path, cache: Path, out: Path) -> tuple[float, float]:
    """``(wall s, compile s)`` of the default sweep run from ``tree`` into ``out``."""
    env = os.environ | {"JAX_CACHE_DIR": str(cache), "PYTHONPATH": str(tree)}
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "experiments.sweep", "--out", str(out)],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"the sweep from {tree} failed:\n{done.stderr[-2000:]}")
    found = re.findall(r"compile ([0-9.]+) s", done.stderr)
    return wall, float(found[-1]) if found else float("nan")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", required=True, help="the git revision to compare with")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--out", help="also append the table to this file")
    args = parser.parse_args(argv)

    from benchmarks.common import emit_table, machine

    print(machine(f"sweep_rerun --before {args.before}, load average {os.getloadavg()}"))
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        before = scratch / "before"
        before.mkdir()
        archive = subprocess.run(
            ["git", "archive", args.before], cwd=ROOT, capture_output=True, check=True
        )
        subprocess.run(["tar", "-x", "-C", str(before)], input=archive.stdout, check=True)
        trees = {"before": before, "after": ROOT}
        lines = [
            "| round | first | before cold | after cold | before warm | after warm "
            "| after / before cold | after / before warm | rows equal | load |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        reference, equal = None, True
        for r in range(1, args.rounds + 1):
            order = ["before", "after"] if r % 2 else ["after", "before"]
            times = {}
            for name in order:
                cache = scratch / f"cache-{name}-{r}"
                for kind in ("cold", "warm"):
                    out = scratch / f"out-{name}-{kind}-{r}"
                    times[name, kind] = timed_sweep(trees[name], cache, out)
                    rows = _rows(out)
                    reference = rows if reference is None else reference
                    equal &= rows == reference

            def cell(name: str, kind: str, times: dict = times) -> str:
                wall, compile_s = times[name, kind]
                return f"{wall:.1f} s ({compile_s:.1f})"

            ratio = {k: times["after", k][0] / times["before", k][0] for k in ("cold", "warm")}
            lines.append(
                f"| {r} | {order[0]} | {cell('before', 'cold')} | {cell('after', 'cold')} "
                f"| {cell('before', 'warm')} | {cell('after', 'warm')} | {ratio['cold']:.2f} "
                f"| {ratio['warm']:.2f} | {'yes' if equal else 'NO'} "
                f"| {os.getloadavg()[0]:.1f} |"
            )
            print(lines[-1], flush=True)
    emit_table(lines, args.out)


if __name__ == "__main__":
    main()
