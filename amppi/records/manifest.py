"""A results folder's ``manifest.json``: the run's settings, what it ran on, its timings.

One record for the sweep (``python -m experiments.sweep``) and for
:meth:`amppi.tuning.TuneResult.save`, so that the report and the statistics read either.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from amppi.records import host, provenance
from amppi.records.atomic import write_atomic

__all__ = ["run_manifest", "write_manifest"]


def run_manifest(config: Mapping[str, Any], timings: Mapping[str, Any]) -> dict:
    """What a results folder's ``manifest.json`` holds: the run's ``config`` and
    ``timings``, the library versions, the devices, the git revision, the amppi sources'
    fingerprint and ``XLA_FLAGS`` (:mod:`amppi.records.host`,
    :func:`amppi.records.provenance.code_record`).
    """
    return {
        "config": dict(config),
        "versions": host.versions(),
        "device": host.description(),
        "git_revision": host.git_revision(),
        "code": provenance.code_record(),
        "xla_flags": os.environ.get("XLA_FLAGS"),
        "timings": dict(timings),
    }


def write_manifest(path: Path, manifest: Mapping[str, Any]) -> None:
    """Write a :func:`run_manifest` record as indented JSON (atomically)."""
    write_atomic(path, json.dumps(manifest, indent=2, default=str) + "\n")
