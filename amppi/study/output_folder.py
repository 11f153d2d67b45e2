"""``--out`` checked before anything compiles: it can be made, written, and has room."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from amppi.records import rows as result_rows

__all__ = ["MIN_FREE_BYTES", "OutputFolderError", "check_output_folder"]

#: The free space :func:`check_output_folder` asks of ``--out``'s file system.
MIN_FREE_BYTES = 16 * 2**20


class OutputFolderError(result_rows.ResultsError):
    """``--out`` cannot be created or written, or its file system is (nearly) full."""


def check_output_folder(out_dir: Path) -> None:
    """Make ``out_dir`` (parents too) and write a file there, before any compute.

    The probe is an unnamed temporary file (``tempfile.TemporaryFile``), written and
    fsynced, so nothing is left behind.

    Raises:
        OutputFolderError: the folder cannot be made or written (the OS's reason
            named), or its file system has less than :data:`MIN_FREE_BYTES` free.
    """
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out_dir) as probe:
            probe.write(b"amppi")
            probe.flush()
            os.fsync(probe.fileno())
        free = shutil.disk_usage(out_dir).free
    except OSError as error:
        reason = error.strerror or type(error).__name__
        where = f" ({error.filename})" if error.filename not in (None, str(out_dir)) else ""
        raise OutputFolderError(
            f"--out {out_dir}: cannot be created or written: {reason}{where}; "
            "choose a folder you can write to"
        ) from None
    if free < MIN_FREE_BYTES:
        raise OutputFolderError(
            f"--out {out_dir}: only {free / 2**20:.1f} MiB free on its file system, a sweep "
            f"needs at least {MIN_FREE_BYTES // 2**20} MiB; free some space or choose another "
            "folder"
        )
