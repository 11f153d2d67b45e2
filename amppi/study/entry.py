"""``amppi-sweep`` / ``python -m experiments.sweep``: the sweep's command, with ``--help``
and argparse's errors answered before JAX and the sweep's modules are imported
(:func:`amppi.study.arguments.check_args`)."""

from __future__ import annotations

import sys

from amppi.study.arguments import check_args

__all__ = ["main"]


def main(argv: list[str] | None = None) -> None:
    """Check ``argv`` (default ``sys.argv[1:]``) without JAX, then run
    :func:`amppi.study.sweep.main` on it."""
    argv = sys.argv[1:] if argv is None else list(argv)
    check_args(argv)
    from amppi.study import sweep

    sweep.main(argv)
