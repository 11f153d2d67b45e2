"""Helpers every benchmark script shares."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Sequence

import jax

from experiments import host as describe


def machine(*extra: str) -> str:
    """One line naming what a benchmark ran on: :func:`experiments.host.line`."""
    return describe.line(*extra)


def emit_table(lines: Sequence[str], out: str | None) -> None:
    """Print a markdown table and, when ``out`` names a file, append it there."""
    table = "\n".join(lines)
    print(table)
    if out:
        with open(out, "a") as f:
            f.write(table + "\n")


def median_seconds(fn: Callable, args: Sequence, repeats: int, warm_up: bool = True) -> float:
    """Median seconds of ``repeats`` calls ``block_until_ready(fn(*args))``, after one
    untimed call when ``warm_up`` (which compiles a ``jax.jit`` function)."""
    if warm_up:
        jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - start)
    return statistics.median(times)
