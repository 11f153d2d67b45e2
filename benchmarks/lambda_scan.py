"""g over the MPPI temperature λ on the pendulum, other parameters held: the λ-log control's scan.

The λ-log control (``results/paper/pendulum_lambda_log/``) searches λ log-uniform on
[1e-4, 10] instead of Table 1's linear [0.01, 50]. This script gives the scan that
range rests on: g, the averaged cumulative reward of Algorithm 3
(:func:`amppi.outer_loop.make_evaluate`), as a function of λ over a log grid, with σ_ε and
ψ (the Gamma mean and std of the pendulum's length) held at best observed points of an
earlier run (``results/paper/pendulum/results.csv``, Table 1's ranges):

- ``--points method-best`` (default): each method's best observed point over all its seeds
  and iterations, one point per method;
- ``--points seed-best``: each seed's best observed point of each method (the design of the
  scan REPORT.md quoted), the curve being the mean over the seeds' points.

Every (λ, point) is evaluated with the same key, so the same ``n_e`` episode keys (reset
state and MPPI noise): common random numbers across λ and points. Table 1's sizes (K, T,
episode length) unless overridden. Writes ``scan_<points>.csv`` (one row per point and λ:
g's mean and std over the episodes, the fixed point), ``scan_<points>.png`` (g against λ,
log x-axis, Table 1's and the log control's ranges marked) and ``scan_<points>.md`` (the
curve per method, and each λ's paired difference from Table 1's lower bound λ = 0.01).

    python -m benchmarks.lambda_scan --out results/paper/pendulum_lambda_log/lambda_scan
    python -m benchmarks.lambda_scan --points seed-best --num-episodes 40 --out ...
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from amppi.workarounds import xla_flags  # noqa: E402

xla_flags.configure()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from amppi import envs  # noqa: E402
from amppi.control import MPPIParams  # noqa: E402
from amppi.distributions import GammaParams  # noqa: E402
from amppi.outer_loop import EvalConfig, make_evaluate  # noqa: E402
from benchmarks.common import machine  # noqa: E402

__all__ = [
    "DEFAULT_METHODS",
    "LOG_CONTROL_RANGE",
    "Point",
    "best_points",
    "lambda_grid",
    "main",
    "scan",
]

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "results" / "paper" / "pendulum" / "results.csv"
#: The λ-log control's range (``results/paper/pendulum_lambda_log/manifest.json``'s
#: ``system_options``: ``pendulum.temperature_range=(0.0001,10.0,True)``).
LOG_CONTROL_RANGE = (1e-4, 10.0)
#: The methods whose points the scan REPORT.md quoted used (BORE-MLP, GP-BO homo, TPE).
DEFAULT_METHODS = ("bore-mlp", "gp-homo", "tpe")

FIELDS = [
    "points",
    "method",
    "source_seed",
    "source_iteration",
    "source_g",
    "source_temperature",
    "noise_std",
    "length_mean",
    "length_std",
    "temperature",
    "g_mean",
    "g_std",
    "num_episodes",
    "nonfinite_rollouts",
    "kept_plan_steps",
]


@dataclass(frozen=True)
class Point:
    """A fixed (σ_ε, ψ) of the source run, with where it came from.

    Attributes:
        method, seed, iteration: its row in the source ``results.csv``.
        g: its g there (one evaluation of ``n_e`` episodes under that iteration's key).
        temperature: the λ it had there.
        noise_std, length_mean, length_std: σ_ε and ψ, held over the scan.
    """

    method: str
    seed: int
    iteration: int
    g: float
    temperature: float
    noise_std: float
    length_mean: float
    length_std: float


def _point(row: dict) -> Point:
    phi, psi = json.loads(row["phi"]), json.loads(row["psi"])
    return Point(
        row["method"],
        int(row["seed"]),
        int(row["iteration"]),
        float(row["g"]),
        float(phi["temperature"]),
        float(phi["noise_std"]),
        float(psi["length_mean"]),
        float(psi["length_std"]),
    )


def best_points(rows: Sequence[dict], methods: Sequence[str], per_seed: bool) -> list[Point]:
    """The highest-g row of each method (``per_seed``: of each method and seed).

    Ties keep the first row; non-finite g never wins. Methods keep the order given, seeds
    ascend. Raises ``ValueError`` for a method without rows.
    """
    best: dict[tuple[str, int], dict] = {}
    for row in rows:
        if row["method"] not in methods or not math.isfinite(float(row["g"])):
            continue
        group = (row["method"], int(row["seed"]) if per_seed else -1)
        if group not in best or float(row["g"]) > float(best[group]["g"]):
            best[group] = row
    missing = [m for m in methods if not any(g[0] == m for g in best)]
    if missing:
        raise ValueError(f"no finite rows for {missing} in the source")
    order = sorted(best, key=lambda g: (list(methods).index(g[0]), g[1]))
    return [_point(best[g]) for g in order]


def lambda_grid(low: float, high: float, per_decade: int, include: Sequence[float] = ()) -> list:
    """``per_decade`` log-spaced λ a decade from ``low`` up to ``high``, both ends kept,
    plus ``include`` within them; ascending, without duplicates (to 1e-9 relative)."""
    if not 0 < low < high or per_decade < 1:
        raise ValueError(
            f"need 0 < low < high and per_decade >= 1, got {low}, {high}, {per_decade}"
        )
    first, last = math.log10(low) * per_decade, math.log10(high) * per_decade
    steps = range(math.ceil(first - 1e-9), math.floor(last + 1e-9) + 1)
    values = [low, high, *(10 ** (k / per_decade) for k in steps)]
    values += [v for v in include if low <= v <= high]
    out: list[float] = []
    for v in sorted(values):
        if not out or not math.isclose(v, out[-1], rel_tol=1e-9):
            out.append(float(v))
    return out


def scan(task, config: EvalConfig, points: Sequence[Point], lambdas: Sequence[float], key):
    """Episode returns ``(P, L, n_e)`` and non-finite counts ``(P, L)`` twice (rollouts,
    kept plans) for every point and λ, all under the same ``key``; also compile and run
    seconds."""
    evaluate = make_evaluate(task, config)

    def one(temperature, noise_std, mean, std):
        params = MPPIParams(temperature, noise_std)
        _, metrics = evaluate(key, params, GammaParams(mean[None], std[None]))
        return metrics.returns, metrics.nonfinite_rollouts, metrics.kept_plan_steps

    num_p, num_l = len(points), len(lambdas)
    lam = jnp.tile(jnp.asarray(lambdas, jnp.float32), num_p)
    fixed = {
        name: jnp.repeat(jnp.asarray([getattr(p, name) for p in points], jnp.float32), num_l)
        for name in ("noise_std", "length_mean", "length_std")
    }
    batch = jax.jit(jax.vmap(one))
    args = (lam, fixed["noise_std"], fixed["length_mean"], fixed["length_std"])
    start = time.perf_counter()
    compiled = batch.lower(*args).compile()
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    returns, nonfinite, kept = jax.block_until_ready(compiled(*args))
    run_s = time.perf_counter() - start
    returns = np.asarray(returns, np.float64).reshape(num_p, num_l, -1)
    shape = (num_p, num_l)
    return (
        returns,
        np.asarray(nonfinite).reshape(shape),
        np.asarray(kept).reshape(shape),
        (
            compile_s,
            run_s,
        ),
    )


def _curves(points, returns):
    """Per method: ``(L, n_e)`` returns averaged over its points (episode by episode)."""
    methods = list(dict.fromkeys(p.method for p in points))
    return {
        m: returns[[i for i, p in enumerate(points) if p.method == m]].mean(axis=0) for m in methods
    }


def summary(points, lambdas, returns, reference: float) -> list[str]:
    """A markdown table: per method, g at each λ (mean over its points and the episodes)
    and the paired difference from λ = ``reference`` with its standard error over episodes."""
    ref = int(np.argmin(np.abs(np.log(np.asarray(lambdas) / reference))))
    curves = _curves(points, returns)
    head = "| λ | " + " | ".join(f"{m}: g | Δ vs λ={lambdas[ref]:g} (SE)" for m in curves) + " |"
    lines = [head, "|---|" + "---|---|" * len(curves)]
    for j, lam in enumerate(lambdas):
        cells = []
        for per_episode in curves.values():
            diff = per_episode[j] - per_episode[ref]
            se = diff.std(ddof=1) / math.sqrt(diff.size) if diff.size > 1 else float("nan")
            cells += [f"{per_episode[j].mean():.1f}", f"{diff.mean():+.1f} ({se:.1f})"]
        lines.append(f"| {lam:.3g} | " + " | ".join(cells) + " |")
    lines += ["", "| method | points | best λ on the grid | g there | g at λ=0.01 | g at λ=10 |"]
    lines.append("|---|---|---|---|---|---|")
    for m, per_episode in curves.items():
        g = per_episode.mean(axis=1)
        at = {v: g[int(np.argmin(np.abs(np.log(np.asarray(lambdas) / v))))] for v in (0.01, 10.0)}
        count = sum(p.method == m for p in points)
        lines.append(
            f"| {m} | {count} | {lambdas[int(np.argmax(g))]:.3g} | {g.max():.1f} | "
            f"{at[0.01]:.1f} | {at[10.0]:.1f} |"
        )
    return lines


def write_csv(path: Path, label, points, lambdas, returns, nonfinite, kept) -> None:
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS)
        writer.writeheader()
        for i, p in enumerate(points):
            for j, lam in enumerate(lambdas):
                r = returns[i, j]
                writer.writerow(
                    {
                        "points": label,
                        "method": p.method,
                        "source_seed": p.seed,
                        "source_iteration": p.iteration,
                        "source_g": f"{p.g:.6g}",
                        "source_temperature": f"{p.temperature:.6g}",
                        "noise_std": f"{p.noise_std:.6g}",
                        "length_mean": f"{p.length_mean:.6g}",
                        "length_std": f"{p.length_std:.6g}",
                        "temperature": f"{lam:.6g}",
                        "g_mean": f"{r.mean():.6g}",
                        "g_std": f"{r.std(ddof=1) if r.size > 1 else 0.0:.6g}",
                        "num_episodes": r.size,
                        "nonfinite_rollouts": int(nonfinite[i, j]),
                        "kept_plan_steps": int(kept[i, j]),
                    }
                )


def figure(path: Path, title: str, points, lambdas, returns, table1: tuple) -> None:
    """Top: g against λ (log x), a ±2 SE band over episodes, each single point's source λ
    dotted, Table 1's and the log control's λ ranges as bars along the top. Bottom: the
    paired difference from λ = Table 1's lower bound, zoomed on the good region."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, low_ax) = plt.subplots(
        2, 1, figsize=(7.5, 7.2), sharex=True, gridspec_kw={"height_ratios": [3, 2]}
    )
    lam = np.asarray(lambdas)
    ref = int(np.argmin(np.abs(np.log(lam / table1[0]))))
    top = []
    for method, per_episode in _curves(points, returns).items():
        n = per_episode.shape[1]
        g = per_episode.mean(axis=1)
        se = per_episode.std(axis=1, ddof=1) / math.sqrt(n)
        (line,) = ax.plot(lam, g, marker="o", markersize=3, label=method)
        color = line.get_color()
        ax.fill_between(lam, g - 2 * se, g + 2 * se, color=color, alpha=0.2)
        diff = per_episode - per_episode[ref]
        d, d_se = diff.mean(axis=1), diff.std(axis=1, ddof=1) / math.sqrt(n)
        low_ax.plot(lam, d, marker="o", markersize=3, color=color)
        low_ax.fill_between(lam, d - 2 * d_se, d + 2 * d_se, color=color, alpha=0.2)
        top.append(d.max() + 2 * d_se[int(np.argmax(d))])
        own = [p.temperature for p in points if p.method == method]
        if len(own) == 1:  # one point: mark where it was found
            for a in (ax, low_ax):
                a.axvline(own[0], color=color, linestyle=":", linewidth=1)
    ax.set_xscale("log")
    ax.set_ylabel("g (mean cumulative reward)")
    low_ax.set_xlabel("temperature λ (log scale)")
    low_ax.set_ylabel(f"g(λ) − g({lam[ref]:g}), paired")
    low_ax.axhline(0.0, color="black", linewidth=0.8)
    high = max(10.0, *top) * 1.2
    low_ax.set_ylim(-1.5 * high, high)
    transform = ax.get_xaxis_transform()
    for (a, b), y, label, color in (
        (table1, 1.03, f"Table 1: λ in [{table1[0]:g}, {table1[1]:g}], linear", "tab:gray"),
        (LOG_CONTROL_RANGE, 1.10, "λ-log control: λ in [1e-4, 10], log", "tab:purple"),
    ):
        ax.plot([a, b], [y, y], transform=transform, color=color, linewidth=5, clip_on=False)
        ax.text(a, y + 0.035, label, transform=transform, va="center", fontsize=7, color=color)
        for edge in (a, b):
            for axis in (ax, low_ax):
                axis.axvline(edge, color=color, linestyle="--", linewidth=0.8, alpha=0.7)
    for a in (ax, low_ax):
        a.grid(alpha=0.3, which="both")
    ax.set_xlim(lam[0] / 1.5, lam[-1] * 1.5)
    ax.legend(fontsize=8, loc="lower left", title="(σ_ε, ψ) of", title_fontsize=8)
    ax.set_title(title, fontsize=8, pad=44)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", type=Path, default=SOURCE, help="results.csv of the run")
    parser.add_argument("--methods", default=",".join(DEFAULT_METHODS))
    parser.add_argument("--points", choices=("method-best", "seed-best"), default="method-best")
    parser.add_argument("--lambda-min", type=float, default=1e-4)
    parser.add_argument("--lambda-max", type=float, default=50.0)
    parser.add_argument("--per-decade", type=int, default=4)
    parser.add_argument("--num-episodes", type=int, default=200)
    parser.add_argument("--num-samples", type=int, default=None, help="K (Table 1's)")
    parser.add_argument("--horizon", type=int, default=None, help="T (Table 1's)")
    parser.add_argument("--episode-length", type=int, default=None, help="steps (Table 1's)")
    parser.add_argument("--key", type=int, default=0, help="the evaluation key's seed")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)

    print(machine(), flush=True)
    print(
        "command: python -m benchmarks.lambda_scan "
        + " ".join(sys.argv[1:] if argv is None else argv)
    )
    task = envs.make("pendulum")
    config = EvalConfig(
        num_samples=args.num_samples,
        horizon=args.horizon,
        num_episodes=args.num_episodes,
        episode_length=args.episode_length,
    ).resolve(task)
    with args.source.open() as f:
        rows = [r for r in csv.DictReader(f) if r["system"] == "pendulum"]
    methods = [m for m in args.methods.split(",") if m]
    points = best_points(rows, methods, per_seed=args.points == "seed-best")
    table1 = tuple(task.temperature_range[:2])
    lambdas = lambda_grid(
        args.lambda_min, args.lambda_max, args.per_decade, (*table1, *LOG_CONTROL_RANGE)
    )
    print(
        f"K={config.num_samples} T={config.horizon} steps={config.episode_length} "
        f"n_e={config.num_episodes} key={args.key}; {len(points)} points x {len(lambdas)} λ "
        f"({lambdas[0]:g} .. {lambdas[-1]:g}); points: {args.points} of {methods} from "
        f"{args.source}",
        flush=True,
    )
    for p in points:
        print(
            f"  {p.method} seed {p.seed} iteration {p.iteration}: g {p.g:.1f} at λ "
            f"{p.temperature:.4g}; σ_ε {p.noise_std:.4g}, length mean {p.length_mean:.4g}, "
            f"std {p.length_std:.4g}"
        )
    returns, nonfinite, kept, (compile_s, run_s) = scan(
        task, config, points, lambdas, jax.random.key(args.key)
    )
    print(f"compile {compile_s:.1f} s, run {run_s:.1f} s", flush=True)

    args.out.mkdir(parents=True, exist_ok=True)
    stem = f"scan_{args.points}"
    write_csv(args.out / f"{stem}.csv", args.points, points, lambdas, returns, nonfinite, kept)
    lines = summary(points, lambdas, returns, reference=table1[0])
    header = [
        f"# λ scan, {args.points} points ({', '.join(methods)})",
        "",
        f"`{machine()}`",
        "",
        f"K={config.num_samples}, T={config.horizon}, {config.episode_length} steps, "
        f"n_e={config.num_episodes} episodes (the same keys at every λ and point, key "
        f"{args.key}); compile {compile_s:.1f} s, run {run_s:.1f} s; non-finite rollouts "
        f"{int(nonfinite.sum())}, kept plans {int(kept.sum())}. Δ: the paired difference "
        "from λ = 0.01 (Table 1's lower bound), episode by episode, SE over episodes.",
        "",
    ]
    (args.out / f"{stem}.md").write_text("\n".join(header + lines) + "\n")
    print("\n".join(lines))
    title = (
        f"pendulum: g vs λ at fixed (σ_ε, ψ), {args.points} points of {args.source.parent.name}\n"
        f"K={config.num_samples}, T={config.horizon}, {config.episode_length} steps, "
        f"n_e={config.num_episodes} (the same keys at every λ); bands ±2 SE over episodes"
    )
    figure(args.out / f"{stem}.png", title, points, lambdas, returns, table1)


if __name__ == "__main__":
    main()
