"""What a finished sweep says: its failed evaluations and its closing summary."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from amppi.study import report
from amppi.study.config import SweepConfig

__all__ = ["nonfinite", "summary"]


def _rollouts_per_evaluation(config: SweepConfig, system: str) -> int:
    """K x n_e x n_s: the MPPI rollouts behind one evaluation of g on ``system``."""
    sizes = config.eval_config().resolve(config.task(system))
    return sizes.num_samples * sizes.num_episodes * sizes.episode_length


def nonfinite(config: SweepConfig, rows: Sequence[dict]) -> tuple[list[str], list[str]]:
    """The sweep's failed evaluations: a non-finite g, or non-finite rollouts.

    Args:
        config: the sweep (for the rollouts behind one evaluation).
        rows: its rows (:func:`run_sweep`'s), with ``g`` and ``nonfinite_rollouts``.

    Returns:
        ``(warnings, failed)``: one warning line per system with any non-finite g or
        rollout (``"warning: SYSTEM: A of B evaluations gave a non-finite g (METHOD seed
        S: a of b, ...); R of T rollouts were non-finite"``, the cells with a
        non-finite g named), and the cells (``"SYSTEM METHOD seed S"``) where every
        evaluation gave a non-finite g, in the order of the rows.
    """
    warnings, failed = [], []
    by_system: dict[str, dict[tuple[str, int], list[dict]]] = {}
    for row in rows:
        by_system.setdefault(row["system"], {}).setdefault((row["method"], row["seed"]), []).append(
            row
        )
    for system, cells in by_system.items():
        per_rollouts = _rollouts_per_evaluation(config, system)
        bad_g, bad_rollouts, evaluations, named = 0, 0, 0, []
        for (method, seed), cell in cells.items():
            bad = sum(not np.isfinite(r["g"]) for r in cell)
            bad_g, evaluations = bad_g + bad, evaluations + len(cell)
            bad_rollouts += sum(int(r["nonfinite_rollouts"]) for r in cell)
            if bad:
                named.append(f"{method} seed {seed}: {bad} of {len(cell)}")
            if bad == len(cell):
                failed.append(f"{system} {method} seed {seed}")
        if bad_g or bad_rollouts:
            cells_named = f" ({', '.join(named)})" if named else ""
            warnings.append(
                f"warning: {system}: {bad_g} of {evaluations} evaluations gave a non-finite g"
                f"{cells_named}; {bad_rollouts} of {evaluations * per_rollouts} rollouts "
                "were non-finite"
            )
    return warnings, failed


def summary(rows: Sequence[dict], out: str) -> str:
    """The sweep's closing lines (stdout): where its outputs are, each method's best g.

    Per system, each method's best g over its seeds and iterations, and the mean over
    seeds of each seed's best; methods in the order of the rows.
    """
    lines = [f"results in {out}: results.csv, {', '.join(report.OUTPUTS)}, manifest.json"]
    best: dict[tuple[str, str], dict[int, float]] = {}
    for row in rows:
        g = row["g"]
        per_seed = best.setdefault((row["system"], row["method"]), {})
        if np.isfinite(g):
            per_seed[row["seed"]] = max(per_seed.get(row["seed"], -np.inf), g)
    for (system, method), per_seed in best.items():
        if per_seed:
            values = list(per_seed.values())
            lines.append(
                f"  {system} {method}: best g {max(values):.6g} (mean of each seed's best "
                f"{np.mean(values):.6g} over {len(values)} seed{'s' if len(values) != 1 else ''})"
            )
        else:
            lines.append(f"  {system} {method}: no finite g")
    return "\n".join(lines)
