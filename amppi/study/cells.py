"""A sweep's cells (one method and seed of one system) out of a batched run's history:
their rows (the columns of :data:`amppi.records.rows.COLUMNS`) and their files in
``OUT/cells/``, each written atomically with a record of its settings."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from amppi.outer_loop import RunResult
from amppi.records import rows as result_rows
from amppi.study import resume
from amppi.study.cell_groups import Group
from amppi.study.config import SweepConfig

__all__ = ["cell_rows", "write_cells"]


def cell_rows(
    task, system, method, seed, result: RunResult, m: int, s: int, elapsed, index
) -> list[dict]:
    """The rows of one (method, seed) cell out of a batched run's result: one per
    evaluation, ``index`` its ``(iteration, batch_index)``, ``elapsed`` per iteration."""
    x = np.asarray(result.x[s, m])
    named = task.named_values(jnp.asarray(x))
    phi, psi = ({k: np.asarray(v) for k, v in named[c].items()} for c in ("phi", "psi"))
    rows = []
    for r, (t, j) in enumerate(index):
        rows.append(
            {
                "system": system,
                "method": method,
                "seed": seed,
                "iteration": t,
                "batch_index": j,
                "g": float(result.g[s, m, r]),
                "g_std": float(result.g_std[s, m, r]),
                "x": json.dumps([float(v) for v in x[r]]),
                "phi": json.dumps({k: float(v[r]) for k, v in phi.items()}),
                "psi": json.dumps({k: float(v[r]) for k, v in psi.items()}),
                "nonfinite_rollouts": int(result.nonfinite_rollouts[s, m, r]),
                "kept_plan_steps": int(result.kept_plan_steps[s, m, r]),
                "elapsed_s": float(elapsed[t]),
            }
        )
    return rows


def write_cells(
    config: SweepConfig,
    group: Group,
    out_dir: Path,
    methods: Sequence[str],
    seeds: Sequence[int],
    history: RunResult,
    elapsed: np.ndarray,
) -> None:
    """Write the group's cells out of the run's ``(seeds, methods, evaluations, ...)``
    history, ``elapsed`` ``(iterations,)``."""
    task = config.task(group.system)
    index = result_rows.row_index(config.iterations, config.design_size(), config.batch)
    for m, method in enumerate(methods):
        for s, seed in enumerate(seeds):
            if (method, seed) in group.cells:
                rows = cell_rows(task, group.system, method, seed, history, m, s, elapsed, index)
                result_rows.write_cell(
                    result_rows.cell_path(out_dir, group.system, method, seed),
                    rows,
                    resume.cell_record(config, group.system, method, seed),
                )
