"""``python -m experiments.sweep``: adaptive MPPI tuned by each optimiser on the paper's systems.

For each system, the unfinished (method, seed) cells run as one jitted run
(:mod:`amppi.study.cell_groups`): the outer loop of Algorithm 3 is a ``lax.scan`` over
iterations, the methods run in lock-step (their candidates evaluated in one batched call)
and the seeds are a ``vmap``. The run advances in compiled chunks of one length, at most
``--chunk-iterations`` (:func:`~amppi.study.cell_groups.chunk_sizes`); after each, its
carry and history are checkpointed atomically to ``OUT/checkpoints/``, so a killed sweep
loses at most the chunk in flight and a rerun into the same folder resumes
bit-identically (:mod:`amppi.study.resume`; the paper's GP-BO pre-collection likewise,
:mod:`amppi.study.pre_collection`). The chunk's program holds no host callback, so JAX's
persistent cache keeps it for a rerun: progress, the stall watchdog and the
rows' ``elapsed_s`` are fed from Python after each chunk. Each finished cell is written
atomically to ``OUT/cells/`` with a record of its settings; ``manifest.json`` gets each
process's entry when it starts and ends (:mod:`amppi.study.manifest`); at the end
``results.csv``, the whole manifest, ``figure3.png``, ``table2.md`` and ``stats.md`` are
written from every finished cell (:func:`amppi.study.report.write_outputs`).

One sweep writes into a folder at a time (``OUT/.lock``, :mod:`amppi.records.lock`);
``--time-budget``, SIGINT and SIGTERM stop between chunks (:mod:`amppi.study.stopping`);
failed evaluations are counted (:func:`amppi.study.outcome.nonfinite`). The exit
statuses, output files and options are in ``docs/sweep.md``; the executors (``local``,
``ray``) in :mod:`amppi.study.executors`.

Example: ``python -m experiments.sweep --systems pendulum --methods random,bore-mlp``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import shlex
import signal
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from amppi.workarounds import xla_flags  # noqa: E402

xla_flags.configure()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from amppi import compile_cache, multi_device  # noqa: E402
from amppi.compile import compile_side_by_side  # noqa: E402
from amppi.outer_loop import RunResult  # noqa: E402
from amppi.outer_loop.builder import RunPlan, resolve_methods  # noqa: E402
from amppi.records import atomic, host, lock, provenance  # noqa: E402
from amppi.records import rows as result_rows  # noqa: E402
from amppi.records.manifest import code_that_ran  # noqa: E402
from amppi.study import (  # noqa: E402
    cell_groups,
    cells,
    checkpoint,
    executors,
    pre_collection,
    report,
    resume,
    watchdog,
)
from amppi.study.arguments import parse_args  # noqa: E402
from amppi.study.cell_groups import Group, chunk_sizes, plan_groups  # noqa: E402
from amppi.study.config import (  # noqa: E402
    EXIT_FAILED,
    EXIT_TIME_BUDGET,
    EXIT_USAGE,
    SweepConfig,
)
from amppi.study.manifest import recorded_process  # noqa: E402
from amppi.study.outcome import nonfinite, rollouts_per_evaluation, summary  # noqa: E402
from amppi.study.output_folder import (  # noqa: E402
    OutputFolderError,
    check_output_folder,
)
from amppi.study.programs import program  # noqa: E402
from amppi.study.resume import settings  # noqa: E402
from amppi.study.stopping import (  # noqa: E402
    Budget,
    Interrupted,
    StopRequest,
    TimeBudgetReached,
    stop_on_signals,
)
from amppi.tuning.progress import Progress, run_label  # noqa: E402

__all__ = [
    "EXIT_FAILED",
    "EXIT_TIME_BUDGET",
    "EXIT_USAGE",
    "Group",
    "Interrupted",
    "OutputFolderError",
    "StopRequest",
    "SweepConfig",
    "TimeBudgetReached",
    "check_output_folder",
    "main",
    "nonfinite",
    "parse_args",
    "plan_groups",
    "run_group",
    "run_sweep",
    "settings",
    "stop_on_signals",
]


_Progress = Progress  # the run's reporter (amppi.tuning.progress)


def chunk_program(chunks, mesh, n: int):
    """The jitted ``carry -> (carry, history)`` of ``n`` iterations, seeds over ``mesh``."""
    return jax.jit(multi_device.sharded_vmap(functools.partial(chunks.advance, n=n), mesh))


def _host(tree, count: int):
    """The first ``count`` batch entries of a (padded, sharded) pytree, on the host."""
    return jax.device_get(jax.tree.map(lambda leaf: leaf[:count], tree))


def run_plan(config: SweepConfig, methods: Sequence[str]) -> RunPlan:
    """The :class:`~amppi.outer_loop.builder.RunPlan` of ``methods`` under ``config``: the
    builder ``amppi.tune`` uses too, so both construct optimisers and check the initial
    design by one rule."""
    options = {m: config.method_options(m) for m in methods}
    return RunPlan(
        resolve_methods(list(methods), options),
        config.iterations,
        config.num_initial,
        config.initial_design,
        config.batch,
    )


def _chunked_run(config: SweepConfig, system: str, methods: Sequence[str]):
    """The :class:`~amppi.outer_loop.ChunkedRun` of ``methods`` in lock-step on ``system``,
    with no ``on_iteration`` host callback: JAX's persistent cache keeps no such program."""
    return run_plan(config, methods).chunked_run(config.task(system), config.eval_config())


def _start(
    chunks,
    mesh,
    keys,
    count: int,
    progress: Progress,
    save: Callable,
    lengths: set[int],
    pretrain_g=None,
    description: dict | None = None,
) -> tuple:
    """A fresh group: compile ``init`` and the chunk programs of ``lengths`` iterations
    side by side (:func:`amppi.compile.compile_side_by_side`; the chunks are lowered on
    ``init``'s output shapes, which give the same programs as its output), evaluate the
    shared initial design, checkpoint it.

    ``keys`` are the sharded (possibly padded) seed keys, of which ``count`` are real;
    ``pretrain_g`` ``(count, pretrain_size)``, the pre-collection's values
    (:mod:`amppi.study.pre_collection`), or ``None`` where no optimiser asks for one.
    ``description`` (the code's fingerprint and the run's settings) names the programs
    in :mod:`amppi.compile_cache`: where every one is stored there, nothing is traced
    or compiled; where one is missing, all are compiled and stored. ``None``: not kept.

    Returns:
        ``(carry, host history, elapsed seconds per iteration, compiled chunk programs by
        length)``.
    """
    args = (keys,) if pretrain_g is None else (keys, multi_device.shard_batch(pretrain_g, mesh))
    with progress.compiling():

        def lower() -> dict:
            init = jax.jit(multi_device.sharded_vmap(chunks.init, mesh)).lower(*args)
            carry_shapes = init.out_info[0]
            return {"init": init} | {
                n: chunk_program(chunks, mesh, n).lower(carry_shapes) for n in lengths
            }

        compiled = compile_cache.load_or_compile(
            lower, "sweep", description, ["init", *lengths], args
        )
    progress.run_clock()
    carry, design = compiled.pop("init")(*args)
    history = _host(design, count)
    progress(np.arange(chunks.design_size), history.g, history.nonfinite_rollouts)
    elapsed = progress.finished[: chunks.design_size].copy()
    save(carry, history, elapsed)
    return carry, history, elapsed, compiled


def run_group(
    config: SweepConfig,
    group: Group,
    out_dir: Path,
    on_stall: Callable[[float], None] | None = None,
    budget: Budget | None = None,
) -> dict:
    """Compute one group chunk by chunk, checkpointing after each, and write its cells.

    Resumes from the group's checkpoint where there is one
    (see :func:`amppi.study.resume.resume_from`).
    With ``on_stall``, a :class:`~amppi.study.watchdog.StallWatchdog` calls it when no
    chunk finishes for ``config.stall_timeout`` seconds (or 10x the longest idle wait);
    progress and the rows' ``elapsed_s`` are taken after each chunk too (a chunk's
    iterations share its finish time).

    Returns:
        The group's timing for the manifest.

    Raises:
        TimeBudgetReached: ``budget`` does not allow the next chunk; the checkpoint
            holds every chunk done.
        Interrupted: ``budget.stop`` was requested; the checkpoint holds every chunk done.
        CheckpointError: the checkpoint cannot be resumed.
    """
    budget = Budget(None) if budget is None else budget
    path = resume.checkpoint_path(out_dir, group)
    budget.stop.check(f"{group.system} not started")
    if not budget.allows(None):
        raise TimeBudgetReached(f"{group.system} not started")
    manifest = resume.resume_from(config, group, out_dir)
    methods, seeds = (
        (group.methods, group.seeds)
        if manifest is None
        else (tuple(manifest["methods"]), tuple(manifest["seeds"]))
    )
    label = run_label(group.system, len(methods), len(seeds), config.batch)
    progress = Progress(
        config.iterations,
        label,
        config.progress,
        methods=methods,
        rollouts_per_evaluation=rollouts_per_evaluation(config, group.system),
    )
    chunks = _chunked_run(config, group.system, methods)
    mesh = multi_device.local_mesh()
    seed_keys = jnp.stack([jax.random.key(s) for s in seeds])
    keys = multi_device.shard_batch(seed_keys, mesh)
    record = {
        "settings": resume.settings(config, group.system, methods),
        "methods": list(methods),
        "seeds": list(seeds),
        "code": provenance.code_record(),
        "iterations": config.iterations,
        "devices": [d.device_kind for d in jax.devices()],
    }

    def save(carry, history, elapsed) -> None:
        done = len(elapsed)  # iterations; the history holds their evaluations
        checkpoint.save(
            path, _host(carry, len(seeds)), history, elapsed, record | {"iteration": done}
        )

    if manifest is None:
        pretrain_g = None
        if chunks.pretrain_size:
            pretrain_path = pre_collection.path_for(path)

            def check(where: str, estimate_s: float | None) -> None:
                budget.stop.check(where)
                if not budget.allows(estimate_s):
                    raise TimeBudgetReached(where)
                budget.ran_a_chunk = True

            pretrain_g = jnp.asarray(
                pre_collection.collect(
                    chunks.collect,
                    chunks.pretrain_size,
                    mesh,
                    keys,
                    len(seeds),
                    pretrain_path,
                    {k: record[k] for k in ("settings", "methods", "seeds", "code")},
                    pre_collection.chunk_rows(len(methods), config.batch, config.chunk_iterations),
                    check,
                    group.name or group.system,
                )
            )
        lengths = set(chunk_sizes(config.iterations - chunks.design_size, config.chunk_iterations))
        description = {"code": provenance.code_fingerprint(), "settings": record["settings"]}
        carry, history, elapsed, compiled = _start(
            chunks, mesh, keys, len(seeds), progress, save, lengths, pretrain_g, description
        )
        if chunks.pretrain_size:
            pretrain_path.unlink(missing_ok=True)  # the fitted states are in the checkpoint
        resumed_at = 0.0
        budget.ran_a_chunk |= chunks.design_size > 0
    else:
        compiled = {}
        template, _ = jax.eval_shape(jax.vmap(chunks.init), seed_keys)
        host_carry, history, elapsed, _ = checkpoint.load(path, template)
        carry = multi_device.shard_batch(host_carry, mesh)
        resumed_at = float(elapsed[-1]) if len(elapsed) else 0.0
        progress.resume(elapsed)
        progress(np.zeros(0, int), history.g, history.nonfinite_rollouts)  # the run so far
    done = len(elapsed)

    def stopped_at() -> str:
        return (
            f"{group.system} stopped after iteration {done} of {config.iterations}; "
            f"its checkpoint is {path}"
        )

    budget.stop.check(stopped_at())
    sizes = chunk_sizes(config.iterations - done, config.chunk_iterations)
    missing = set(sizes) - compiled.keys()  # a resumed group's: none compiled yet
    if missing:
        with progress.compiling():
            compiled |= compile_side_by_side(
                {n: chunk_program(chunks, mesh, n).lower(carry) for n in missing}
            )
    progress.start()
    if on_stall is not None and config.stall_timeout > 0:
        progress.guard = watchdog.StallWatchdog(config.stall_timeout, on_stall).start()
    rate = None  # the slowest seconds per iteration of this group's chunks so far
    try:
        for n in sizes:
            budget.stop.check(stopped_at())
            if not budget.allows(None if rate is None else rate * n):
                raise TimeBudgetReached(stopped_at())
            chunk_start = time.perf_counter()
            carry, chunk = compiled[n](carry)
            chunk = _host(chunk, len(seeds))
            rate = max(rate or 0.0, (time.perf_counter() - chunk_start) / n)
            budget.ran_a_chunk = True
            # the bar, elapsed_s, the watchdog, the failures
            progress(np.arange(done, done + n), chunk.g, chunk.nonfinite_rollouts)
            history = RunResult(
                *(np.concatenate(parts, axis=2) for parts in zip(history, chunk, strict=True))
            )
            done += n
            elapsed = progress.finished[:done].copy()
            save(carry, history, elapsed)
    finally:
        if progress.guard is not None:
            progress.guard.stop()
        progress.close()
    run_s = progress.now() - resumed_at
    compile_s = progress.compile_s
    cells.write_cells(config, group, out_dir, methods, seeds, history, elapsed)
    resume.remove_checkpoint(out_dir, path)
    return {
        "system": group.system,
        "methods": list(methods),
        "seeds": list(seeds),
        "compile_s": compile_s,
        "run_s": run_s,
        "device": host.description(),
        "code": code_that_ran(),
    }


def run_sweep(
    config: SweepConfig,
    on_stall: Callable[[float], None] | None = None,
    stop: StopRequest | None = None,
) -> list[dict]:
    """Run (or resume) the sweep and write results, manifest, Figure 3 and Table 2.

    The sweep holds ``config.out``'s lock (:func:`amppi.records.lock.hold`) from before
    it reads anything there until it returns, so it is the folder's only writer; the
    temporary files it finds there at start were left by dead writers and are deleted.
    ``on_stall(idle_seconds)`` is called if a local group's run stops making progress
    (``python -m experiments.sweep`` restarts itself; see :mod:`amppi.study.watchdog`).
    ``stop`` (local executor): once requested, the sweep stops at its next safe point
    (:class:`StopRequest`; ``python -m experiments.sweep`` requests it on SIGINT and
    SIGTERM, :func:`stop_on_signals`). After the outputs, one warning line per system
    with a non-finite g or rollout goes to stderr (:func:`nonfinite`).

    Raises:
        OutputFolderError: ``config.out`` cannot be made or written, or is full
            (:func:`check_output_folder`, before anything is compiled).
        FolderLocked: another live process holds ``config.out`` (nothing is read,
            deleted or computed then).
        ResultsError: a finished cell or a checkpoint is corrupt or belongs to other
            settings (nothing is computed then).
        TimeBudgetReached: ``config.time_budget`` stopped the sweep between chunks.
        Interrupted: ``stop`` was requested; every finished chunk is checkpointed and
            every finished cell written.
    """
    out_dir = Path(config.out)
    check_output_folder(out_dir)
    with lock.hold(out_dir):
        return _run_held(config, out_dir, on_stall, stop)


def _run_held(config: SweepConfig, out_dir: Path, on_stall, stop) -> list[dict]:
    """:func:`run_sweep`'s work, ``out_dir``'s lock held."""
    budget = Budget(config.time_budget, stop)
    atomic.remove_stale_temporaries(out_dir)
    cells = cell_groups.cells(config)
    resume.check_finished_cells(config, out_dir)  # before spending compute
    groups = plan_groups(config, out_dir, executors.GROUPING[config.executor])
    if not groups and config.progress:
        print(
            f"{out_dir}: found the run complete (all {len(cells)} cells finished); "
            "nothing to compute, rewriting its outputs",
            file=sys.stderr,
        )
    # tqdm bars in Ray workers would interleave in the driver's log: it shows one bar of cells
    worker_config = (
        config if config.executor == "local" else dataclasses.replace(config, progress=False)
    )
    work = functools.partial(
        run_group,
        worker_config,
        out_dir=out_dir.resolve(),
        on_stall=on_stall if config.executor == "local" else None,
        budget=budget if config.executor == "local" else None,
    )
    report.import_in_background()
    with recorded_process(config, out_dir, groups) as process:  # its entry in manifest.json
        for timing in executors.run(config.executor, work, groups, config.address, config.progress):
            process.timings.append(timing)
        budget.stop.check("every cell is finished, the outputs are not written")
        rows = result_rows.merge_cells(
            out_dir, cells, config.iterations, config.design_size(), config.batch
        )
    results_csv = out_dir / "results.csv"
    report.write_outputs(
        rows, out_dir, [report.source(results_csv, len(rows))], first_ask=config.design_size()
    )
    warnings, _ = nonfinite(config, rows)
    for line in warnings:
        print(line, file=sys.stderr)
    return rows


def main(argv: list[str] | None = None) -> None:
    """The command line. Exit status: 0 done; 1 an error (one line, ``error: ...``);
    2 bad arguments, or ``--out`` held by another live sweep; 3 time budget reached;
    4 finished, its outputs written, but some cell has no finite g (:func:`nonfinite`);
    130 / 143 stopped by SIGINT / SIGTERM at a safe point (:class:`StopRequest`), its
    last line the command that resumes."""
    argv = sys.argv[1:] if argv is None else list(argv)
    config = parse_args(argv)
    jax.config.update("jax_compilation_cache_dir", xla_flags.compilation_cache_dir())
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    print(
        f"device: {jax.default_backend()} {[d.device_kind for d in jax.devices()]}", file=sys.stderr
    )
    resume_command = f"{program('sweep')} {shlex.join(argv)}"
    stop = StopRequest()
    try:  # the Ray executor's driver waits on the cluster: a signal acts on it as usual
        with stop_on_signals(stop) if config.executor == "local" else contextlib.nullcontext():
            rows = run_sweep(
                config, on_stall=functools.partial(watchdog.restart_sweep, argv), stop=stop
            )
    except Interrupted as stopped:
        print(
            f"\n{signal.Signals(stopped.signum).name}: {stopped}; nothing is lost. Resume "
            f"with: {resume_command}",
            file=sys.stderr,
        )
        sys.exit(128 + stopped.signum)
    except lock.FolderLocked as held:
        print(
            f"error: --out {held.folder} is being written by {held.holder}: wait for it "
            "to finish, or choose another --out",
            file=sys.stderr,
        )
        sys.exit(EXIT_USAGE)
    except result_rows.ResultsError as error:
        sys.exit(f"error: {error}")
    except TimeBudgetReached as reached:
        print(
            f"\ntime budget of {config.time_budget:g} s reached: {reached}. Rerun the same command "
            f"to resume:\n  {resume_command}",
            file=sys.stderr,
        )
        sys.exit(EXIT_TIME_BUDGET)
    print(summary(rows, config.out, config=config))
    _, failed = nonfinite(config, rows)
    if failed:
        print(
            f"error: every evaluation of {len(failed)} cell(s) gave a non-finite g "
            f"({', '.join(failed)}): the simulation diverges (NaN or inf in its states or "
            "rewards) for every candidate; check the system's dynamics and its ranges",
            file=sys.stderr,
        )
        sys.exit(EXIT_FAILED)


if __name__ == "__main__":
    main()
