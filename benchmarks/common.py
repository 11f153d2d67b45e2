"""Helpers every benchmark script shares."""

from __future__ import annotations

from collections.abc import Sequence

from experiments import machine as describe


def machine(*extra: str) -> str:
    """One line naming what a benchmark ran on: :func:`experiments.machine.line`."""
    return describe.line(*extra)


def emit_table(lines: Sequence[str], out: str | None) -> None:
    """Print a markdown table and, when ``out`` names a file, append it there."""
    table = "\n".join(lines)
    print(table)
    if out:
        with open(out, "a") as f:
            f.write(table + "\n")
