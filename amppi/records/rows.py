"""Results on disk: one CSV per (system, method, seed) cell, merged into ``results.csv``.

Every file is written atomically (:mod:`amppi.records.atomic`). A cell file that exists
and validates is finished; resume skips it. Beside each cell's CSV, ``seed<k>.json``
records the settings it was computed under and the sha256 of the CSV's bytes
(:data:`ROWS_SHA256`; written first: a CSV without it predates the records and is
refused). A cell file that does not validate, or whose bytes no longer match the
recorded sha256 (an edited g, a damaged file), raises :class:`ResultsError` naming the
file and what is wrong, and is never dropped silently.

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
import hashlib
import io
import json
from collections.abc import Iterable, Sequence
from pathlib import Path

from amppi.records.atomic import write_atomic

__all__ = [
    "COLUMNS",
    "ROWS_SHA256",
    "ResultsError",
    "cell_path",
    "check_rows_sha256",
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
#: The key of a cell's JSON that holds the sha256 (hex) of its CSV's bytes.
ROWS_SHA256 = "rows_sha256"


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
    """Write a finished cell: its record first, then its rows (which finish it).

    Args:
        path: the cell's CSV (:func:`cell_path`).
        rows: its rows (:func:`to_csv`).
        settings: the record written beside it (:func:`settings_path`), to which
            :data:`ROWS_SHA256`, the sha256 of the CSV's bytes, is added.
    """
    text = to_csv(rows)
    record = {**settings, ROWS_SHA256: hashlib.sha256(text.encode()).hexdigest()}
    write_atomic(settings_path(path), json.dumps(record, indent=1, sort_keys=True) + "\n")
    write_atomic(path, text)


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


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as error:
        raise ResultsError(f"{path}: cannot be read ({error})") from None


def read_rows(path: Path) -> list[dict]:
    """Parse a results CSV, raising :class:`ResultsError` on any malformed content."""
    return _parse_rows(path, _read_bytes(path))


def _parse_rows(path: Path, data: bytes) -> list[dict]:
    """The rows of the results CSV ``data`` read from ``path`` (named in errors)."""
    try:
        text = data.decode()
    except UnicodeDecodeError as error:
        raise ResultsError(f"{path}: cannot be read ({error})") from None
    text = text.replace("\r\n", "\n").replace("\r", "\n")  # universal newlines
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
    at ``batch`` 1).

    Raises:
        ResultsError: the CSV is truncated or malformed, holds other rows than
            expected, or its bytes differ from the sha256 its JSON records (an edited
            or damaged file; :func:`check_rows_sha256`).
    """
    data = _read_bytes(path)
    rows = _parse_rows(path, data)
    check_rows_sha256(path, data)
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


def check_rows_sha256(path: Path, data: bytes) -> None:
    """Check a cell's CSV bytes ``data`` against the sha256 its JSON records.

    A cell without a JSON, or whose JSON predates :data:`ROWS_SHA256`, is not checked
    (:func:`read_settings` refuses the former where settings matter).

    Raises:
        ResultsError: the JSON is unreadable, or the sha256 differs: one line naming the
            CSV and how to recompute it.
    """
    if not settings_path(path).exists():
        return
    record = read_settings(path)
    recorded = record.get(ROWS_SHA256) if isinstance(record, dict) else None
    found = hashlib.sha256(data).hexdigest()
    if recorded is not None and recorded != found:
        raise ResultsError(
            f"{path}: edited or damaged since it was written (its sha256 is {found[:12]}, "
            f"{settings_path(path).name} records {str(recorded)[:12]}); delete it and "
            f"{settings_path(path).name} to recompute the cell, or put the original back"
        )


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
