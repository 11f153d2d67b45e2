"""``amppi-sweep`` / ``python -m experiments.sweep``: the sweep's command, with ``--help``
and argparse's errors answered before JAX and the sweep's modules are imported
(:func:`amppi.study.arguments.check_args`).

The order matters for ``--fast-compile`` too: ``import amppi`` (with the arguments'
module) sets the CPU's XLA flags, :func:`~amppi.study.arguments.check_args` adds LLVM's
level 1 to them, and only then is the sweep, and with it JAX, imported; JAX reads
``XLA_FLAGS`` when its backend starts (``tests/experiments/test_fast_compile.py``)."""

from __future__ import annotations

import os
import sys

from amppi.study.arguments import check_args

__all__ = ["main"]


def main(argv: list[str] | None = None) -> None:
    """Check ``argv`` (default ``sys.argv[1:]``) without JAX, then run
    :func:`amppi.study.sweep.main` on it."""
    argv = sys.argv[1:] if argv is None else list(argv)
    check_args(argv)
    # A fresh process, nothing in it patched: its programs may be kept and read back
    # (amppi.compile_cache.folder says why only here).
    os.environ.setdefault("AMPPI_COMPILE_STORE", "1")
    from amppi.study import sweep

    sweep.main(argv)
