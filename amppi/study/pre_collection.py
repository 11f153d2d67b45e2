"""A group's pre-collection (the paper's GP-BO fits on 400 points per seed, Sec. 5.2) in
checkpointed chunks.

The pre-collection's row ``i`` depends only on the seed's key and ``i``
(:func:`amppi.optim.pretraining.pretrain_rows`), so it is evaluated a chunk of rows at a
time, every seed of the group at once, and the values so far are written atomically to
``checkpoints/NAME.pretrain.npz`` after each chunk. A killed sweep loses at most the
chunk in flight; a rerun with the same settings, methods, seeds and code goes on from the
file, and one with others is refused. Once the group's first checkpoint (the fitted
states) is written, the file is removed.
"""

from __future__ import annotations

import io
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from amppi import multi_device
from amppi.outer_loop import checkpoint
from amppi.outer_loop.checkpoint import CheckpointError
from amppi.records.atomic import write_atomic_bytes

__all__ = ["chunk_rows", "collect", "path_for"]


def path_for(checkpoint: Path) -> Path:
    """The pre-collection file beside a group's checkpoint ``NAME.npz``."""
    return checkpoint.with_name(checkpoint.stem + ".pretrain.npz")


def chunk_rows(methods: int, batch: int, chunk_iterations: int) -> int:
    """Rows per seed in one chunk: the evaluations of one chunk of iterations."""
    return max(1, methods * batch * chunk_iterations)


#: What each refusal of an unreadable or foreign pre-collection file says to do.
_FIX = "delete it to redo the pre-collection"


def _read(path: Path, record: dict, seeds: int) -> np.ndarray:
    """The ``(seeds, done)`` values in ``path``, checked against ``record``.

    The file is opened as the main checkpoint is (:mod:`amppi.outer_loop.checkpoint`:
    its first bytes checked, no pickled data read), and refused in its words.

    Raises:
        CheckpointError: one line naming ``path`` and saying what to do: it is not a
            valid checkpoint (unreadable, empty, not an ``.npz``, truncated or corrupt,
            a member missing or not what this module writes), or it is a pre-collection
            of another run.
    """
    with checkpoint.open_archive(path, _FIX) as archive:
        raw_values = checkpoint.read_member(path, archive, "g", _FIX)
        raw_record = checkpoint.read_member(path, archive, "record", _FIX)
    try:
        values = np.asarray(raw_values, np.float32)
        stored = json.loads(str(raw_record))
        if not isinstance(stored, dict):
            raise ValueError(f"its record is {type(stored).__name__}, not an object")
    except (TypeError, ValueError) as error:
        raise CheckpointError(
            f"{path}: not a valid checkpoint (not a pre-collection: {error}); {_FIX}"
        ) from None
    expected = json.loads(json.dumps(record, sort_keys=True))
    if stored != expected or values.ndim != 2 or values.shape[0] != seeds:
        differ = sorted(
            k for k in expected.keys() | stored.keys() if expected.get(k) != stored.get(k)
        )
        raise CheckpointError(
            f"{path}: a pre-collection of another run (differs in {', '.join(differ) or 'shape'}); "
            f"{_FIX}, or use the settings it was made with"
        )
    return values


def collect(
    collect_rows: Callable,
    size: int,
    mesh,
    keys,
    seeds: int,
    path: Path,
    record: dict,
    rows: int,
    check: Callable[[str, float | None], None],
    label: str,
    log: Callable[[str], None] = lambda line: print(line, file=sys.stderr, flush=True),
) -> np.ndarray:
    """Evaluate the group's ``size`` pre-collection rows per seed, ``rows`` at a time.

    Args:
        collect_rows: :attr:`amppi.outer_loop.ChunkedRun.collect`.
        size: its ``pretrain_size`` (> 0).
        mesh, keys: the devices and the sharded (possibly padded) seed keys.
        seeds: how many of ``keys`` are real.
        path: the pre-collection file (:func:`path_for`).
        record: what the file must match to be resumed (settings, methods, seeds, code).
        rows: rows per seed per chunk (:func:`chunk_rows`).
        check: ``check(where, estimate_s)`` before each chunk, given a line that says how
            far the pre-collection is and the chunk's estimated seconds (``None`` before
            the first): raises to stop (time budget, a signal); the file holds every
            chunk done.
        label: the group's name in the progress lines.
        log: where a line per chunk goes.

    Returns:
        ``(seeds, size)`` the values, finite or not (a failed evaluation is NaN).

    Raises:
        CheckpointError: ``path`` is unreadable or belongs to another run.
    """
    done = _read(path, record, seeds) if path.exists() else np.zeros((seeds, 0), np.float32)
    if done.shape[1]:
        log(f"{label}: pre-collection resumed at {done.shape[1]}/{size} evaluations per seed")
    programs: dict[int, Callable] = {}
    rate = None  # seconds per row, the slowest chunk so far
    while done.shape[1] < size:
        count = min(rows, size - done.shape[1])
        check(
            f"{label} pre-collection stopped at {done.shape[1]}/{size} evaluations per seed; "
            f"its file is {path}",
            None if rate is None else rate * count,
        )
        if count not in programs:

            def one_chunk(key, start, count=count):
                return collect_rows(key, start, count)

            programs[count] = jax.jit(multi_device.sharded_vmap(one_chunk, mesh))
        starts = multi_device.shard_batch(jnp.full((seeds,), done.shape[1], jnp.int32), mesh)
        begin = time.perf_counter()
        chunk = np.asarray(jax.device_get(programs[count](keys, starts)))[:seeds]
        rate = max(rate or 0.0, (time.perf_counter() - begin) / count)
        done = np.concatenate([done, chunk.astype(np.float32)], axis=1)
        buffer = io.BytesIO()
        np.savez(buffer, g=done, record=np.asarray(json.dumps(record, sort_keys=True)))
        write_atomic_bytes(path, buffer.getvalue())
        log(f"{label}: pre-collection {done.shape[1]}/{size} evaluations per seed")
    return done
