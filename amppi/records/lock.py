"""One writer per run folder: an exclusive OS file lock on ``FOLDER/.lock``.

The lock is ``flock`` on an open file, so the operating system releases it when its
process ends in any way (``kill -9`` included): a dead run never leaves a stale lock.
The file holds the holder's pid, host, start time and command, which a refused
writer's message names. The file itself is never deleted (deleting a lock file while
another process waits on it would let two processes hold "the" lock).

While a folder is held, whatever temporary files it holds were left by writers that
died (every writer of a run folder holds its lock), so cleaning them up is safe.
"""

from __future__ import annotations

import contextlib
import datetime
import fcntl
import json
import os
import socket
import sys
from collections.abc import Iterator
from pathlib import Path

__all__ = ["LOCK_NAME", "FolderLocked", "hold"]

#: The lock file's name inside a run folder.
LOCK_NAME = ".lock"


class FolderLocked(RuntimeError):
    """Another live process writes into this run folder.

    Attributes:
        folder: the run folder.
        holder: who holds it, as its lock file says: ``"pid P on HOST since START
            (COMMAND)"``, or ``"another process"`` where the file does not say.
    """

    def __init__(self, folder: Path | str, holder: str):
        self.folder, self.holder = Path(folder), holder
        super().__init__(
            f"{folder} is being written by {holder}: wait for it to finish, "
            "or write into another folder"
        )

    def __reduce__(self):
        return type(self), (self.folder, self.holder)


def _holder(handle) -> str:
    """Who holds the lock, as the lock file says (or that it does not say)."""
    handle.seek(0)
    try:
        info = json.loads(handle.read() or "{}")
    except json.JSONDecodeError:
        info = {}
    if "pid" not in info:
        return "another process"
    return (
        f"pid {info['pid']} on {info.get('host', '?')} since {info.get('started', '?')} "
        f"({info.get('command', '?')})"
    )


@contextlib.contextmanager
def hold(folder: Path | str) -> Iterator[Path]:
    """Hold ``folder``'s lock for the ``with`` block (the folder is made if missing).

    Yields:
        The lock file's path.

    Raises:
        FolderLocked: another live process holds it; the message names that process.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    with open(path, "a+") as handle:
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise FolderLocked(folder, _holder(handle)) from None
        info = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]])[:300],
        }
        handle.seek(0)
        handle.truncate()
        handle.write(json.dumps(info) + "\n")
        handle.flush()
        try:
            yield path
        finally:
            fcntl.flock(handle.fileno(), fcntl.LOCK_UN)
