"""Seconds per sweep iteration of each MJX system under each solver setting, in one run.

One iteration of the sweep's adaptive loop (:func:`amppi.outer_loop.make_run`) evaluates the
candidates of ``M`` lock-step methods for ``S`` seeds in one batched call: ``vmap`` over
seeds of ``vmap`` over the ``M`` candidates of ``n_e`` episodes of MPPI (K rollouts of
T control steps per episode step, then the true system's step). This script builds
exactly that program, with ``M`` random-search optimisers standing in for the methods
(their ask and tell cost nothing beside MJX), for each system and each solver preset
(``amppi.envs.<system>.SOLVERS``: ``default`` = the XML's Newton 100 / 50, ``fast`` = the
chosen setting), compiles it once (compile seconds reported apart) and times
``--repeats`` calls of ``--iterations`` iterations each.

An episode is a ``lax.scan`` of identical control steps, so the time of a 200-step
iteration is close to ``200 / L`` times that of an L-step one; ``--episode-length``
(default 200) lets a run measure at L < 200 and report the projected 200-step figure
beside the measured one (the table says which). The projection assumes the solver's
while loop runs as many iterations per physics step late in an episode as early on;
the line search always runs all ``ls_iterations`` steps.

``--seeds 3,10`` times each seed count (a new batch shape: a new compile). ``--mppi-step``
also times one MPPI control step (K, T of Table 1) on one state per setting.

GPU budget (estimates from the issue's per-step figures on an H200, 7 methods x 3 seeds):
a full 200-step iteration costs about 85 s (cheetah) and 157 s (Fetch) with the default
solver, and compiling the Fetch program takes about 100 s, so measure at
``--episode-length 50`` to keep one call of both systems under 8 minutes:

    python -m benchmarks.mjx_solver --seeds 3 --episode-length 50 \\
        --out benchmarks/results/mjx_solver/mjx_solver_h200

``--quick`` shrinks everything (K = 2, T = 2, 2 steps, 1 episode, 1 method, 1 seed) for
the CPU smoke test. Writes ``OUT.md`` (the table) and ``OUT.json`` (every number).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import pathlib
import statistics
import time
from collections.abc import Callable, Sequence

from amppi.workarounds import xla_flags

xla_flags.configure()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from amppi import envs  # noqa: E402
from amppi.envs import mjx_common  # noqa: E402
from amppi.optim import registry  # noqa: E402
from amppi.outer_loop import EvalConfig, make_controller, make_run  # noqa: E402
from benchmarks.common import machine, median_seconds  # noqa: E402
from benchmarks.mjx_systems import mid_params  # noqa: E402

FULL_EPISODE = 200
SWEEP_METHODS = len(registry.NAMES)


@dataclasses.dataclass(frozen=True)
class Sizes:
    """What one timed program evaluates per iteration (``None``: the task's Table 1 value)."""

    methods: int
    seeds: int
    num_episodes: int
    episode_length: int
    num_samples: int | None = None
    horizon: int | None = None


@dataclasses.dataclass(frozen=True)
class Row:
    """One (system, solver, seeds) measurement; seconds unless named otherwise."""

    system: str
    solver: str
    settings: dict
    methods: int
    seeds: int
    num_samples: int
    horizon: int
    num_episodes: int
    episode_length: int
    substeps: int
    batch: int
    compile_s: float
    iteration_s: float
    iteration_200_s: float
    physics_step_ms: float
    mppi_step_ms: float | None
    mppi_compile_s: float | None
    mean_return: float = float("nan")
    episode_std: float = float("nan")
    return_mean_diff: float | None = None
    return_max_diff: float | None = None


def solver_spec(text: str) -> str | mjx_common.SolverSettings:
    """A preset name (``"default"``, ``"fast"``) or ``"ITERATIONS/LS"`` (e.g. ``"2/4"``)."""
    if "/" not in text:
        return text
    iterations, _, ls_iterations = text.partition("/")
    try:
        return mjx_common.SolverSettings(
            iterations=int(iterations), ls_iterations=int(ls_iterations)
        )
    except ValueError as error:
        raise ValueError(f"solver {text!r}: expected a preset name or ITERATIONS/LS") from error


def agreement(row: Row, g: np.ndarray, reference: np.ndarray) -> Row:
    """``row`` with the closed-loop columns: its objective values against the reference's.

    ``g`` and ``reference`` are the ``(S, M, n)`` mean episode returns of the same
    candidates (random search asks the same points whatever the solver) under common
    random numbers (the same reset, noise and theta draws), so their difference is the
    solver's effect on MPPI's closed loop alone.
    """
    diff = np.abs(g - reference)
    return dataclasses.replace(
        row, return_mean_diff=float(diff.mean()), return_max_diff=float(diff.max())
    )


def time_iterations(
    run: Callable, keys, iterations: int, repeats: int
) -> tuple[float, float, object]:
    """``(compile s, median s per iteration, last output)`` of ``jit(vmap(run))`` over keys."""
    start = time.perf_counter()
    compiled = jax.jit(jax.vmap(run)).lower(keys).compile()
    compile_s = time.perf_counter() - start
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        output = jax.block_until_ready(compiled(keys))
        times.append((time.perf_counter() - start) / iterations)
    return compile_s, statistics.median(times), output


def time_mppi_step(task: envs.Task, repeats: int) -> tuple[float, float]:
    """``(compile s, median ms)`` of one jitted MPPI control step at Table 1's K and T."""
    ctrl = make_controller(task)
    params, psi = mid_params(task)
    state = task.env.reset(jax.random.key(0), jnp.asarray(task.true_theta))
    args = (jax.random.key(1), ctrl.init(jax.random.key(0)), state, params, psi)
    start = time.perf_counter()
    compiled = jax.jit(ctrl.step).lower(*args).compile()
    compile_s = time.perf_counter() - start
    return compile_s, 1e3 * median_seconds(compiled, args, repeats)


def bench(
    system: str,
    solver: str,
    sizes: Sizes,
    iterations: int,
    repeats: int,
    mppi_step: bool,
) -> tuple[Row, np.ndarray]:
    """Build the sweep's program for one system, solver and size; time it.

    Returns the row and the ``(S, M, n)`` objective values (mean episode returns) it
    computed, for :func:`agreement`.
    """
    task = envs.make(system, solver=solver_spec(solver), impl="jax")
    config = EvalConfig(
        num_samples=sizes.num_samples,
        horizon=sizes.horizon,
        num_episodes=sizes.num_episodes,
        episode_length=sizes.episode_length,
    ).resolve(task)
    optimisers = [registry.make("random", task.space.ndim, iterations)] * sizes.methods
    run = make_run(task, optimisers, range(sizes.methods), iterations, config)
    keys = jnp.stack([jax.random.key(s) for s in range(sizes.seeds)])
    compile_s, iteration_s, result = time_iterations(run, keys, iterations, repeats)
    g = np.asarray(result.g)
    num_samples, horizon = config.num_samples, config.horizon
    substeps = importlib.import_module(f"amppi.envs.{system}").SUBSTEPS
    depth = sizes.episode_length * (horizon + 1) * substeps
    mppi = time_mppi_step(task, repeats) if mppi_step else (None, None)
    row = Row(
        system=system,
        solver=solver,
        settings=envs.solver_settings(system, solver_spec(solver)),
        methods=sizes.methods,
        seeds=sizes.seeds,
        num_samples=num_samples,
        horizon=horizon,
        num_episodes=sizes.num_episodes,
        episode_length=sizes.episode_length,
        substeps=substeps,
        batch=sizes.methods * sizes.seeds * sizes.num_episodes * (num_samples + 1),
        compile_s=compile_s,
        iteration_s=iteration_s,
        iteration_200_s=iteration_s * FULL_EPISODE / sizes.episode_length,
        physics_step_ms=1e3 * iteration_s / depth,
        mppi_step_ms=mppi[1],
        mppi_compile_s=mppi[0],
        mean_return=float(g.mean()),
        episode_std=float(np.asarray(result.g_std).mean()),
    )
    return row, g


def markdown(rows: Sequence[Row], device: str) -> str:
    """The results table: one row per (system, solver, seeds), against the first solver."""
    base: dict[tuple[str, int], float] = {}
    for r in rows:
        base.setdefault((r.system, r.seeds), r.iteration_s)
    lines = [
        device,
        "",
        "Seconds per sweep iteration (M methods x S seeds x n_e episodes, one batched call); "
        f"*s per {FULL_EPISODE}-step it.* is measured where steps = {FULL_EPISODE}, else "
        f"projected as measured x {FULL_EPISODE} / steps. *ms / phys step* = iteration time "
        "/ (steps x (T + 1) x substeps), the latency of one batched physics step. "
        "*closed loop*: the M x S candidates' mean return (random search asks the same points "
        "under every solver; common random numbers), the mean episode std within a candidate, "
        "and the mean / largest absolute difference of a candidate's mean return from the "
        "first solver's.",
        "",
        "| system | solver | iterations / ls | M | S | K | T | n_e | steps | batch | compile s "
        f"| s per it. (measured) | s per {FULL_EPISODE}-step it. | ms / phys step | speed-up "
        "| MPPI step ms | closed loop: mean return | episode std | mean / largest diff |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        speedup = base.get((r.system, r.seeds))
        cells = [
            r.system,
            r.solver,
            f"{r.settings['solver']} {r.settings['iterations']} / {r.settings['ls_iterations']}",
            str(r.methods),
            str(r.seeds),
            str(r.num_samples),
            str(r.horizon),
            str(r.num_episodes),
            str(r.episode_length),
            str(r.batch),
            f"{r.compile_s:.1f}",
            f"{r.iteration_s:.3f}",
            f"{r.iteration_200_s:.2f}",
            f"{r.physics_step_ms:.3f}",
            f"{speedup / r.iteration_s:.2f}x",
            "n/a" if r.mppi_step_ms is None else f"{r.mppi_step_ms:.2f}",
            f"{r.mean_return:.4g}",
            f"{r.episode_std:.3g}",
            "—"
            if r.return_max_diff is None
            else f"{r.return_mean_diff:.3g} / {r.return_max_diff:.3g}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--systems", default=",".join(envs.MJX_SYSTEMS))
    parser.add_argument(
        "--solvers",
        default="default,fast",
        help="preset names or ITERATIONS/LS (e.g. 2/4, Newton), compared; the first is the "
        "reference of the speed-up and closed-loop columns",
    )
    parser.add_argument("--seeds", default="3", help="comma-separated seed counts, e.g. 3,10")
    parser.add_argument(
        "--methods", type=int, default=SWEEP_METHODS, help="lock-step candidates per seed"
    )
    parser.add_argument("--num-episodes", type=int, default=10)
    parser.add_argument("--episode-length", type=int, default=FULL_EPISODE)
    parser.add_argument("--iterations", type=int, default=1, help="iterations per timed call")
    parser.add_argument("--repeats", type=int, default=1, help="timed calls (median)")
    parser.add_argument("--mppi-step", action="store_true", help="also time one MPPI step")
    parser.add_argument("--quick", action="store_true", help="tiny sizes (CPU smoke test)")
    parser.add_argument("--out", default="benchmarks/results/mjx_solver/mjx_solver")
    args = parser.parse_args(argv)
    for name in ("methods", "num_episodes", "episode_length", "iterations", "repeats"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    try:
        args.seed_counts = [int(s) for s in args.seeds.split(",")]
    except ValueError:
        parser.error(f"--seeds must be comma-separated integers, got {args.seeds!r}")
    if min(args.seed_counts) < 1:
        parser.error(f"--seeds must be >= 1, got {args.seeds!r}")
    unknown = [s for s in args.systems.split(",") if s not in envs.MJX_SYSTEMS]
    if unknown:
        parser.error(f"--systems: {unknown} are not MJX systems ({', '.join(envs.MJX_SYSTEMS)})")
    return args


def main(argv: Sequence[str] | None = None) -> list[Row]:
    args = parse_args(argv)
    device = machine(f"mujoco {mujoco.__version__}")
    print(device, flush=True)
    rows = []
    for system in args.systems.split(","):
        for seeds in args.seed_counts:
            if args.quick:
                sizes = Sizes(1, 1, 1, 2, num_samples=2, horizon=2)
            else:
                sizes = Sizes(args.methods, seeds, args.num_episodes, args.episode_length)
            reference = None
            for solver in args.solvers.split(","):
                row, g = bench(system, solver, sizes, args.iterations, args.repeats, args.mppi_step)
                reference = g if reference is None else reference
                row = agreement(row, g, reference)
                print(
                    f"{system} {solver} S={row.seeds}: compile {row.compile_s:.1f} s, "
                    f"{row.iteration_s:.3f} s per iteration ({row.episode_length} steps), "
                    f"{row.physics_step_ms:.3f} ms per physics step, mean return "
                    f"{row.mean_return:.4f} (largest difference from {args.solvers.split(',')[0]}: "
                    f"{row.return_max_diff:.3g})",
                    flush=True,
                )
                rows.append(row)
                write(pathlib.Path(args.out), rows, device, args)
            if args.quick:
                break
    print(markdown(rows, device))
    return rows


def write(out: pathlib.Path, rows: Sequence[Row], device: str, args: argparse.Namespace) -> None:
    """``OUT.md`` and ``OUT.json`` of the rows so far (rewritten after every row, so a run
    stopped by a wall-clock limit keeps what it measured)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".md").write_text(markdown(rows, device))
    payload = {"device": device, "args": vars(args), "rows": [dataclasses.asdict(r) for r in rows]}
    out.with_suffix(".json").write_text(json.dumps(payload, indent=2) + "\n")


if __name__ == "__main__":
    main()
