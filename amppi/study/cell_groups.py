"""What a sweep has left to do: its (system, method, seed) cells, grouped into compiled runs.

A *cell* is one (system, method, seed): one file of rows
(:func:`amppi.records.rows.cell_path`). A :class:`Group` is the cells that one
compiled run computes, its methods in lock-step and
its seeds vmapped; :func:`plan_groups` groups the unfinished cells as an executor wants
them (:data:`amppi.study.executors.GROUPING`), and :func:`chunk_sizes` splits a group's
iterations left into its compiled chunks.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from amppi import envs
from amppi.envs.base import Task
from amppi.records import rows as result_rows

if TYPE_CHECKING:
    from amppi.outer_loop import EvalConfig

__all__ = ["GROUPINGS", "Group", "Planned", "cells", "chunk_sizes", "plan_groups", "task"]

#: How unfinished cells are batched into runs: a system's, a method's, or one cell each.
GROUPINGS = ("system", "method", "cell")


class Planned(Protocol):
    """What planning reads of a sweep's config (:class:`amppi.study.config.SweepConfig`)."""

    @property
    def systems(self) -> tuple[str, ...]:
        """The systems of the sweep."""
        ...

    @property
    def methods(self) -> tuple[str, ...]:
        """The methods of the sweep."""
        ...

    @property
    def seeds(self) -> int:
        """The number of seeds, run as seeds ``0 .. seeds - 1``."""
        ...


@functools.cache
def task(system: str, options: tuple[tuple[str, object], ...] = ()) -> Task:
    """The system's task under ``options`` (``envs.make``'s keywords as sorted pairs, e.g.
    ``(("solver", "default"),)``), built once per process (an MJX system loads its model)."""
    return envs.make(system, **dict(options))


@dataclass(frozen=True)
class Group:
    """Cells computed by one compiled run: ``methods`` in lock-step x vmapped ``seeds``.

    ``cells`` are the (method, seed) pairs to write; the product may hold more, whose
    results are identical to their finished files and are not rewritten. ``name``
    places the group's checkpoint (``OUT/checkpoints/<name>.npz``): the system, or the
    system and method, or the cell, as the grouping decided.
    """

    system: str
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    cells: tuple[tuple[str, int], ...]
    name: str = ""


def run_settings(config: dict, system: str, num_episodes: int) -> tuple[Task, EvalConfig]:
    """The task (with the run's system options) and the evaluation sizes a run used, from
    its ``manifest.json``'s ``config``, with ``num_episodes`` episodes per evaluation."""
    from amppi.outer_loop import EvalConfig

    options = tuple(
        sorted(
            (key, value) for name, key, value in config.get("system_options", []) if name == system
        )
    )
    sizes = EvalConfig(
        num_samples=config.get("num_samples"),
        horizon=config.get("horizon"),
        num_episodes=num_episodes,
        episode_length=config.get("episode_length"),
    )
    return envs.make(system, **dict(options)), sizes


def cells(config: Planned) -> list[tuple[str, str, int]]:
    """Every (system, method, seed) of the sweep, in the order of ``results.csv``."""
    return [(s, m, k) for s in config.systems for m in config.methods for k in range(config.seeds)]


def plan_groups(config: Planned, out_dir: Path, grouping: str = "system") -> list[Group]:
    """The unfinished cells, grouped: ``system`` (all of a system's cells in one call),
    ``method`` (one call per system and method) or ``cell`` (one call per cell).

    A group's width is fixed by its grouping, not by how many of its cells are left: a
    ``system`` group runs every method and seed of the sweep, a ``method`` group every
    seed of its method, so that a recomputed cell (its file deleted, or seeds added) is
    bit for bit the one an uninterrupted sweep computes (XLA's batched reductions may
    round differently at another vmapped width). Only ``cells`` are written.
    """
    if grouping not in GROUPINGS:
        raise ValueError(f"grouping must be 'system', 'method' or 'cell', got {grouping!r}")
    groups = []
    for system in config.systems:
        missing = [
            (method, seed)
            for method in config.methods
            for seed in range(config.seeds)
            if not result_rows.cell_path(out_dir, system, method, seed).exists()
        ]
        if grouping == "cell":
            parts = [([cell], f"{system}/{cell[0]}/seed{cell[1]}") for cell in missing]
        elif grouping == "method":
            parts = [([c for c in missing if c[0] == m], f"{system}/{m}") for m in config.methods]
        else:
            parts = [(missing, system)]
        every_seed = tuple(range(config.seeds))
        for part, name in parts:
            if not part:
                continue
            if grouping == "cell":
                methods, seeds = (part[0][0],), (part[0][1],)
            elif grouping == "method":
                methods, seeds = (part[0][0],), every_seed
            else:
                methods, seeds = tuple(config.methods), every_seed
            groups.append(Group(system, methods, seeds, tuple(part), name))
    return groups


def chunk_sizes(remaining: int, chunk: int) -> list[int]:
    """A group's ``remaining`` iterations as compiled chunks of one length: the largest
    that divides ``remaining`` and is at most ``chunk`` (``--chunk-iterations``).

    One length is one compiled program for every chunk. A shorter last chunk would be a
    second program, whose compile costs about as much as the first (the scan's body is
    the whole evaluation of g, whatever the scan's length), while more chunks cost only
    their checkpoints: 45 iterations in chunks of 5 are 9 x 5, 47 are 47 x 1.
    """
    if remaining <= 0:
        return []
    size = max(d for d in range(1, min(chunk, remaining) + 1) if remaining % d == 0)
    return [size] * (remaining // size)
