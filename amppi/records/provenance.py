"""What shapes a result, recorded beside it and compared before a resume reuses it.

A sweep's settings record (built by the sweep's ``resume.settings``) names everything
that changes the numbers of a (system, method, seed) cell: the system's Task fields
(Table 1 ranges, true theta, K, T, ...), the evaluation sizes actually used, the
iterations, the initial design, each method's options and random stream. A finished
cell keeps its record in a JSON file beside its CSV and a checkpoint in its manifest;
:func:`differences` names every field where a record and the current run disagree, so
a resume under other settings is refused with the fields named, not silently mixed.

The code is fingerprinted separately (:func:`code_fingerprint`, the SHA-256 of the
``amppi`` package's sources; :func:`code_record` adds the git revision): a checkpoint
resumed by other code would not continue the same run, so that is refused; a finished
cell made by other code is reported.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import numbers
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

import amppi
from amppi.records import host

__all__ = ["code_fingerprint", "code_record", "differences", "jsonable"]


def jsonable(value: Any) -> Any:
    """``value`` as JSON types: dataclasses and NamedTuples as objects, tuples as lists.

    A callable is its qualified name (never a ``repr`` with a memory address); anything
    else unknown is its ``repr``, so that a record always serialises.
    """
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, tuple) and hasattr(value, "_fields"):
        return {k: jsonable(v) for k, v in zip(value._fields, value, strict=True)}
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    if callable(value):
        return f"{getattr(value, '__module__', '?')}.{getattr(value, '__qualname__', '?')}"
    return repr(value)


@functools.cache
def code_fingerprint() -> str:
    """SHA-256 over the ``amppi`` package's ``.py`` files (relative path and bytes)."""
    root = Path(amppi.__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()


def code_record() -> dict:
    """The amppi sources' fingerprint and the checkout's git revision, each read once per
    process (:func:`amppi.records.host.git_revision`)."""
    return {"amppi_sha256": code_fingerprint(), "git": host.git_revision()}


_ABSENT = object()


def _show(value: Any) -> str:
    return json.dumps(value) if value is not _ABSENT else "(absent)"


def differences(recorded: Mapping, current: Mapping, prefix: str = "") -> list[str]:
    """Every field where two settings records differ, as ``"a.b: X there, Y now"``.

    Args:
        recorded: the record stored with a cell or checkpoint (JSON types).
        current: the record of the run that would resume it (made JSON-like by
            :func:`jsonable`; tuples compare equal to the stored lists).
        prefix: the dotted path of ``recorded`` inside a larger record.
    """
    current = jsonable(current)
    found = []
    for key in sorted(set(recorded) | set(current), key=str):
        there, now = recorded.get(key, _ABSENT), current.get(key, _ABSENT)
        path = f"{prefix}{key}"
        if isinstance(there, Mapping) and isinstance(now, Mapping):
            found.extend(differences(there, now, f"{path}."))
        elif there != now:
            found.append(f"{path}: {_show(there)} there, {_show(now)} now")
    return found
