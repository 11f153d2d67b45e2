"""The sweep's checkpoints: one ``.npz`` file per group of cells, written atomically after
every chunk, in :mod:`amppi.outer_loop.checkpoint`'s format (which :func:`amppi.tune`'s
``out=`` shares)."""

from amppi.outer_loop.checkpoint import (
    FORMAT,
    CheckpointError,
    load,
    open_archive,
    read_manifest,
    read_member,
    save,
)

__all__ = [
    "FORMAT",
    "CheckpointError",
    "load",
    "open_archive",
    "read_manifest",
    "read_member",
    "save",
]
