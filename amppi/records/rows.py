"""Results on disk: one CSV per (system, method, seed) cell, merged into ``results.csv``.

Every file is written atomically (:mod:`amppi.records.atomic`). A cell file that exists
and validates is finished; resume skips it. Beside each cell's CSV, ``seed<k>.json``
records the settings it was computed under (written first: a CSV without it predates the
records and is refused). A cell file that does not validate raises :class:`ResultsError`
naming the file and what is wrong, and is never dropped silently.

Columns: system, method, seed, iteration, batch_index, g (the mean episode return),
g_std (the std of the episode returns), x (the unit-cube point, JSON list), phi and psi
(JSON objects of the named values), nonfinite_rollouts, kept_plan_steps, elapsed_s
(run seconds, compilation excluded and summed over the processes of a resumed run,
when this iteration finished; lock-step methods and vmapped seeds share it).

A row is one evaluation. With ``--batch 1`` (Algorithm 3) there is one per iteration
and ``batch_index`` is 0; with ``--batch q`` an iteration after the initial design has
``q`` rows, ``batch_index`` ``0..q-1`` (:func:`row_index`). Files written before
``batch_index`` existed (:data:`LEGACY_COLUMNS`) are read with ``batch_index`` 0.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterable, Sequence
from pathlib import Path

from amppi.records.atomic import write_atomic

__all__ = [
    "COLUMNS",
    "ResultsError",
    "cell_path",
    "merge_cells",
    "read_cell",
    "read_results",
    "read_settings",
    "row_index",
    "settings_path",
    "to_csv",
    "write_cell",
]

#: The columns of ``results.csv`` and of every cell's CSV, in order.
COLUMNS = (
    "system",
    "method",
    "seed",
    "iteration",
    "batch_index",
    "g",
    "g_std",
    "x",
    "phi",
    "psi",
    "nonfinite_rollouts",
    "kept_plan_steps",
    "elapsed_s",
)
#: The columns of files written before ``batch_index`` existed (one row per iteration).
LEGACY_COLUMNS = tuple(c for c in COLUMNS if c != "batch_index")


class ResultsError(RuntimeError):
    """A results file is truncated, corrupt or inconsistent with the sweep."""


def cell_path(out_dir: Path, system: str, method: str, seed: int) -> Path:
    """Where a (system, method, seed) cell's CSV lives in a sweep's folder."""
    return out_dir / "cells" / system / method / f"seed{seed}.csv"


def settings_path(cell: Path) -> Path:
    """The JSON record of the settings a cell was computed under, beside its CSV."""
    return cell.with_suffix(".json")


def row_index(iterations: int, design: int = 0, batch: int = 1) -> list[tuple[int, int]]:
    """``(iteration, batch_index)`` of each row of a cell, in order: the ``design`` rows
    (one per iteration), then ``batch`` per iteration up to ``iterations``."""
    first = [(t, 0) for t in range(min(design, iterations))] if batch != 1 else []
    return first + [(t, j) for t in range(len(first), iterations) for j in range(batch)]


def to_csv(rows: Iterable[dict]) -> str:
    """``rows`` as the text of a results CSV (:data:`COLUMNS`; ``x``, ``phi`` and ``psi``
    JSON-encoded where they are not strings yet; ``batch_index`` 0 where absent)."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow(
            {
                k: v if isinstance(v, str | int | float) else json.dumps(v)
                for k, v in {"batch_index": 0, **row}.items()
            }
        )
    return buffer.getvalue()


def write_cell(path: Path, rows: Sequence[dict], settings: dict) -> None:
    """Write a finished cell: its settings record first, then its rows (which finish it)."""
    write_atomic(settings_path(path), json.dumps(settings, indent=1, sort_keys=True) + "\n")
    write_atomic(path, to_csv(rows))


def read_settings(cell: Path) -> dict:
    """The settings record of a finished cell; :class:`ResultsError` if missing or corrupt."""
    path = settings_path(cell)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise ResultsError(
            f"{cell}: no settings record ({path.name}), so what it was computed under is "
            "unknown (it predates settings records); delete it to recompute it, or use "
            "another --out"
        ) from None
    except (OSError, UnicodeDecodeError, ValueError) as error:
        raise ResultsError(f"{path}: cannot be read ({error}); delete it and {cell.name}") from None


def _parse_row(path: Path, line: int, raw: dict) -> dict:
    try:
        row = dict(raw)
        row["seed"] = int(raw["seed"])
        row["iteration"] = int(raw["iteration"])
        row["batch_index"] = int(raw.get("batch_index", 0))
        for field in ("g", "g_std", "elapsed_s"):
            row[field] = float(raw[field])
        for field in ("nonfinite_rollouts", "kept_plan_steps"):
            row[field] = int(raw[field])
        row["x"] = json.loads(raw["x"])
        row["phi"] = json.loads(raw["phi"])
        row["psi"] = json.loads(raw["psi"])
    except (TypeError, ValueError, KeyError) as error:
        raise ResultsError(f"{path}: line {line} is corrupt ({error}): {raw}") from None
    return row


def read_rows(path: Path) -> list[dict]:
    """Parse a results CSV, raising :class:`ResultsError` on any malformed content."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise ResultsError(f"{path}: cannot be read ({error})") from None
    if not text.endswith("\n"):
        raise ResultsError(f"{path}: truncated (no final newline); delete it to rerun")
    reader = csv.DictReader(io.StringIO(text))
    if tuple(reader.fieldnames or ()) not in (COLUMNS, LEGACY_COLUMNS):
        raise ResultsError(
            f"{path}: unexpected header {reader.fieldnames!r}; expected {list(COLUMNS)}"
        )
    rows = []
    for line, raw in enumerate(reader, start=2):
        if None in raw or any(v is None for v in raw.values()):
            raise ResultsError(f"{path}: line {line} has the wrong number of fields")
        rows.append(_parse_row(path, line, raw))
    return rows


def read_cell(
    path: Path,
    system: str,
    method: str,
    seed: int,
    iterations: int,
    design: int = 0,
    batch: int = 1,
) -> list[dict]:
    """Read and validate a finished cell: its rows of iterations 0..n-1, as
    :func:`row_index` of ``(iterations, design, batch)`` orders them (one per iteration
    at ``batch`` 1)."""
    rows = read_rows(path)
    keys = {(r["system"], r["method"], r["seed"]) for r in rows}
    if keys != {(system, method, seed)}:
        raise ResultsError(
            f"{path}: holds rows of {sorted(keys)}, expected {(system, method, seed)}"
        )
    found = [(r["iteration"], r["batch_index"]) for r in rows]
    expected = row_index(iterations, design, batch)
    if found != expected and batch == 1:
        raise ResultsError(
            f"{path}: has iterations {[r['iteration'] for r in rows][:5]}... ({len(rows)} rows), "
            f"expected 0..{iterations - 1}; delete it (or pass the iterations it was run with)"
        )
    if found != expected:
        raise ResultsError(
            f"{path}: has (iteration, batch_index) {found[:5]}... ({len(rows)} rows), expected "
            f"{len(expected)}: a design of {design}, then {batch} per iteration up to "
            f"iteration {iterations - 1}; delete it (or pass the settings it was run with)"
        )
    return rows


def merge_cells(
    out_dir: Path,
    cells: Sequence[tuple[str, str, int]],
    iterations: int,
    design: int = 0,
    batch: int = 1,
) -> list[dict]:
    """Concatenate the given cells' rows into ``out_dir/results.csv`` (atomically);
    each cell as :func:`read_cell` checks it."""
    rows = []
    for system, method, seed in cells:
        path = cell_path(out_dir, system, method, seed)
        rows.extend(read_cell(path, system, method, seed, iterations, design, batch))
    write_atomic(out_dir / "results.csv", to_csv(rows))
    return rows


def read_results(path: Path) -> list[dict]:
    """Read a merged results file (for plots and analysis)."""
    return read_rows(path)
