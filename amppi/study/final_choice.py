"""Each method's final choice re-evaluated on fresh episodes: the score a user would get.

Table 2's ``R_max`` is the largest of a method's noisy evaluations of g, so it rewards
the luckiest draw as much as a good point. Here every (system, method, seed) hands in
its final choice, and that point is evaluated again on ``--episodes`` fresh episodes.
Two choices are scored:

- ``best_observed``: the ``x`` of its largest observed ``g`` (every method);
- ``model_ranked``: for a method with a model (``Optimiser.recommend``: BORE, GP-BO, TPE,
  CMA-ES), the point that model ranks best once it has seen the whole run
  (:func:`model_ranked`): the run's optimiser states are rebuilt from its history (the
  same ``init`` keys and pre-collected points, every row told in order) and asked.

The fresh keys come from a stream no sweep draws from (:data:`FRESH_STREAM`) and are the
same for every method of a seed (common random numbers), so seed ``s`` of two methods is a
matched pair and the methods are compared seed by seed (Wilcoxon signed-rank,
:func:`amppi.analysis.stats.paired_test_p`).

The sizes of an evaluation (K, T, episode length), the system options and the methods'
options are the sweep's, read from its ``manifest.json``; only ``n_e`` changes. The
models are rebuilt by this code: a run made by other code (its manifest's ``code``) is
named in the output, and ``--set METHOD.KEY=VALUE`` overrides a method's options (e.g.
``--set gp-homo.hyperparameters=online`` for a GP-BO run made before the paper's
pre-fitted protocol was the default).

    python -m experiments.final_choice results/paper/pendulum --episodes 100

writes ``final_choice.csv`` (one row per choice, system, method and seed) and
``final_choice.md`` (per system and choice, every method's mean over seeds with a
bootstrap interval and the paired p that the best method is ahead) into the sweep folder,
or into ``--out``.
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

from amppi.analysis.stats.bootstrap import (
    DEFAULT_LEVEL,
    DEFAULT_RESAMPLES,
    bootstrap_means,
    cell_rng,
    percentile_interval,
)
from amppi.analysis.stats.significance import paired_test_p
from amppi.records import atomic
from amppi.records import rows as result_rows
from amppi.records.provenance import code_fingerprint
from amppi.study.arguments import parse_option
from amppi.study.programs import program

__all__ = [
    "CHOICES",
    "FRESH_STREAM",
    "RECOMMEND_STREAM",
    "best_observed",
    "main",
    "markdown",
    "model_ranked",
    "reevaluate",
]

#: ``fold_in(key(seed), this)``: the fresh episodes, ones no sweep evaluates.
FRESH_STREAM = 0x5EED_F1A1
#: ``fold_in(key(seed), this)``, then the method's stream: the rebuilt model's keys.
RECOMMEND_STREAM = 0x5EED_F1A2
#: ``--choices``: the best observed point, and each model's own ranked choice.
CHOICES = ("best_observed", "model_ranked")
COLUMNS = (
    "system",
    "choice",
    "method",
    "seed",
    "x",
    "g_observed",
    "g_fresh",
    "g_fresh_std",
    "episodes",
)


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


def _tuples(value):
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def _sweep_config(config: dict, overrides: Sequence[tuple[str, str, object]] = ()):
    """The manifest's ``config`` as a :class:`~amppi.study.config.SweepConfig`, its
    method options updated by ``overrides`` ``(method, key, value)``."""
    import dataclasses

    from amppi.study.config import SweepConfig

    names = {f.name for f in dataclasses.fields(SweepConfig)}
    fields = {k: v for k, v in config.items() if k in names}
    for key in ("systems", "methods"):
        fields[key] = tuple(fields.get(key, ()))
    seeds = fields.get("seeds")
    if isinstance(seeds, list):  # amppi.tune's saved folder lists its seeds
        if seeds != list(range(len(seeds))):
            raise ValueError(
                f"this run's seeds are {seeds}; final_choice re-evaluates runs of seeds "
                "0 .. n-1 (the sweep's), whose episodes it derives from the seed"
            )
        fields["seeds"] = len(seeds)
    for key in ("options", "system_options"):  # JSON's lists back to the tuples given
        fields[key] = tuple((a, b, _tuples(value)) for a, b, value in fields.get(key, ()))
    options = {(m, k): v for m, k, v in fields.get("options", ())}
    options.update({(m, k): v for m, k, v in overrides})
    fields["options"] = tuple((m, k, v) for (m, k), v in options.items())
    fields["progress"] = False
    return SweepConfig(**fields)


def _histories(rows: Sequence[dict], system: str, methods: Sequence[str], seeds: Sequence[int]):
    """``x (seeds, methods, n, d)`` and ``g (seeds, methods, n)`` in the order they were told.

    Raises:
        ValueError: a cell is missing or holds another number of rows than the others.
    """
    cells: dict[tuple[str, int], list[dict]] = defaultdict(list)
    for r in rows:
        if r["system"] == system:
            cells[(r["method"], int(r["seed"]))].append(r)
    sizes = {len(cells.get((m, s), ())) for m in methods for s in seeds}
    if len(sizes) != 1 or 0 in sizes:
        raise ValueError(
            f"{system}: every (method, seed) cell must be complete and of one size to "
            f"rebuild its model, got sizes {sorted(sizes)}"
        )
    order = [
        [
            sorted(cells[(m, s)], key=lambda r: (int(r["iteration"]), int(r.get("batch_index", 0))))
            for m in methods
        ]
        for s in seeds
    ]
    x = np.asarray([[[r["x"] for r in cell] for cell in seed] for seed in order], np.float32)
    g = np.asarray([[[r["g"] for r in cell] for cell in seed] for seed in order], np.float32)
    return x, g


def model_ranked(
    rows: Sequence[dict],
    config: dict,
    overrides: Sequence[tuple[str, str, object]] = (),
) -> dict[tuple[str, str, int], dict]:
    """Per (system, method, seed) of a method with a model, the point it ranks best.

    The run's final optimiser states are rebuilt from its history: each seed's optimisers
    start as the sweep's did (:meth:`~amppi.outer_loop.builder.RunPlan.steps`, the same
    ``init`` keys), those that fit once on pre-collected points get the same points
    (:func:`~amppi.optim.pretraining.pretrain_states`, evaluated again under the run's
    keys), and every row is told in the order it was evaluated. Each state is then given
    to ``Optimiser.recommend`` with the key ``fold_in(fold_in(key(seed),
    RECOMMEND_STREAM), method stream)``. Methods without a model (random search) are left
    out. What an ask kept in a state is not replayed: a model ``recommend`` refits is
    fitted on the whole history, as the method's next ask would fit it.

    Args:
        rows: the sweep's ``results.csv`` rows.
        config: the sweep's manifest ``config``.
        overrides: ``(method, key, value)`` options that replace the manifest's.

    Returns:
        Rows shaped as :func:`best_observed`'s: ``x`` the recommended point, ``g`` its
        observed value where it is a told point, else NaN.
    """
    sweep_config = _sweep_config(config, overrides)
    out: dict[tuple[str, str, int], dict] = {}
    for system in sorted({r["system"] for r in rows}):
        out.update(_rank_system([r for r in rows if r["system"] == system], sweep_config, system))
    return dict(sorted(out.items()))


def _rank_system(rows: Sequence[dict], sweep_config, system: str) -> dict:
    """:func:`model_ranked` for one system's rows, all its seeds in one batched call."""
    import jax
    import jax.numpy as jnp

    from amppi.optim.batch import tell_batch
    from amppi.optim.pretraining import pretrain_states
    from amppi.outer_loop import make_evaluate
    from amppi.study.sweep import run_plan

    present = sorted({r["method"] for r in rows})
    seeds = sorted({int(r["seed"]) for r in rows})
    task = sweep_config.task(system)
    dim = task.space.ndim
    plan = run_plan(sweep_config, present)
    built = plan.optimisers(dim)
    ranked = [i for i, opt in enumerate(built) if opt.recommend is not None]
    if not ranked:
        return {}
    optimisers = [built[i] for i in ranked]
    methods = [present[i] for i in ranked]
    streams = [plan.methods[i].stream for i in ranked]
    x_told, g_told = _histories(rows, system, methods, seeds)
    steps = plan.steps(dim)
    evaluate = make_evaluate(task, sweep_config.eval_config().resolve(task))

    def pretrain_g(keys, x):
        return jax.vmap(lambda key, u: evaluate(key, *task.decode(u))[0])(keys, x)

    def recommend_seed(key, x, g):
        started = steps.start(key).states
        states = [started[i] for i in ranked]
        states, _ = pretrain_states(key, optimisers, streams, states, pretrain_g, dim)
        base = jax.random.fold_in(key, RECOMMEND_STREAM)
        chosen = []
        for m, (opt, state) in enumerate(zip(optimisers, states, strict=True)):
            told = tell_batch(opt, state, x[m], g[m])  # every row, in order
            chosen.append(opt.recommend(jax.random.fold_in(base, streams[m]), told))
        return jnp.stack(chosen)

    keys = jnp.stack([jax.random.key(s) for s in seeds])
    points = np.asarray(jax.jit(jax.vmap(recommend_seed))(keys, x_told, g_told))
    out = {}
    for si, seed in enumerate(seeds):
        for m, method in enumerate(methods):
            x = points[si, m]
            hit = np.flatnonzero(np.all(x_told[si, m] == x[None], axis=1))
            g = float(g_told[si, m, hit[0]]) if hit.size else float("nan")
            out[(system, method, seed)] = {"x": [float(v) for v in x], "g": g}
    return out


def reevaluate(
    choices: dict[tuple[str, str, int], dict],
    config: dict,
    episodes: int,
    choice: str = "best_observed",
) -> list[dict]:
    """Evaluate every chosen ``x`` on ``episodes`` fresh episodes, one batched call a system.

    Args:
        choices: :func:`best_observed`'s or :func:`model_ranked`'s output.
        config: the sweep's manifest ``config`` (sizes and system options).
        episodes: the fresh episodes per point (n_e of this evaluation).
        choice: the rows' ``choice`` (one of :data:`CHOICES`).

    Returns:
        One row per choice (:data:`COLUMNS`): ``g_fresh`` the mean return over the fresh
        episodes, ``g_fresh_std`` their std.
    """
    import jax
    import jax.numpy as jnp

    from amppi.outer_loop import make_evaluate
    from amppi.study import cell_groups

    out = []
    for system in sorted({s for s, _, _ in choices}):
        keys = [k for k in choices if k[0] == system]
        task, sizes = cell_groups.run_settings(config, system, episodes)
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
                    "choice": choice,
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


_TITLES = {
    "best_observed": "best observed point",
    "model_ranked": "the point its model ranks best",
}


def markdown(
    rows: Sequence[dict],
    resamples: int = DEFAULT_RESAMPLES,
    level: float = DEFAULT_LEVEL,
    seed: int = 0,
) -> str:
    """Per system and choice, each method's re-evaluated return over seeds, best first.

    Columns: the mean over seeds of ``g_fresh`` with its percentile-bootstrap interval,
    the mean of the same seeds' ``g_observed`` (the value the choice was made on: its
    excess over ``g_fresh`` is the luck of the draw; "—" where a choice is not a told
    point, as CMA-ES's mean), and the one-sided paired p that the best method's choices
    are ahead (uncorrected, descriptive). Rows without a ``choice`` are best observed.
    """
    by_cell: dict[tuple[str, str, str], dict[int, dict]] = defaultdict(dict)
    for r in rows:
        choice = r.get("choice") or "best_observed"
        by_cell[(r["system"], choice, r["method"])][int(r["seed"])] = r
    pct = f"{100 * level:g} %"
    blocks = []
    groups = sorted({(s, c) for s, c, _ in by_cell}, key=lambda sc: (sc[0], CHOICES.index(sc[1])))
    for system, choice in groups:
        cells = {m: by_cell[(s, c, m)] for s, c, m in by_cell if (s, c) == (system, choice)}
        means = {m: np.mean([r["g_fresh"] for r in c.values()]) for m, c in cells.items()}
        order = sorted(cells, key=lambda m: (-means[m], m))
        best = cells[order[0]]
        episodes = sorted({int(r["episodes"]) for c in cells.values() for r in c.values()})
        lines = [
            f"### {system}: {_TITLES[choice]}, re-evaluated on "
            f"{', '.join(map(str, episodes))} fresh episodes",
            "",
            f"| method | seeds | re-evaluated mean [{pct} CI] | observed g of the choice "
            "| p best ahead (paired) |",
            "|---|---|---|---|---|",
        ]
        stream = "final" if choice == "best_observed" else choice
        for m in order:
            cell = cells[m]
            fresh = np.array([cell[s]["g_fresh"] for s in sorted(cell)])
            low, high = percentile_interval(
                bootstrap_means(cell_rng(seed, system, m, stream), fresh, resamples), level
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
            observed = np.array([float(cell[s]["g_observed"]) for s in cell])
            shown = f"{observed.mean():.1f}" if np.all(np.isfinite(observed)) else "—"
            name = f"**{m}** (best)" if m == order[0] else m
            lines.append(
                f"| {name} | {fresh.size} | {fresh.mean():.1f} [{low:.1f}, {high:.1f}] "
                f"| {shown} | {p} |"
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
    """The command line (``python -m experiments.final_choice --help``)."""
    """The command line (``python -m experiments.final_choice --help``)."""
    parser = argparse.ArgumentParser(
        prog=program("final_choice"), description=__doc__.splitlines()[0]
    )
    parser.add_argument("sweep", type=Path, help="a sweep folder (results.csv, manifest.json)")
    parser.add_argument(
        "--episodes", type=int, default=100, help="fresh episodes per point (default: 100)"
    )
    parser.add_argument(
        "--methods", default=None, help="comma-separated methods (default: every one)"
    )
    parser.add_argument("--out", type=Path, default=None, help="folder (default: the sweep's)")
    parser.add_argument(
        "--choices",
        default=",".join(CHOICES),
        help=f"comma-separated, from: {', '.join(CHOICES)} (default: both)",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        type=parse_option,
        action="append",
        default=[],
        metavar="METHOD.KEY=VALUE",
        help="a method option for rebuilding its model, replacing the manifest's (repeatable)",
    )
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    choices = args.choices.split(",")
    if not choices or set(choices) - set(CHOICES):
        parser.error(f"--choices: expected some of {', '.join(CHOICES)}, got {args.choices!r}")
    try:
        rows = result_rows.read_results(args.sweep / "results.csv")
        manifest_path = args.sweep / "manifest.json"
        if not manifest_path.is_file():
            raise ValueError(f"{manifest_path} is missing: the sweep's sizes are unknown")
        manifest = json.loads(manifest_path.read_text())
        config = manifest["config"]
        if args.methods:
            wanted = set(args.methods.split(","))
            unknown = wanted - {r["method"] for r in rows}
            if unknown:
                raise ValueError(f"--methods: {sorted(unknown)} not in {args.sweep}")
            rows = [r for r in rows if r["method"] in wanted]
        out_rows = []
        if "best_observed" in choices:
            out_rows += reevaluate(best_observed(rows), config, args.episodes)
        if "model_ranked" in choices:
            made_by = manifest.get("code", {}).get("amppi_sha256")
            if made_by and made_by != code_fingerprint():
                print(
                    f"note: {args.sweep} was made by other amppi code ({made_by[:12]}); its "
                    "models are rebuilt by this code",
                    file=sys.stderr,
                )
            ranked = model_ranked(rows, config, args.overrides)
            out_rows += reevaluate(ranked, config, args.episodes, choice="model_ranked")
    except (result_rows.ResultsError, ValueError) as error:
        sys.exit(f"error: {error}")
    out = args.out or args.sweep
    out.mkdir(parents=True, exist_ok=True)
    atomic.write_atomic(out / "final_choice.csv", _to_csv(out_rows))
    atomic.write_atomic(out / "final_choice.md", markdown(out_rows))
    print(f"{len(out_rows)} choices re-evaluated; {out / 'final_choice.md'}")


if __name__ == "__main__":
    main()
