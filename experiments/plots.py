"""Figure 3 (averaged cumulative reward per iteration) and Table 2 (the optima found)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["averaged_cumulative_reward", "figure3", "table2"]


def averaged_cumulative_reward(g: np.ndarray) -> np.ndarray:
    """``(1/t') sum_{i <= t'} g_i`` for ``t' = 1..n`` along the last axis.

    Failed (non-finite) evaluations are left out of both the sum and the count.
    """
    finite = np.isfinite(g)
    total = np.cumsum(np.where(finite, g, 0.0), axis=-1)
    count = np.cumsum(finite, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def _curves(rows: list[dict]) -> dict[str, dict[str, np.ndarray]]:
    """system -> method -> (seeds, n) array of g."""
    cells: dict[tuple[str, str], dict[int, dict[int, float]]] = defaultdict(
        lambda: defaultdict(dict)
    )
    for r in rows:
        cells[(r["system"], r["method"])][r["seed"]][r["iteration"]] = r["g"]
    out: dict[str, dict[str, np.ndarray]] = defaultdict(dict)
    for (system, method), seeds in cells.items():
        n = 1 + max(max(its) for its in seeds.values())
        g = np.full((len(seeds), n), np.nan)
        for i, its in enumerate(seeds[s] for s in sorted(seeds)):
            for t, value in its.items():
                g[i, t] = value
        out[system][method] = g
    return out


def figure3(rows: list[dict], path: Path) -> None:
    """One panel per system: mean over seeds of the averaged cumulative reward, ±1.5 std."""
    curves = _curves(rows)
    systems = sorted(curves)
    fig, axes = plt.subplots(1, len(systems), figsize=(4.2 * len(systems), 3.4), squeeze=False)
    for ax, system in zip(axes[0], systems, strict=True):
        for method in sorted(curves[system]):
            acr = averaged_cumulative_reward(curves[system][method])
            mean, std = np.nanmean(acr, axis=0), np.nanstd(acr, axis=0)
            t = np.arange(1, mean.shape[0] + 1)
            (line,) = ax.plot(t, mean, label=method)
            ax.fill_between(
                t, mean - 1.5 * std, mean + 1.5 * std, color=line.get_color(), alpha=0.15
            )
        ax.set_title(system)
        ax.set_xlabel("iteration")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("averaged cumulative reward")
    axes[0][-1].legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def table2(rows: list[dict]) -> str:
    """Per system and method: the best g found (R_max), its episode std (R_sigma), phi and psi.

    R_max is the best g over all seeds and iterations; "seeds' best" gives the mean ± std
    over seeds of each seed's best g, and "Fig. 3 at n" Figure 3's end point: the mean ±
    std over seeds of ``(1/n) sum_i g_i`` over each seed's ``n`` iterations.
    """
    curves = _curves(rows)
    by_cell: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in rows:
        by_cell[(r["system"], r["method"])].append(r)
    lines = []
    for system in sorted({s for s, _ in by_cell}):
        methods = sorted(m for s, m in by_cell if s == system)
        names = None
        body = []
        for method in methods:
            cell = [r for r in by_cell[(system, method)] if np.isfinite(r["g"])]
            if not cell:
                body.append(f"| {method} | failed | | | |")
                continue
            best = max(cell, key=lambda r: r["g"])
            per_seed = [
                max(r["g"] for r in cell if r["seed"] == s)
                for s in sorted({r["seed"] for r in cell})
            ]
            final = averaged_cumulative_reward(curves[system][method])[:, -1]
            values = {**best["phi"], **best["psi"]}
            names = names or list(values)
            body.append(
                f"| {method} | {best['g']:.2f} | {best['g_std']:.2f} | "
                f"{np.mean(per_seed):.2f} ± {np.std(per_seed):.2f} | "
                f"{np.nanmean(final):.2f} ± {np.nanstd(final):.2f} | "
                + " | ".join(f"{values[n]:.4g}" for n in names)
                + " |"
            )
        header = [
            "method",
            "R_max",
            "R_sigma",
            "seeds' best (mean ± std)",
            "Fig. 3 at n (mean ± std)",
            *(names or []),
        ]
        lines += [
            f"### {system}",
            "",
            "| " + " | ".join(header) + " |",
            "|" + "---|" * len(header),
            *body,
            "",
        ]
    return "\n".join(lines)
