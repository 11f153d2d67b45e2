"""Each method's final choice re-evaluated on fresh episodes: the score a user would get.

Table 2's ``R_max`` is the largest of a method's noisy evaluations of g, so it rewards
the luckiest draw as much as a good point. Here every (system, method, seed) hands in
its **best observed point**, the ``x`` of its largest ``g``, and that point is evaluated
again on ``--episodes`` fresh episodes. The keys come from a stream no sweep draws from
(:data:`FRESH_STREAM`) and are the same for every method of a seed (common random
numbers), so seed ``s`` of two methods is a matched pair and the methods are compared
seed by seed (Wilcoxon signed-rank, :func:`experiments.stats.paired_test_p`).

The sizes of an evaluation (K, T, episode length) and the system options are the
sweep's, read from its ``manifest.json``; only ``n_e`` changes.

    python -m experiments.final_choice results/paper/pendulum --episodes 100

writes ``final_choice.csv`` (one row per system, method and seed) and ``final_choice.md``
(per system, every method's mean over seeds with a bootstrap interval and the paired p
that the best method is ahead) into the sweep folder, or into ``--out``.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from experiments import result_rows
from experiments.stats.bootstrap import (
    DEFAULT_LEVEL,
    DEFAULT_RESAMPLES,
    bootstrap_means,
    cell_rng,
    percentile_interval,
)
from experiments.stats.significance import paired_test_p

__all__ = ["FRESH_STREAM", "best_observed", "main", "markdown", "reevaluate"]

FRESH_STREAM = 0x5EED_F1A1  # fold_in(key(seed), this): episodes no sweep evaluates
COLUMNS = ("system", "method", "seed", "x", "g_observed", "g_fresh", "g_fresh_std", "episodes")


def best_observed(rows: Sequence[dict]) -> dict[tuple[str, str, int], dict]:
    """Per (system, method, seed), the row of its largest finite ``g``.

    Raises:
        ValueError: a (system, method, seed) has no finite ``g``.
    """
    best: dict[tuple[str, str, int], dict] = {}
    seen = set()
    for r in rows:
        key = (r["system"], r["method"], int(r["seed"]))
        seen.add(key)
        if np.isfinite(r["g"]) and (key not in best or r["g"] > best[key]["g"]):
            best[key] = r
    missing = sorted(seen - set(best))
    if missing:
        raise ValueError(f"no finite g to choose from in {missing}")
    return dict(sorted(best.items()))


def _task_and_sizes(system: str, config: dict, episodes: int):
    from amppi import envs
    from amppi.loop import EvalConfig

    options = {key: value for s, key, value in config.get("system_options", []) if s == system}
    task = envs.make(system, **options)
    sizes = EvalConfig(
        num_samples=config.get("num_samples"),
        horizon=config.get("horizon"),
        num_episodes=episodes,
        episode_length=config.get("episode_length"),
    )
    return task, sizes


def reevaluate(
    choices: dict[tuple[str, str, int], dict], config: dict, episodes: int
) -> list[dict]:
    """Evaluate every chosen ``x`` on ``episodes`` fresh episodes, one batched call a system.

    Args:
        choices: :func:`best_observed`'s output.
        config: the sweep's manifest ``config`` (sizes and system options).
        episodes: the fresh episodes per point (n_e of this evaluation).

    Returns:
        One row per choice (:data:`COLUMNS`): ``g_fresh`` the mean return over the fresh
        episodes, ``g_fresh_std`` their std.
    """
    import jax
    import jax.numpy as jnp

    from amppi.loop import make_evaluate

    out = []
    for system in sorted({s for s, _, _ in choices}):
        keys = [k for k in choices if k[0] == system]
        task, sizes = _task_and_sizes(system, config, episodes)
        evaluate = make_evaluate(task, sizes)

        def fresh(seed, x, task=task, evaluate=evaluate):
            key = jax.random.fold_in(jax.random.key(seed), FRESH_STREAM)
            g, metrics = evaluate(key, *task.decode(x))
            return g, jnp.std(metrics.returns)

        xs = jnp.asarray([choices[k]["x"] for k in keys], dtype=jnp.float32)
        seeds = jnp.asarray([k[2] for k in keys], dtype=jnp.uint32)
        g, std = jax.jit(jax.vmap(fresh))(seeds, xs)
        for k, gi, si in zip(keys, np.asarray(g), np.asarray(std), strict=True):
            out.append(
                {
                    "system": k[0],
                    "method": k[1],
                    "seed": k[2],
                    "x": json.dumps([float(v) for v in choices[k]["x"]]),
                    "g_observed": float(choices[k]["g"]),
                    "g_fresh": float(gi),
                    "g_fresh_std": float(si),
                    "episodes": episodes,
                }
            )
    return out


def markdown(
    rows: Sequence[dict],
    resamples: int = DEFAULT_RESAMPLES,
    level: float = DEFAULT_LEVEL,
    seed: int = 0,
) -> str:
    """Per system, each method's re-evaluated return over seeds, best first.

    Columns: the mean over seeds of ``g_fresh`` with its percentile-bootstrap interval,
    the mean of the same seeds' ``g_observed`` (the value the choice was made on: its
    excess over ``g_fresh`` is the luck of the draw), and the one-sided paired p that the
    best method's choices are ahead (uncorrected, descriptive).
    """
    by_cell: dict[tuple[str, str], dict[int, dict]] = defaultdict(dict)
    for r in rows:
        by_cell[(r["system"], r["method"])][int(r["seed"])] = r
    pct = f"{100 * level:g} %"
    blocks = []
    for system in sorted({s for s, _ in by_cell}):
        cells = {m: by_cell[(s, m)] for s, m in by_cell if s == system}
        means = {m: np.mean([r["g_fresh"] for r in c.values()]) for m, c in cells.items()}
        order = sorted(cells, key=lambda m: (-means[m], m))
        best = cells[order[0]]
        episodes = sorted({int(r["episodes"]) for c in cells.values() for r in c.values()})
        lines = [
            f"### {system}: best observed point, re-evaluated on "
            f"{', '.join(map(str, episodes))} fresh episodes",
            "",
            f"| method | seeds | re-evaluated mean [{pct} CI] | observed g of the choice "
            "| p best ahead (paired) |",
            "|---|---|---|---|---|",
        ]
        for m in order:
            cell = cells[m]
            fresh = np.array([cell[s]["g_fresh"] for s in sorted(cell)])
            low, high = percentile_interval(
                bootstrap_means(cell_rng(seed, system, m, "final"), fresh, resamples), level
            )
            common = sorted(set(cell) & set(best))
            if m == order[0]:
                p = "—"
            else:
                p = paired_test_p(
                    np.array([best[s]["g_fresh"] for s in common]),
                    np.array([cell[s]["g_fresh"] for s in common]),
                )
                p = f"{p:.2g}"
            observed = np.mean([cell[s]["g_observed"] for s in cell])
            name = f"**{m}** (best)" if m == order[0] else m
            lines.append(
                f"| {name} | {fresh.size} | {fresh.mean():.1f} [{low:.1f}, {high:.1f}] "
                f"| {observed:.1f} | {p} |"
            )
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks) + "\n"


def _to_csv(rows: Sequence[dict]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m experiments.final_choice", description=__doc__.splitlines()[0]
    )
    parser.add_argument("sweep", type=Path, help="a sweep folder (results.csv, manifest.json)")
    parser.add_argument(
        "--episodes", type=int, default=100, help="fresh episodes per point (default: 100)"
    )
    parser.add_argument(
        "--methods", default=None, help="comma-separated methods (default: every one)"
    )
    parser.add_argument("--out", type=Path, default=None, help="folder (default: the sweep's)")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    try:
        rows = result_rows.read_results(args.sweep / "results.csv")
        manifest = args.sweep / "manifest.json"
        if not manifest.is_file():
            raise ValueError(f"{manifest} is missing: the sweep's sizes are unknown")
        config = json.loads(manifest.read_text())["config"]
        if args.methods:
            wanted = set(args.methods.split(","))
            unknown = wanted - {r["method"] for r in rows}
            if unknown:
                raise ValueError(f"--methods: {sorted(unknown)} not in {args.sweep}")
            rows = [r for r in rows if r["method"] in wanted]
        out_rows = reevaluate(best_observed(rows), config, args.episodes)
    except (result_rows.ResultsError, ValueError) as error:
        sys.exit(f"error: {error}")
    out = args.out or args.sweep
    out.mkdir(parents=True, exist_ok=True)
    result_rows.write_atomic(out / "final_choice.csv", _to_csv(out_rows))
    result_rows.write_atomic(out / "final_choice.md", markdown(out_rows))
    print(f"{len(out_rows)} choices re-evaluated; {out / 'final_choice.md'}")


if __name__ == "__main__":
    main()
