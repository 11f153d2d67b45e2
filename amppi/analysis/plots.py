"""Figure 3 (averaged cumulative reward per iteration) and Table 2 (the optima found).

Both read the per-seed curves of :func:`amppi.analysis.stats.seed_curves`: Figure 3 draws
each method's mean over seeds with its percentile-bootstrap 95 % band
(:func:`amppi.analysis.stats.mean_curve_interval`), and Table 2's Figure 3 column gives the
end point's mean with its bootstrap interval, the same numbers as ``stats.md``'s table.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from amppi.analysis import stats
from amppi.analysis.stats import averaged_cumulative_reward
from amppi.checks import check_choice

__all__ = [
    "TABLE2_LEGEND",
    "averaged_cumulative_reward",
    "base_method",
    "caption",
    "draw_figure3",
    "figure3",
    "line_styles",
    "table2",
]

LEVEL = stats.DEFAULT_LEVEL


def caption(
    level: float = LEVEL,
    resamples: int = stats.DEFAULT_RESAMPLES,
    batched: bool = False,
    against: str = "iteration",
) -> str:
    """Figure 3's caption: what the lines and the bands are (``batched``: some method
    asks several candidates per iteration; ``against``: the x axis)."""
    if against == "evaluation":
        mean = "(1/t') \u03a3 g_i over the first t' evaluations"
    elif batched:
        mean = "(the mean of g over every evaluation up to and including iteration t')"
    else:
        mean = "(1/t') \u03a3 g_i over i \u2264 t'"
    return (
        f"Lines: the mean over seeds of the averaged cumulative reward {mean} "
        "(failed g left out); dashed: a variant, in its base method's colour. "
        f"Bands: percentile-bootstrap {100 * level:g} % intervals of that mean ({resamples} "
        "resamples of the seeds); with few seeds they under-cover."
    )


def _curves(rows: Iterable[dict]) -> dict[str, dict[str, stats.Cell]]:
    """system -> method -> its seeds' curves (:func:`amppi.analysis.stats.seed_curves`).

    Raises:
        ValueError: a row appears twice, or a cell's seeds hold different iterations.
    """
    out: dict[str, dict[str, stats.Cell]] = defaultdict(dict)
    for (system, method), cell in stats.seed_curves(rows).items():
        out[system][method] = cell
    return dict(out)


def base_method(method: str, methods: Iterable[str]) -> str:
    """The method ``method`` varies: the longest other name that is ``method``'s prefix
    followed by ``-`` (``bore-mlp-local`` -> ``bore-mlp``), else ``method`` itself."""
    bases = [m for m in methods if m != method and method.startswith(m + "-")]
    return max(bases, key=len, default=method)


def line_styles(methods: Iterable[str]) -> dict[str, dict[str, object]]:
    """Matplotlib ``color`` and ``linestyle`` per method: one colour per base method
    (``tab10``, then ``tab20``'s lighter ones), solid for it, dashed for its variants."""
    methods = sorted(methods)
    base = {m: base_method(m, methods) for m in methods}
    bases = sorted(set(base.values()))
    colormaps = matplotlib.colormaps
    palette = [*colormaps["tab10"].colors, *colormaps["tab20"].colors[1::2]]
    colour = {b: palette[i % len(palette)] for i, b in enumerate(bases)}
    return {
        m: {"color": colour[base[m]], "linestyle": "-" if base[m] == m else "--"} for m in methods
    }


def draw_figure3(rows: list[dict], against: str = "iteration") -> Figure:
    """Figure 3 as a matplotlib ``Figure``: one panel per system, each method's mean curve
    over seeds and its bootstrap 95 % band.

    ``against`` is the x axis: ``"iteration"`` (with several candidates per iteration,
    the curve at iteration t' is over every evaluation up to and including it) or
    ``"evaluation"`` (the running mean at each evaluation); the same figure when every
    iteration has one. The figure is built without pyplot, so drawing it neither needs
    nor changes a backend (a notebook shows it as the cell's value).

    Raises:
        ValueError: as :func:`amppi.analysis.stats.seed_curves`, or an unknown ``against``.
    """
    check_choice("against", against, stats.AGAINST)
    curves = _curves(rows)
    systems = sorted(curves)
    batched = any(c.batch > 1 for cells in curves.values() for c in cells.values())
    fig = Figure(figsize=(4.2 * len(systems) + 2.8, 4.4))
    axes = fig.subplots(1, len(systems), squeeze=False)
    for ax, system in zip(axes[0], systems, strict=True):
        styles = line_styles(curves[system])
        for method in sorted(curves[system]):
            cell = curves[system][method]
            mean, low, high = stats.mean_curve_interval(cell, level=LEVEL, against=against)
            t = np.arange(1, mean.shape[0] + 1)
            batch = f"q {cell.batch}, " if cell.batch > 1 else ""
            label = f"{method} ({batch}{cell.seeds.size} seeds)"
            ax.plot(t, mean, label=label, **styles[method])
            ax.fill_between(t, low, high, color=styles[method]["color"], alpha=0.12)
        ax.set_title(system)
        ax.set_xlabel(against)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("averaged cumulative reward")
    axes[0][-1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.text(
        0.01, 0.01, caption(batched=batched, against=against), fontsize=7, wrap=True, va="bottom"
    )
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    return fig


def figure3(rows: list[dict], path: Path, against: str = "iteration") -> None:
    """Write :func:`draw_figure3` of ``rows`` to ``path`` (a PNG at 120 dpi).

    Raises:
        ValueError: as :func:`draw_figure3`.
    """
    fig = draw_figure3(rows, against)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


#: Under each system's heading of Table 2: what its columns are.
TABLE2_LEGEND = (
    "R_max: the best g (mean episode return of one evaluation) over every seed and "
    "evaluation; R_sigma: the std of that evaluation's episode returns; then the mean ± std "
    "over seeds of each seed's best g, Figure 3's end point, and the (phi, psi) of R_max."
)


def table2(rows: list[dict]) -> str:
    """Per system and method: the best g found (R_max), its episode std (R_sigma), phi and psi.

    R_max is the best g over all seeds and evaluations; "seeds' best" gives the mean ± std
    over seeds of each seed's best g, and "Fig. 3 at n" Figure 3's end point: the mean over
    seeds of ``(1/n) sum_i g_i`` over each seed's ``n`` iterations, with its percentile
    bootstrap 95 % interval (:func:`amppi.analysis.stats.rank_against_best`, as ``stats.md``).

    Raises:
        ValueError: as :func:`amppi.analysis.stats.seed_curves`.
    """
    ranked = stats.rank_against_best(stats.seed_curves(rows), level=LEVEL)
    end = {(s.system, s.method): s.end for cells in ranked.values() for s in cells}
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
            final = end[(system, method)]
            values = {**best["phi"], **best["psi"]}
            names = names or list(values)
            body.append(
                f"| {method} | {best['g']:.2f} | {best['g_std']:.2f} | "
                f"{np.mean(per_seed):.2f} ± {np.std(per_seed):.2f} | "
                f"{final.mean:.2f} [{final.low:.2f}, {final.high:.2f}] | "
                + " | ".join(f"{values[n]:.4g}" for n in names)
                + " |"
            )
        header = [
            "method",
            "R_max",
            "R_sigma",
            "seeds' best (mean ± std)",
            f"Fig. 3 at n (mean [{100 * LEVEL:g} % CI])",
            *(names or []),
        ]
        lines += [
            f"### {system}",
            "",
            TABLE2_LEGEND,
            "",
            "| " + " | ".join(header) + " |",
            "|" + "---|" * len(header),
            *body,
            "",
        ]
    return "\n".join(lines)
