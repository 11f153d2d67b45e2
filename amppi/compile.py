"""Compile several lowered JAX programs side by side.

XLA compiles without holding Python's GIL, so the programs of one run (the initial design's
and each chunk length's) compile at once on several cores instead of one after the other.
Each is the executable its own ``compile()`` gives, so the results are the same.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping
from concurrent.futures import ThreadPoolExecutor
from typing import Any

__all__ = ["compile_side_by_side"]


def compile_side_by_side(lowered: Mapping[Hashable, Any]) -> dict[Hashable, Any]:
    """``{name: program.compile()}`` for every ``jax.stages.Lowered`` in ``lowered``, the
    compiles in threads, one per program; an error of any is raised once all have ended."""
    if len(lowered) < 2:
        return {name: program.compile() for name, program in lowered.items()}
    with ThreadPoolExecutor(max_workers=len(lowered)) as pool:
        futures = {name: pool.submit(program.compile) for name, program in lowered.items()}
        return {name: future.result() for name, future in futures.items()}
