"""What a run ran on: the devices, the host, the libraries and the checkout.

One description for the sweep's manifests and cell records (:func:`description`,
:func:`versions`, :func:`git_revision`) and for the benchmarks' one-line headers
(:func:`line`, as ``benchmarks.common.machine``). JAX is imported inside the functions,
not at module load, so that a script sets its XLA flags before JAX starts.

The libraries' versions and the checkout's revision are read once per process, at the
first call: a record describes the code that ran, which the process loaded when it
started, not an environment or checkout changed while it runs (and a sweep that records
every cell then asks git once, not twice a cell).
"""

from __future__ import annotations

import functools
import os
import platform
import subprocess
from importlib import metadata
from pathlib import Path

__all__ = ["VERSIONED", "cpu_model", "description", "git_revision", "line", "versions"]

#: The distributions whose versions a manifest records.
VERSIONED = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "flax", "optax", "numpyro", "chex", "numpy")


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else what :mod:`platform` knows."""
    try:
        with open("/proc/cpuinfo") as f:
            return next(line.split(":", 1)[1].strip() for line in f if "model name" in line)
    except (OSError, StopIteration):
        return platform.processor() or platform.machine()


def description() -> dict:
    """The JAX backend and devices (every process's, and this process's), host and CPU.

    Returns:
        ``{"backend", "devices", "local_devices", "host", "platform", "machine",
        "processor", "cpu", "cpu_count", "jax", "xla_flags"}``, JSON types.
    """
    import jax

    return {
        "backend": jax.default_backend(),
        "devices": [d.device_kind for d in jax.devices()],
        "local_devices": [d.device_kind for d in jax.local_devices()],
        "host": platform.node(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "processor": platform.processor(),
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
        "jax": jax.__version__,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }


def line(*extra: str) -> str:
    """One line naming what a benchmark ran on, printed and written before its tables.

    The JAX backend and this process's devices, the host, the CPU model and its
    logical cores, the jax version, ``extra`` (e.g. ``"mujoco 3.3.0"``) and ``XLA_FLAGS``.
    """
    found = description()
    kinds = ", ".join(sorted(set(found["local_devices"])))
    parts = [
        f"device: {found['backend']}, {len(found['local_devices'])} x {kinds}",
        f"host {found['host']} ({found['platform']})",
        f"CPU {found['cpu']} ({found['cpu_count']} logical cores)",
        f"jax {found['jax']}",
        *extra,
        f"XLA_FLAGS={found['xla_flags']}",
    ]
    return "; ".join(parts)


@functools.cache
def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def versions(names: tuple[str, ...] = VERSIONED) -> dict[str, str | None]:
    """The installed version of each distribution in ``names`` (``None`` where absent),
    each read once per process (the libraries this process imported)."""
    return {name: _version(name) for name in names}


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", *args],
            capture_output=True,
            text=True,
            check=True,
            cwd=Path(__file__).resolve().parent,
        )
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


@functools.cache
def _revision() -> tuple[str | None, bool | None]:
    status = _git("status", "--porcelain", "--untracked-files=no")
    return _git("rev-parse", "HEAD"), None if status is None else bool(status)


def git_revision() -> dict:
    """HEAD, and whether tracked files differ from it (a copied tree can carry a stale .git).

    Read once per process, at the first call: the checkout this process's code was loaded
    from, not a commit or an edit made while it runs.

    Returns:
        ``{"commit": HEAD's hex name, "dirty": bool}``, each ``None`` where git, or the
        checkout, is absent.
    """
    commit, dirty = _revision()
    return {"commit": commit, "dirty": dirty}
