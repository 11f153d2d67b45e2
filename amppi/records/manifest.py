"""A results folder's ``manifest.json``: the run's settings, what it ran on, its timings.

One record for the sweep (``python -m experiments.sweep``, which adds its resolved
settings, options and processes, :mod:`amppi.study.manifest`) and for
:meth:`amppi.tuning.TuneResult.save`, so that the report and the statistics read either.

The code that ran is the SHA-256 of the ``amppi`` sources this process imported
(:func:`amppi.records.provenance.code_fingerprint`); :func:`code_that_ran` adds the
checkout's HEAD and whether HEAD's sources are that code (:func:`checkout_record`), so
that a dirty or stale checkout is told apart from the code that made the numbers. Both
are read once per process, at the first call: the code that ran is what the process
loaded when it started, so an edit or a commit made while it runs does not change them.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import subprocess
from collections.abc import Iterable, Mapping
from pathlib import Path, PurePosixPath
from typing import Any

import amppi
from amppi.records import host, provenance
from amppi.records.atomic import write_atomic

__all__ = [
    "checkout_record",
    "code_that_ran",
    "head_sources",
    "run_manifest",
    "sources_digest",
    "write_manifest",
]


def sources_digest(files: Iterable[tuple[str, bytes]]) -> str:
    """SHA-256 over ``(relative posix path, bytes)`` pairs, in path order, as
    :func:`amppi.records.provenance.code_fingerprint` hashes the package's ``.py`` files.

    Args:
        files: each source's path relative to the package folder and its contents.

    Returns:
        The hex digest (64 characters).
    """
    digest = hashlib.sha256()
    for name, data in sorted(files, key=lambda item: PurePosixPath(item[0]).parts):
        digest.update(name.encode() + b"\0")
        digest.update(data + b"\0")
    return digest.hexdigest()


def _git(folder: Path, *args: str, stdin: bytes | None = None) -> bytes | None:
    """``git args`` run in ``folder``: its stdout, or ``None`` if git fails or is absent."""
    try:
        done = subprocess.run(
            ["git", *args], input=stdin, capture_output=True, check=True, cwd=folder
        )
    except (OSError, subprocess.CalledProcessError):
        return None
    return done.stdout


def _blobs(folder: Path, objects: list[str]) -> list[bytes] | None:
    """The contents of the git blobs ``objects`` (hex names), read in one ``cat-file``."""
    out = _git(folder, "cat-file", "--batch", stdin="".join(f"{o}\n" for o in objects).encode())
    if out is None:
        return None
    contents, at = [], 0
    for _ in objects:
        header_end = out.index(b"\n", at)
        size = int(out[at:header_end].split()[2])
        contents.append(out[header_end + 1 : header_end + 1 + size])
        at = header_end + 1 + size + 1
    return contents


def head_sources(package: Path) -> list[tuple[str, bytes]] | None:
    """The ``.py`` files under ``package`` as the checkout's HEAD holds them.

    Args:
        package: a folder inside a git work tree (the ``amppi`` package's).

    Returns:
        ``(path relative to package, bytes)`` per committed ``.py`` file, or ``None``
        when ``package`` is in no git checkout, HEAD is unborn, or git is absent.
    """
    listing = _git(package, "ls-tree", "-r", "-z", "HEAD", "--", ".")
    if listing is None:
        return None
    names, objects = [], []
    for entry in filter(None, listing.decode().split("\0")):
        meta, name = entry.split("\t", 1)
        mode, kind, obj = meta.split()
        if kind == "blob" and mode != "120000" and name.endswith(".py"):
            names.append(name)
            objects.append(obj)
    contents = _blobs(package, objects)
    return None if contents is None else list(zip(names, contents, strict=True))


def checkout_record(
    package: Path, fingerprint: str, revision: Mapping[str, Any] | None = None
) -> dict | None:
    """The git checkout holding ``package``, and whether its HEAD is the code that ran.

    Reads the checkout now, at every call (:func:`code_that_ran` keeps this process's).

    Args:
        package: the folder of the sources that ran.
        fingerprint: their SHA-256 (:func:`sources_digest` of the files on disk).
        revision: the same checkout's ``{"commit", "dirty"}`` where already read
            (:func:`amppi.records.host.git_revision`); ``None``: read here.

    Returns:
        ``None`` when ``package`` is in no git checkout (nothing is guessed), else
        ``{"commit": HEAD, "dirty": any tracked file differs from HEAD, "head_amppi_sha256":
        the same digest over HEAD's sources, "head_is_code": whether it equals
        ``fingerprint``}``; ``head_is_code`` is false for a dirty or stale checkout whose
        sources differ from HEAD's (untracked ``.py`` files included).
    """
    if revision is None:
        commit = _git(package, "rev-parse", "HEAD")
        if commit is None:
            return None
        status = _git(package, "status", "--porcelain", "--untracked-files=no")
        revision = {
            "commit": commit.decode().strip(),
            "dirty": None if status is None else bool(status.strip()),
        }
    elif revision["commit"] is None:
        return None
    committed = head_sources(package)
    head_sha = None if committed is None else sources_digest(committed)
    return {
        "commit": revision["commit"],
        "dirty": revision["dirty"],
        "head_amppi_sha256": head_sha,
        "head_is_code": None if head_sha is None else head_sha == fingerprint,
    }


@functools.cache
def _checkout_that_ran() -> dict | None:
    package = Path(amppi.__file__).resolve().parent
    return checkout_record(package, provenance.code_fingerprint(), host.git_revision())


def code_that_ran() -> dict:
    """This process's code: ``{"amppi_sha256", "git"}``, ``git`` :func:`checkout_record`
    of the imported ``amppi`` package (``None`` outside a git checkout).

    Read once per process, at the first call, with :func:`amppi.records.host.git_revision`
    (the same reading of HEAD): the code that ran was loaded when the process started,
    so its record does not follow an edit or a commit made since.
    """
    checkout = _checkout_that_ran()
    return {
        "amppi_sha256": provenance.code_fingerprint(),
        "git": None if checkout is None else dict(checkout),
    }


def run_manifest(config: Mapping[str, Any], timings: Mapping[str, Any]) -> dict:
    """What a results folder's ``manifest.json`` holds: the run's ``config`` and
    ``timings``, the library versions, the devices, ``git_revision`` (the checkout's
    HEAD as this process read it, :func:`amppi.records.host.git_revision`), ``code``
    (the code that ran, :func:`code_that_ran`) and ``XLA_FLAGS``.
    """
    return {
        "config": dict(config),
        "versions": host.versions(),
        "device": host.description(),
        "git_revision": host.git_revision(),
        "code": code_that_ran(),
        "xla_flags": os.environ.get("XLA_FLAGS"),
        "timings": dict(timings),
    }


def write_manifest(path: Path, manifest: Mapping[str, Any]) -> None:
    """Write a :func:`run_manifest` record as indented JSON (atomically)."""
    write_atomic(path, json.dumps(manifest, indent=2, default=str) + "\n")
