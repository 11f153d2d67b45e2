"""Files written whole or not at all: a temporary file in the same folder, fsync, rename.

An interrupted writer leaves the old file or the new one, never half of one
(``os.replace`` is atomic within a file system); the new file gets the permissions of
any new file (``0666`` less the umask). What a killed writer leaves behind is a
temporary file named ``.tmp-*``, which :func:`remove_stale_temporaries` deletes.
Text (:func:`write_atomic`), bytes (:func:`write_atomic_bytes`) and matplotlib figures
(:func:`write_atomic_figure`, rendered in memory first) all go through the same rename.
"""

from __future__ import annotations

import io
import os
import tempfile
from pathlib import Path
from typing import Any

__all__ = [
    "TEMP_PREFIX",
    "remove_stale_temporaries",
    "write_atomic",
    "write_atomic_bytes",
    "write_atomic_figure",
]

#: The name prefix of a temporary file not yet renamed into place.
TEMP_PREFIX = ".tmp-"


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename."""
    write_atomic_bytes(path, text.encode())


def _umask() -> int:
    """The process's umask: from ``/proc/self/status`` where Linux gives it (reading it
    there changes nothing), else by setting it and putting it back."""
    try:
        with open("/proc/self/status") as f:
            return next(int(line.split()[1], 8) for line in f if line.startswith("Umask:"))
    except (OSError, StopIteration, ValueError, IndexError):
        mask = os.umask(0o022)
        os.umask(mask)
        return mask


def write_atomic_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file, fsync and a rename.

    The file gets ``0666 & ~umask``, as ``open(path, "w")`` would give it (the
    temporary file is created ``0600``).
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=TEMP_PREFIX, dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_atomic_figure(path: Path, figure: Any, **options: Any) -> None:
    """Write a matplotlib ``figure`` to ``path`` whole or not at all.

    The figure is rendered in memory (``figure.savefig``), then written by
    :func:`write_atomic_bytes`, so a full disk or a kill leaves the previous file (or
    none), never a truncated image.

    Args:
        path: the image file; its suffix names the format (``.png``, ``.pdf``, ``.svg``,
            ...) unless ``options`` gives ``format``.
        figure: anything with matplotlib's ``savefig(file, format=..., **options)``.
        **options: passed to ``savefig`` (``dpi``, ``bbox_inches``, ...).

    Raises:
        ValueError: matplotlib does not know the format (nothing is written).
        OSError: the folder cannot be written (the old file, if any, is kept).
    """
    path = Path(path)
    options.setdefault("format", path.suffix.lstrip(".") or None)
    buffer = io.BytesIO()
    figure.savefig(buffer, **options)
    write_atomic_bytes(path, buffer.getvalue())


def remove_stale_temporaries(root: Path) -> int:
    """Delete temporary files left by a killed writer; returns how many."""
    stale = list(root.rglob(f"{TEMP_PREFIX}*")) if root.exists() else []
    for path in stale:
        path.unlink(missing_ok=True)
    return len(stale)
