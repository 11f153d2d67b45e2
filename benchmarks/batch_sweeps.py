"""Figure 3 of sweeps run at several ``--batch q``, against iterations and seconds.

Each folder is one ``python -m experiments.sweep --batch q`` run (the same system, methods,
seeds and iterations; q read from its ``manifest.json``), for example::

    for q in 1 4 16; do python -m experiments.sweep --systems pendulum \\
        --methods random,bore-rf,tpe,cmaes --seeds 10 --iterations 50 --batch $q \\
        --out results/batch/pendulum_q$q; done
    python -m benchmarks.batch_sweeps results/batch/pendulum_q{1,4,16} \\
        --out results/batch/pendulum.md --figure results/batch/pendulum.png

For every method and q the table gives, as the mean over seeds:

- Figure 3's metric, the averaged cumulative reward (the mean of g over every evaluation
  up to and including the iteration), at iteration 10 and at the run's last iteration;
- the best g found so far at the same iterations;
- the first iteration at which the q run's mean curve reaches the q = 1 run's end point,
  and the seconds it took (the sweep's ``elapsed_s``, stamped after each iteration, a
  lock-step run's time for all methods at once): the issue's target is q >= 8 reaching it
  in at most 10 iterations;
- the same for the best g found so far against the q = 1 run's final best g.

The figure has one column per method: the averaged cumulative reward against iterations
(top) and against seconds (bottom), one line per q.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from experiments import result_rows, stats

__all__ = ["Run", "first_reaching", "load", "main", "table"]

EARLY = 10  # the iteration budget for a batched run


@dataclass(frozen=True)
class Run:
    """One (method, q): per-iteration curves averaged over seeds.

    Attributes:
        method, batch: the method and its q.
        reward: ``(n,)`` mean over seeds of the averaged cumulative reward per iteration.
        best: ``(n,)`` mean over seeds of the best g found up to each iteration.
        seconds: ``(n,)`` the run's elapsed seconds at the end of each iteration (median
            over the cell's seeds: the lock-step run stamps them all alike).
        seeds: the number of seeds.
    """

    method: str
    batch: int
    reward: np.ndarray
    best: np.ndarray
    seconds: np.ndarray
    seeds: int


def _per_iteration(cell: stats.Cell, values: np.ndarray) -> np.ndarray:
    """``(S, n)``: ``values (S, E)`` at each iteration's last evaluation."""
    if cell.iteration is None:
        return values
    return values[:, np.flatnonzero(np.diff(cell.iteration, append=np.inf) != 0)]


def load(folder: Path) -> list[Run]:
    """The runs of one sweep folder (``results.csv`` and ``manifest.json``)."""
    batch = int(json.loads((folder / "manifest.json").read_text())["config"].get("batch", 1))
    rows = result_rows.read_results(folder / "results.csv")
    elapsed: dict[tuple[str, int], list[float]] = {}
    for r in rows:
        elapsed.setdefault((r["method"], int(r["iteration"])), []).append(float(r["elapsed_s"]))
    runs = []
    for (_, method), cell in stats.seed_curves(rows).items():
        best = _per_iteration(cell, np.fmax.accumulate(np.nan_to_num(cell.g, nan=-np.inf), axis=1))
        n = best.shape[1]
        seconds = np.array([np.median(elapsed[(method, t)]) for t in range(n)])
        runs.append(
            Run(
                method,
                batch,
                np.nanmean(cell.curves, axis=0),
                best.mean(axis=0),
                seconds,
                cell.seeds.size,
            )
        )
    return runs


def first_reaching(curve: np.ndarray, level: float) -> int | None:
    """The first 1-based iteration at which ``curve`` is at least ``level``, else None."""
    hits = np.flatnonzero(curve >= level)
    return int(hits[0]) + 1 if hits.size else None


def table(runs: Sequence[Run]) -> list[str]:
    """The markdown table of the module docstring (each method against its q = 1 run)."""
    reference = {r.method: r for r in runs if r.batch == 1}
    lines = [
        f"| method | q | seeds | Fig. 3 metric at {EARLY} | at the end | best g at {EARLY} | "
        "at the end | iterations (seconds) to q = 1's end point | to q = 1's best g | "
        "the run's seconds |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for run in sorted(runs, key=lambda r: (r.method, r.batch)):
        base = reference.get(run.method)
        if base is None:
            reach = ["no q = 1 run"] * 2
        else:
            reach = [
                _reached(run, first_reaching(run.reward, base.reward[-1])),
                _reached(run, first_reaching(run.best, base.best[-1])),
            ]
        early = min(EARLY, run.reward.size) - 1
        lines.append(
            f"| {run.method} | {run.batch} | {run.seeds} | {run.reward[early]:.1f} | "
            f"{run.reward[-1]:.1f} | {run.best[early]:.1f} | {run.best[-1]:.1f} | "
            f"{reach[0]} | {reach[1]} | {run.seconds[-1]:.0f} |"
        )
    return lines


def _reached(run: Run, iteration: int | None) -> str:
    return f"{iteration} ({run.seconds[iteration - 1]:.0f} s)" if iteration else "not reached"


def figure(runs: Sequence[Run], path: Path) -> None:
    """One column per method: the Figure 3 metric against iterations and seconds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = sorted({r.method for r in runs})
    fig, axes = plt.subplots(2, len(methods), figsize=(3.4 * len(methods), 6), squeeze=False)
    for column, method in enumerate(methods):
        for run in sorted((r for r in runs if r.method == method), key=lambda r: r.batch):
            label = f"q = {run.batch}"
            axes[0][column].plot(np.arange(1, run.reward.size + 1), run.reward, label=label)
            axes[1][column].plot(run.seconds, run.reward, label=label)
        axes[0][column].set_title(method)
        axes[0][column].set_xlabel("iteration")
        axes[1][column].set_xlabel("seconds (the whole lock-step run)")
        for ax in axes[:, column]:
            ax.grid(alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_ylabel("averaged cumulative reward")
    axes[0][-1].legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path, help="sweep folders, one per q")
    parser.add_argument("--out", type=Path, help="write the table here too")
    parser.add_argument("--figure", type=Path, help="write the figure here")
    args = parser.parse_args(argv)
    runs = [run for folder in args.folders for run in load(folder)]
    lines = table(runs)
    print("\n".join(lines))
    if args.out:
        sources = ", ".join(f"`{folder}`" for folder in args.folders)
        args.out.write_text(f"Sweeps: {sources}\n\n" + "\n".join(lines) + "\n")
    if args.figure:
        figure(runs, args.figure)


if __name__ == "__main__":
    main()
