"""Figure 3 (averaged cumulative reward per iteration), Table 2 (the optima found), and
the diagnostic plots of a run's evaluations: history, slices and parallel coordinates.

Figure 3 and Table 2 read the per-seed curves of :func:`amppi.analysis.stats.seed_curves`:
Figure 3 draws each method's mean over seeds with its percentile-bootstrap 95 % band
(:func:`amppi.analysis.stats.mean_curve_interval`), and Table 2's Figure 3 column gives the
end point's mean with its bootstrap interval, the same numbers as ``stats.md``'s table.

:func:`draw_history`, :func:`draw_slice` and :func:`draw_parallel` are the counterparts of
``optuna.visualization``'s ``plot_optimization_history``, ``plot_slice`` and
``plot_parallel_coordinate``, drawn from the same rows (``results.csv``'s, or
:meth:`amppi.tuning.TuneResult.rows`). Every figure is built without pyplot, so drawing
one neither needs nor changes a backend.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Collection, Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from amppi.analysis import stats
from amppi.analysis.stats import averaged_cumulative_reward
from amppi.checks import check_choice

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "TABLE2_LEGEND",
    "averaged_cumulative_reward",
    "base_method",
    "caption",
    "draw_figure3",
    "draw_history",
    "draw_parallel",
    "draw_slice",
    "figure3",
    "line_styles",
    "table2",
]

LEVEL = stats.DEFAULT_LEVEL


def _figure(**options) -> Figure:
    """A matplotlib ``Figure`` built without pyplot; matplotlib is imported here, when a
    figure is first drawn, not with this module (it costs about a second)."""
    from matplotlib.figure import Figure

    return Figure(**options)


def _colormaps():
    """matplotlib's colormap registry (imported on first use, as :func:`_figure`)."""
    import matplotlib

    return matplotlib.colormaps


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
    colormaps = _colormaps()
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
    fig = _figure(figsize=(4.2 * len(systems) + 2.8, 4.4))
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


def _by_method(rows: Sequence[dict]) -> dict[str, dict[int, list[dict]]]:
    """method -> seed -> its rows in the order given (methods and seeds as first seen).

    Raises:
        ValueError: no rows, or rows of more than one system.
    """
    if not rows:
        raise ValueError("no rows to plot")
    systems = sorted({r["system"] for r in rows})
    if len(systems) > 1:
        raise ValueError(f"rows of one system expected, got {', '.join(systems)}")
    out: dict[str, dict[int, list[dict]]] = {}
    for r in rows:
        out.setdefault(r["method"], {}).setdefault(int(r["seed"]), []).append(r)
    return out


def _parameters(rows: Sequence[dict], parameters: Sequence[str] | None) -> list[str]:
    """The names to plot: ``parameters``, or every ``phi`` then ``psi`` name of the rows.

    Raises:
        ValueError: a name that is in no row's ``phi`` or ``psi``, or no name at all.
    """
    known = [*rows[0]["phi"], *rows[0]["psi"]]
    names = known if parameters is None else list(parameters)
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(
            f"parameters: unknown {', '.join(map(repr, unknown))}; the rows hold {', '.join(known)}"
        )
    if not names:
        raise ValueError("parameters: at least one name is needed")
    return names


def _column(rows: Sequence[dict], name: str) -> np.ndarray:
    """``(rows,)`` the value of parameter ``name`` (from ``phi`` or ``psi``) in every row."""
    return np.asarray([r["phi"][name] if name in r["phi"] else r["psi"][name] for r in rows], float)


def _limits(low: float, high: float, log: bool, pad: float = 0.03) -> tuple[float, float]:
    """Axis limits a little beyond ``[low, high]`` (in log space on a log axis)."""
    if log:
        a, b = np.log(low), np.log(high)
        return float(np.exp(a - pad * (b - a))), float(np.exp(b + pad * (b - a)))
    return low - pad * (high - low), high + pad * (high - low)


def _caption(fig: Figure, text: str) -> None:
    fig.text(0.01, 0.01, text, fontsize=7, wrap=True, va="bottom")


def draw_history(rows: Sequence[dict], against: str = "iteration") -> Figure:
    """The history of g, one panel per method: every evaluation's g as a point, and each
    seed's best g so far as a step line (``optuna.visualization.plot_optimization_history``).

    Args:
        rows: one system's results rows (``results.csv``'s columns,
            :data:`amppi.records.rows.COLUMNS`), each method's and seed's in evaluation order.
        against: the x axis: ``"iteration"`` (the rows' ``iteration``; several points at
            one iteration with a batch) or ``"evaluation"`` (the row's index in its seed).

    Returns:
        A ``Figure`` with one axes per method (shared y), in the order methods first
        appear, each with one point collection and one line per seed; failed (non-finite)
        evaluations are left out and counted in the panel's title.

    Raises:
        ValueError: no rows, rows of several systems, or an unknown ``against``.
    """
    check_choice("against", against, stats.AGAINST)
    by_method = _by_method(rows)
    palette = _colormaps()["tab10"].colors
    fig = _figure(figsize=(3.8 * len(by_method) + 1.2, 4.0))
    axes = fig.subplots(1, len(by_method), squeeze=False, sharey=True)[0]
    for ax, (method, seeds) in zip(axes, by_method.items(), strict=True):
        failed = 0
        for i, (seed, cell) in enumerate(seeds.items()):
            g = np.asarray([r["g"] for r in cell], float)
            if against == "iteration":
                t = np.asarray([r["iteration"] for r in cell])
            else:
                t = np.arange(len(cell))
            finite = np.isfinite(g)
            failed += int((~finite).sum())
            colour = palette[i % len(palette)]
            ax.scatter(t[finite], g[finite], s=10, color=colour, alpha=0.45, label=f"seed {seed}")
            best = np.maximum.accumulate(np.where(finite, g, -np.inf))
            seen = np.isfinite(best)
            ax.step(t[seen], best[seen], where="post", color=colour, linewidth=1.4)
        ax.set_title(f"{method} ({failed} failed)" if failed else method)
        ax.set_xlabel(against)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("g")
    axes[-1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    _caption(
        fig,
        f"{rows[0]['system']}. Points: g of each evaluation; lines: each seed's best g so far "
        "(failed evaluations left out).",
    )
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    return fig


def draw_slice(
    rows: Sequence[dict],
    parameters: Sequence[str] | None = None,
    log: Collection[str] = (),
    bounds: Mapping[str, tuple[float, float]] | None = None,
) -> Figure:
    """g against each parameter in its own units, one panel per parameter, the methods'
    evaluations as points in their colours (``optuna.visualization.plot_slice``).

    Args:
        rows: one system's results rows (:func:`draw_history`).
        parameters: the ``phi`` and ``psi`` names to plot, in order; ``None``: all of them.
        log: the names whose axis is logarithmic (the search space's log dimensions).
        bounds: name -> ``(low, high)``, the search range, which sets its x limits;
            ``None`` or a missing name: matplotlib's limits from the data.

    Returns:
        A ``Figure`` with one axes per parameter (up to four per row, sharing y), each with
        one point collection per method holding its finite evaluations.

    Raises:
        ValueError: no rows, rows of several systems, or an unknown parameter.
    """
    by_method = _by_method(rows)
    names = _parameters(rows, parameters)
    styles = line_styles(by_method)
    cols = min(4, len(names))
    lines = -(-len(names) // cols)
    fig = _figure(figsize=(3.3 * cols + 1.8, 3.1 * lines + 0.6))
    grid = fig.subplots(lines, cols, squeeze=False, sharey=True)
    axes = grid.ravel()
    for ax in axes[len(names) :]:
        fig.delaxes(ax)
    for ax, name in zip(axes, names, strict=False):
        for method, seeds in by_method.items():
            cell = [r for seed_rows in seeds.values() for r in seed_rows]
            g = np.asarray([r["g"] for r in cell], float)
            values = _column(cell, name)
            finite = np.isfinite(g) & np.isfinite(values)
            ax.scatter(
                values[finite],
                g[finite],
                s=10,
                alpha=0.55,
                color=styles[method]["color"],
                label=method,
            )
        if name in log:
            ax.set_xscale("log")
        if bounds is not None and name in bounds:
            ax.set_xlim(*_limits(*bounds[name], name in log))
        ax.set_xlabel(f"{name} (log)" if name in log else name)
        ax.grid(alpha=0.3)
    for row in grid:
        row[0].set_ylabel("g")
    axes[min(cols, len(names)) - 1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1))
    _caption(
        fig,
        f"{rows[0]['system']}. Each point is one evaluation (every seed); "
        "x limits: the search range where given.",
    )
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return fig


def draw_parallel(
    rows: Sequence[dict],
    parameters: Sequence[str] | None = None,
    log: Collection[str] = (),
    bounds: Mapping[str, tuple[float, float]] | None = None,
) -> Figure:
    """Parallel coordinates of the evaluated points coloured by g, one panel per method
    (``optuna.visualization.plot_parallel_coordinate``).

    Each finite evaluation is a polyline through one vertical axis per parameter, at its
    position in the parameter's range (``bounds``, else the rows' min to max; in log space
    for the names in ``log``), the range's ends written at the axis ends. The colour scale
    (viridis, best g brightest) is shared by the panels; the best points are drawn on top.

    Args:
        rows, parameters, log, bounds: as :func:`draw_slice`.

    Returns:
        A ``Figure`` with one axes per method, each holding one ``LineCollection`` of its
        finite evaluations, then the colour bar's axes.

    Raises:
        ValueError: no rows, rows of several systems, an unknown parameter, or no finite g.
    """
    from matplotlib.cm import ScalarMappable
    from matplotlib.collections import LineCollection
    from matplotlib.colors import Normalize

    by_method = _by_method(rows)
    names = _parameters(rows, parameters)
    every_g = np.asarray([r["g"] for r in rows], float)
    if not np.isfinite(every_g).any():
        raise ValueError("no finite g to colour by: every evaluation failed")
    norm = Normalize(float(np.nanmin(every_g)), float(np.nanmax(every_g)))
    cmap = _colormaps()["viridis"]
    ranges = []
    for name in names:
        if bounds is not None and name in bounds:
            low, high = bounds[name]
        else:
            column = _column(rows, name)
            low, high = float(np.nanmin(column)), float(np.nanmax(column))
        ranges.append((low, high))
    position = np.arange(len(names))
    width = max(3.5, 0.8 * len(names) + 1.0) * len(by_method) + 1.2
    fig = _figure(figsize=(width, 4.2), layout="constrained")
    axes = fig.subplots(1, len(by_method), squeeze=False, sharey=True)[0]
    for ax, (method, seeds) in zip(axes, by_method.items(), strict=True):
        cell = [r for seed_rows in seeds.values() for r in seed_rows]
        g = np.asarray([r["g"] for r in cell], float)
        columns = []
        for name, (low, high) in zip(names, ranges, strict=True):
            values = _column(cell, name)
            if name in log:
                values, low, high = np.log(values), np.log(low), np.log(high)
            span = high - low
            columns.append((values - low) / span if span > 0 else np.full_like(values, 0.5))
        u = np.stack(columns, axis=-1)  # (evaluations, parameters)
        keep = np.isfinite(g) & np.isfinite(u).all(axis=-1)
        order = np.argsort(g[keep])  # the best last, drawn on top
        segments = [np.column_stack([position, line]) for line in u[keep][order]]
        lines = LineCollection(segments, colors=cmap(norm(g[keep][order])), linewidths=0.9)
        ax.add_collection(lines)
        ax.vlines(position, 0.0, 1.0, color="0.55", linewidth=0.8)
        for i, (low, high) in enumerate(ranges):
            ax.text(i, 1.02, f"{high:.3g}", ha="center", va="bottom", fontsize=6)
            ax.text(i, -0.02, f"{low:.3g}", ha="center", va="top", fontsize=6)
        ax.set_xlim(-0.3, len(names) - 0.7)
        ax.set_ylim(-0.08, 1.08)
        ax.set_xticks(position, [f"{n} (log)" if n in log else n for n in names])
        ax.tick_params(axis="x", labelrotation=35, labelsize=7)
        ax.set_yticks([])
        failed = int((~keep).sum())
        ax.set_title(f"{method} ({failed} failed)" if failed else method)
    fig.colorbar(ScalarMappable(norm, cmap), ax=list(axes), label="g")
    return fig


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
