"""A chunked run's carry on disk: one ``.npz`` file, written atomically after every chunk.

The format of the sweep's checkpoints (one per group, ``amppi.study``) and of
:func:`amppi.tune`'s (``out=``); it lives here, beside the chunked run it resumes, so
that both can use it.

A checkpoint holds everything a chunked run (:func:`amppi.outer_loop.make_chunked_run`) needs
to go on from where it stopped, and the history so far:

- ``carry.<i>``: the leaves of the vmapped :class:`~amppi.outer_loop.RunCarry` (optimiser
  states, keys, iteration counter), in ``jax.tree.flatten`` order, seeds leading and
  unpadded. Typed PRNG keys are stored as their ``jax.random.key_data`` (uint32) and
  rebuilt with ``jax.random.wrap_key_data`` and the recorded implementation.
- ``history.<field>``: the :class:`~amppi.outer_loop.RunResult` of iterations ``0..k-1``,
  ``(seeds, methods, rows, ...)``, one row per evaluation (``rows`` = k with one
  candidate per iteration; the design's, then ``batch`` per iteration with ``--batch``);
  ``elapsed``: ``(k,)`` run seconds at which each iteration finished.
- ``manifest``: JSON (as bytes) with the settings that shaped the run (``batch``
  among them), the code fingerprint, ``iteration`` (= k), the leaves' paths, dtypes
  and shapes.

The arrays and the manifest are one file, written through a temporary file, fsync and
``os.replace`` (:func:`amppi.records.atomic.write_atomic_bytes`), so a kill leaves the
previous checkpoint or the new one, never a mix. A file that cannot be read back is a
:class:`CheckpointError` naming it, never a silent restart. Why not orbax-checkpoint
(installed with flax): its checkpoint is a folder of ~10 files through tensorstore,
0.34 s for a tiny tree here, and restoring still needs a template; the carry is a few
arrays of kilobytes on one host, which numpy's npz stores exactly in one atomic file.
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from amppi.outer_loop import RunResult
from amppi.records import atomic
from amppi.records import rows as result_rows

__all__ = [
    "FORMAT",
    "CheckpointError",
    "load",
    "open_archive",
    "read_manifest",
    "read_member",
    "save",
]

#: The checkpoint file's format version, refused when it differs.
FORMAT = 1
PyTree = Any


class CheckpointError(result_rows.ResultsError):
    """A checkpoint is unreadable, or does not belong to the run that would resume it."""


def _is_key(leaf) -> bool:
    return jnp.issubdtype(leaf.dtype, jax.dtypes.prng_key)


def save(
    path: Path, carry: PyTree, history: RunResult, elapsed: np.ndarray, manifest: dict
) -> None:
    """Write ``carry`` (host or device arrays), ``history`` and ``manifest`` atomically.

    Args:
        path: the ``.npz`` file.
        carry: the vmapped run carry, every leaf with the seeds leading.
        history: the :class:`~amppi.outer_loop.RunResult` so far, ``(seeds, methods, rows,
            ...)``, one row per evaluation.
        elapsed: ``(k,)`` seconds at which each of the ``k`` iterations finished.
        manifest: JSON-serialisable settings; ``leaves`` and ``format`` are added.
    """
    flat, _ = jax.tree_util.tree_flatten_with_path(carry)
    arrays, leaves = {}, []
    for i, (where, leaf) in enumerate(flat):
        key_impl = str(jax.random.key_impl(leaf)) if _is_key(leaf) else None
        data = np.asarray(jax.random.key_data(leaf) if key_impl else leaf)
        arrays[f"carry.{i}"] = data
        leaves.append(
            {
                "path": jax.tree_util.keystr(where),
                "key_impl": key_impl,
                "dtype": str(data.dtype),
                "shape": list(data.shape),
            }
        )
    for name in RunResult._fields:
        arrays[f"history.{name}"] = np.asarray(getattr(history, name))
    arrays["elapsed"] = np.asarray(elapsed, np.float64)
    text = json.dumps({**manifest, "format": FORMAT, "leaves": leaves}, default=str)
    arrays["manifest"] = np.frombuffer(text.encode(), np.uint8)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    atomic.write_atomic_bytes(path, buffer.getvalue())


#: How every ``.npz`` (a zip archive with at least one member) begins.
_ZIP_MAGIC = b"PK\x03\x04"
#: What each :class:`CheckpointError` on an unreadable file says to do.
_FIX = "delete it to restart from iteration 0"


def open_archive(path: Path, fix: str = _FIX):
    """The ``.npz`` archive at ``path`` as an open ``NpzFile``; ``fix`` ends each error.

    Raises:
        CheckpointError: the file cannot be read, is empty, is not an ``.npz`` archive
            (garbage, or another kind of file), or is a truncated or corrupt one; one
            line naming it and the fix.
    """
    try:
        with open(path, "rb") as f:
            head = f.read(len(_ZIP_MAGIC))
    except OSError as error:
        raise CheckpointError(f"{path}: cannot be read ({error.strerror}); {fix}") from None
    if head != _ZIP_MAGIC:
        what = "it is empty" if not head else "it is not an .npz archive"
        raise CheckpointError(f"{path}: not a valid checkpoint ({what}); {fix}")
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
        raise CheckpointError(
            f"{path}: truncated or corrupt, not a valid checkpoint ({error}); {fix}"
        ) from None


def read_member(path: Path, archive, name: str, fix: str = _FIX) -> np.ndarray:
    """The member ``name`` of ``archive`` (opened from ``path``); ``fix`` ends the error.

    Raises:
        CheckpointError: the member is missing or cannot be read.
    """
    try:
        return archive[name]
    except (KeyError, OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
        raise CheckpointError(
            f"{path}: truncated or corrupt, not a valid checkpoint (member {name!r}: "
            f"{error}); {fix}"
        ) from None


def read_manifest(path: Path) -> dict:
    """The manifest of the checkpoint at ``path`` (its arrays are not read).

    Raises:
        CheckpointError: the file is not a valid checkpoint (unreadable, empty, not an
            ``.npz``, truncated, corrupt, no readable manifest) or of another format.
    """
    with open_archive(path) as archive:
        raw = read_member(path, archive, "manifest")
    try:
        manifest = json.loads(raw.tobytes().decode())
    except (UnicodeDecodeError, ValueError) as error:
        raise CheckpointError(
            f"{path}: not a valid checkpoint (corrupt manifest: {error}); {_FIX}"
        ) from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        found = manifest.get("format") if isinstance(manifest, dict) else None
        raise CheckpointError(
            f"{path}: checkpoint format {found!r}, this code reads {FORMAT}; finish it "
            f"with the amppi that wrote it, or {_FIX}"
        )
    return manifest


def load(path: Path, template: PyTree) -> tuple[PyTree, RunResult, np.ndarray, dict]:
    """Read a checkpoint back into the structure of ``template``.

    Args:
        path: the ``.npz`` file written by :func:`save`.
        template: a carry of the same structure (``jax.eval_shape`` of the vmapped
            ``init`` is enough); every stored leaf must match its shape and dtype.

    Returns:
        ``(carry, history, elapsed, manifest)``, the carry as host arrays (keys typed).

    Raises:
        CheckpointError: the file is not a valid checkpoint (as :func:`read_manifest`),
            or its carry does not have the template's structure (named by leaf path).
    """
    manifest = read_manifest(path)
    flat, treedef = jax.tree_util.tree_flatten_with_path(template)
    recorded = manifest["leaves"]
    if len(recorded) != len(flat):
        raise CheckpointError(
            f"{path}: holds a carry of {len(recorded)} arrays, this run's has {len(flat)}"
        )
    leaves = []
    with open_archive(path) as archive:
        for i, ((where, like), entry) in enumerate(zip(flat, recorded, strict=True)):
            data = read_member(path, archive, f"carry.{i}")
            name = jax.tree_util.keystr(where)
            if entry["key_impl"] is not None:
                leaf = jax.random.wrap_key_data(data, impl=entry["key_impl"])
            else:
                leaf = data
            if entry["path"] != name or leaf.shape != like.shape or leaf.dtype != like.dtype:
                raise CheckpointError(
                    f"{path}: carry leaf {entry['path']} is {leaf.dtype}{list(leaf.shape)}, "
                    f"this run's {name} is {like.dtype}{list(like.shape)}"
                )
            leaves.append(leaf)
        history = RunResult(
            *(read_member(path, archive, f"history.{name}") for name in RunResult._fields)
        )
        elapsed = read_member(path, archive, "elapsed")
    return jax.tree.unflatten(treedef, leaves), history, elapsed, manifest
