"""What a finished sweep says: its failed evaluations and its closing summary."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from amppi.study import report
from amppi.study.config import SweepConfig
from amppi.tuning.progress import Failures, failures, percent

__all__ = ["failure_line", "nonfinite", "rollouts_per_evaluation", "summary"]


def rollouts_per_evaluation(config: SweepConfig, system: str) -> int:
    """K x n_e x n_s: the MPPI rollouts behind one evaluation of g on ``system``."""
    sizes = config.eval_config().resolve(config.task(system))
    return sizes.num_samples * sizes.num_episodes * sizes.episode_length


def _failures(rows: Sequence[dict]) -> Failures:
    """The failed evaluations of ``rows`` (:func:`amppi.tuning.progress.failures`, the
    progress line's count): their ``g`` and ``nonfinite_rollouts`` (0 where absent)."""
    return failures([r["g"] for r in rows], [int(r.get("nonfinite_rollouts", 0)) for r in rows])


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
        total, named = Failures(), []
        for (method, seed), cell in cells.items():
            found = _failures(cell)
            total += found
            if found.failed:
                named.append(f"{method} seed {seed}: {found.failed} of {found.evaluations}")
            if found.failed == found.evaluations:
                failed.append(f"{system} {method} seed {seed}")
        if total.failed or total.rollouts:
            cells_named = f" ({', '.join(named)})" if named else ""
            all_rollouts = total.counted * rollouts_per_evaluation(config, system)
            warnings.append(
                f"warning: {system}: {total.failed} of {total.evaluations} evaluations gave a "
                f"non-finite g{cells_named}; {total.rollouts} of {all_rollouts} rollouts "
                "were non-finite"
            )
    return warnings, failed


def _recorded_rollouts(out: str | Path) -> dict[str, int]:
    """K x n_e x n_s per system, from the ``settings`` of ``out/manifest.json``
    (:func:`amppi.study.manifest.system_settings`); ``{}`` where it is missing or unreadable."""
    try:
        settings = json.loads((Path(out) / "manifest.json").read_text()).get("settings") or {}
        return {
            system: int(s["num_samples"]) * int(s["num_episodes"]) * int(s["episode_length"])
            for system, s in settings.items()
        }
    except (OSError, ValueError, TypeError, KeyError, AttributeError):
        return {}


def _share(count: int, total: int | None, what: str) -> str:
    """``"A of B WHAT (P %)"``, or ``"A WHAT"`` without a total."""
    if not total:
        return f"{count} {what}"
    return f"{count} of {total} {what} ({percent(count, total)})"


def failure_line(rows: Sequence[dict], rollouts_per_evaluation: int | None) -> str | None:
    """One method's non-finite evaluations and rollouts as one line, ``None`` if none.

    Args:
        rows: the method's rows on one system (every seed), with ``g`` and (where
            present) ``nonfinite_rollouts``.
        rollouts_per_evaluation: K x n_e x n_s, the rollouts behind one evaluation;
            ``None``: the rollouts are counted without their share.

    Returns:
        ``"non-finite: g in A of B evaluations (P %), R of T rollouts (Q %)"``, each part
        only where its count is non-zero; ``None`` where both are zero.
    """
    found = _failures(rows)
    parts = []
    if found.failed:
        parts.append("g in " + _share(found.failed, found.evaluations, "evaluations"))
    if found.rollouts:
        total = rollouts_per_evaluation * found.counted if rollouts_per_evaluation else None
        parts.append(_share(found.rollouts, total, "rollouts"))
    return f"non-finite: {', '.join(parts)}" if parts else None


def summary(rows: Sequence[dict], out: str, config: SweepConfig | None = None) -> str:
    """The sweep's closing lines (stdout): where its outputs are, each method's best g,
    and its failed evaluations.

    Per system, each method's best g over its seeds and iterations, and the mean over
    seeds of each seed's best; methods in the order of the rows. Below a method with
    any non-finite g or rollout, one line with their counts and shares
    (:func:`failure_line`): of its evaluations (seeds x evaluations per cell), and of
    its rollouts (evaluations x K x n_e x n_s).

    Args:
        rows: the sweep's rows (:func:`amppi.study.sweep.run_sweep`'s), with ``system``,
            ``method``, ``seed``, ``g`` and ``nonfinite_rollouts`` (0 where absent).
        out: the run folder, as named on the first line.
        config: the sweep, for the rollouts behind one evaluation; ``None`` reads them
            from ``out/manifest.json``'s ``settings`` (rollouts without a share where
            it has none).
    """
    lines = [f"results in {out}: results.csv, {', '.join(report.OUTPUTS)}, manifest.json"]
    grouped: dict[tuple[str, str], list[dict]] = {}
    for row in rows:
        grouped.setdefault((row["system"], row["method"]), []).append(row)
    recorded = _recorded_rollouts(out) if config is None else {}
    for (system, method), cell_rows in grouped.items():
        per_seed: dict[int, float] = {}
        for row in cell_rows:
            if np.isfinite(row["g"]):
                per_seed[row["seed"]] = max(per_seed.get(row["seed"], -np.inf), row["g"])
        if per_seed:
            values = list(per_seed.values())
            lines.append(
                f"  {system} {method}: best g {max(values):.6g} (mean of each seed's best "
                f"{np.mean(values):.6g} over {len(values)} seed{'s' if len(values) != 1 else ''})"
            )
        else:
            lines.append(f"  {system} {method}: no finite g")
        rollouts = (
            rollouts_per_evaluation(config, system) if config is not None else recorded.get(system)
        )
        failed = failure_line(cell_rows, rollouts)
        if failed:
            lines.append(f"    {failed}")
    return "\n".join(lines)
