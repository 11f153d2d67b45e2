"""``python -m experiments.sweep``: adaptive MPPI tuned by each optimiser on the paper's systems.

For each system, the unfinished (method, seed) cells run as one jitted run: the
outer loop of Algorithm 3 is a ``lax.scan`` over iterations, the methods run in
lock-step (their candidates evaluated in one batched call) and the seeds are a
``vmap``. The run advances in compiled chunks of ``--chunk-iterations``; after each,
its carry and history are checkpointed atomically to ``OUT/checkpoints/``, so a
killed sweep loses at most the chunk in flight and a rerun into the same folder
resumes bit-identically. ``--time-budget SECONDS`` stops between chunks, before the
one that would cross the budget, with exit status 3 (:data:`EXIT_TIME_BUDGET`):
rerun the same command to go on. Each finished cell is written atomically to
``OUT/cells/`` with a record of its settings; a rerun skips finished cells, and
refuses (naming the fields) a cell or checkpoint made under other settings
(:mod:`amppi.records.provenance`). At the end ``results.csv``, ``manifest.json``,
``figure3.png``, ``table2.md`` and ``stats.md`` are (re)written from every finished cell
(:func:`amppi.study.report.write_outputs`).

One sweep writes into a folder at a time: it holds ``OUT/.lock``
(:mod:`amppi.records.lock`) for its whole life, and a second sweep into the same
folder exits at once with status 2, naming the holder's pid, host, start and command.

Failed evaluations are said: after the outputs, one warning line per system with a
non-finite g or non-finite rollouts (how many of how many, which cells,
:func:`nonfinite`), and a sweep in which some cell has no finite g at all exits with
status 4 (:data:`EXIT_FAILED`) after writing everything.

SIGINT (Ctrl-C) and SIGTERM stop the sweep at its next safe point (before the next
chunk, its last checkpoint written; a group's cells are written whole): it prints the
command that resumes and exits 130 / 143. A second signal acts at once (the files on
disk are whole either way).

``--batch Q`` (beyond the paper): after the initial design each method asks
``Q`` candidates per iteration (:mod:`amppi.optim.batch`) and all ``methods x Q`` are
evaluated in one batched call. ``--iterations`` and ``--chunk-iterations`` count
iterations; a cell has one row per evaluation, each with its ``iteration`` and
``batch_index`` (:mod:`amppi.records.rows`), and the settings record holds ``batch``,
so a cell or checkpoint of another ``--batch`` is refused naming it.

Every method of a seed starts from the same initial design (``--num-initial`` points,
``--initial-design uniform`` or ``worst``; see :func:`amppi.outer_loop.make_chunked_run`), so
the first iterations of Figure 3 coincide across methods.

Example: ``python -m experiments.sweep --systems pendulum --methods random,bore-mlp``.

This module runs and checkpoints the groups; what is left to do and how it is grouped
is :mod:`amppi.study.cell_groups`, what may be resumed :mod:`amppi.study.resume`, the settings
and the command line :mod:`amppi.study.arguments`, what the run ran on
:mod:`amppi.records.host`, and the figure and tables :mod:`amppi.study.report`.

Executors (``--executor``, see :mod:`amppi.study.executors`): ``local`` (default) runs
the groups here, one after another, each sharded over this host's devices (the seeds
split across them); ``ray --address ADDR`` sends every (system, method, seed) cell as
a task to a running Ray cluster (``pip install 'amppi[ray]'``; ADDR as ``ray.init``
takes it: ``HOST:PORT``, ``ray://HOST:10001``, ``auto``, or ``local`` to start a
private instance on this machine), writing into ``--out`` on a shared file system.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import os
import shlex
import shutil
import signal
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path

from amppi.workarounds import xla_flags  # noqa: E402

xla_flags.configure()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from amppi import multi_device  # noqa: E402
from amppi.outer_loop import RunResult  # noqa: E402
from amppi.outer_loop.builder import RunPlan, resolve_methods  # noqa: E402
from amppi.records import atomic, lock, provenance  # noqa: E402
from amppi.records import rows as result_rows  # noqa: E402
from amppi.records.manifest import run_manifest, write_manifest  # noqa: E402
from amppi.study import (  # noqa: E402
    cell_groups,
    checkpoint,
    executors,
    pre_collection,
    report,
    resume,
    watchdog,
)
from amppi.study.arguments import parse_args  # noqa: E402
from amppi.study.cell_groups import Group, plan_groups  # noqa: E402
from amppi.study.config import (  # noqa: E402
    EXIT_FAILED,
    EXIT_TIME_BUDGET,
    EXIT_USAGE,
    SweepConfig,
)
from amppi.study.programs import program  # noqa: E402
from amppi.study.resume import settings  # noqa: E402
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


class TimeBudgetReached(Exception):
    """The sweep stopped between chunks: the next one would have crossed ``--time-budget``."""


class Interrupted(Exception):
    """A SIGINT or SIGTERM stopped the sweep at a safe point (every checkpoint and cell
    on disk whole); ``signum`` is the signal, the message where it stopped."""

    def __init__(self, signum: int, where: str):
        self.signum = signum
        super().__init__(where)


class StopRequest:
    """A request to stop at the sweep's next safe point: before a group starts, before
    each chunk (after the last one's checkpoint), and before the outputs are written.

    ``signum`` is ``None`` until :func:`stop_on_signals` (or the caller) sets it.
    """

    def __init__(self) -> None:
        self.signum: int | None = None

    def check(self, where: str) -> None:
        """Raise :class:`Interrupted` (``where`` its message) if a stop was requested."""
        if self.signum is not None:
            raise Interrupted(self.signum, where)


@contextlib.contextmanager
def stop_on_signals(stop: StopRequest, signals=(signal.SIGINT, signal.SIGTERM)):
    """Within the block, the first of ``signals`` sets ``stop.signum`` (and says so on
    stderr) instead of acting; the handlers before the block are back for a second one
    (SIGINT's ``KeyboardInterrupt``, SIGTERM's termination), and after the block.

    Call it from the main thread (``signal.signal``'s rule).
    """
    previous = {number: signal.getsignal(number) for number in signals}

    def note(signum, frame) -> None:
        stop.signum = signum
        for number, handler in previous.items():
            signal.signal(number, handler)
        os.write(
            sys.stderr.fileno(),
            f"\n{signal.Signals(signum).name} received: stopping at the next checkpoint "
            "(send it again to stop at once)\n".encode(),
        )

    for number in signals:
        signal.signal(number, note)
    try:
        yield stop
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)


_Progress = Progress  # the run's reporter (amppi.tuning.progress)

#: The free space :func:`check_output_folder` asks of ``--out``'s file system.
MIN_FREE_BYTES = 16 * 2**20


class OutputFolderError(result_rows.ResultsError):
    """``--out`` cannot be created or written, or its file system is (nearly) full."""


def check_output_folder(out_dir: Path) -> None:
    """Make ``out_dir`` (parents too) and write a file there, before any compute.

    The probe is an unnamed temporary file (``tempfile.TemporaryFile``), written and
    fsynced, so nothing is left behind.

    Raises:
        OutputFolderError: the folder cannot be made or written (the OS's reason
            named), or its file system has less than :data:`MIN_FREE_BYTES` free.
    """
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out_dir) as probe:
            probe.write(b"amppi")
            probe.flush()
            os.fsync(probe.fileno())
        free = shutil.disk_usage(out_dir).free
    except OSError as error:
        reason = error.strerror or type(error).__name__
        where = f" ({error.filename})" if error.filename not in (None, str(out_dir)) else ""
        raise OutputFolderError(
            f"--out {out_dir}: cannot be created or written: {reason}{where}; "
            "choose a folder you can write to"
        ) from None
    if free < MIN_FREE_BYTES:
        raise OutputFolderError(
            f"--out {out_dir}: only {free / 2**20:.1f} MiB free on its file system, a sweep "
            f"needs at least {MIN_FREE_BYTES // 2**20} MiB; free some space or choose another "
            "folder"
        )


class _Budget:
    """``--time-budget``: whether the next chunk may start, from the chunk times so far.

    Every process runs at least one chunk (so that rerunning always makes progress);
    after that, a chunk starts only if the seconds since the sweep started plus its
    estimate (its iterations at the slowest rate per iteration measured so far in this
    group) stay within the budget. Without an estimate (a new group), it starts while
    the budget is not spent.
    """

    def __init__(self, seconds: float | None, stop: StopRequest | None = None):
        self.seconds = seconds
        self.stop = StopRequest() if stop is None else stop
        self.start = time.perf_counter()
        self.ran_a_chunk = False

    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    def allows(self, estimate_s: float | None) -> bool:
        if self.seconds is None or not self.ran_a_chunk:
            return True
        if estimate_s is None:
            return self.elapsed() < self.seconds
        return self.elapsed() + estimate_s <= self.seconds


def _cell_rows(
    task, system, method, seed, result: RunResult, m: int, s: int, elapsed, index
) -> list[dict]:
    """The rows of one (method, seed) cell out of a batched run's result: one per
    evaluation, ``index`` its ``(iteration, batch_index)``, ``elapsed`` per iteration."""
    x = np.asarray(result.x[s, m])
    named = task.named_values(jnp.asarray(x))
    phi, psi = ({k: np.asarray(v) for k, v in named[c].items()} for c in ("phi", "psi"))
    rows = []
    for r, (t, j) in enumerate(index):
        rows.append(
            {
                "system": system,
                "method": method,
                "seed": seed,
                "iteration": t,
                "batch_index": j,
                "g": float(result.g[s, m, r]),
                "g_std": float(result.g_std[s, m, r]),
                "x": json.dumps([float(v) for v in x[r]]),
                "phi": json.dumps({k: float(v[r]) for k, v in phi.items()}),
                "psi": json.dumps({k: float(v[r]) for k, v in psi.items()}),
                "nonfinite_rollouts": int(result.nonfinite_rollouts[s, m, r]),
                "kept_plan_steps": int(result.kept_plan_steps[s, m, r]),
                "elapsed_s": float(elapsed[t]),
            }
        )
    return rows


def _chunk_sizes(remaining: int, chunk: int) -> list[int]:
    """Full chunks, then the remainder: at most two compiled shapes."""
    return [chunk] * (remaining // chunk) + ([remaining % chunk] if remaining % chunk else [])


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


def _chunked_run(config: SweepConfig, system: str, methods: Sequence[str], progress: Progress):
    """The :class:`~amppi.outer_loop.ChunkedRun` of ``methods`` in lock-step on ``system``."""
    return run_plan(config, methods).chunked_run(
        config.task(system), config.eval_config(), progress
    )


def _write_cells(
    config: SweepConfig,
    group: Group,
    out_dir: Path,
    methods: Sequence[str],
    seeds: Sequence[int],
    history: RunResult,
    elapsed: np.ndarray,
) -> None:
    """Write the group's cells out of the run's ``(seeds, methods, evaluations, ...)``
    history, ``elapsed`` ``(iterations,)``."""
    task = config.task(group.system)
    index = result_rows.row_index(config.iterations, config.design_size(), config.batch)
    for m, method in enumerate(methods):
        for s, seed in enumerate(seeds):
            if (method, seed) in group.cells:
                rows = _cell_rows(task, group.system, method, seed, history, m, s, elapsed, index)
                result_rows.write_cell(
                    result_rows.cell_path(out_dir, group.system, method, seed),
                    rows,
                    resume.cell_record(config, group.system, method, seed),
                )


def _start(
    chunks, mesh, keys, count: int, progress: Progress, save: Callable, pretrain_g=None
) -> tuple:
    """A fresh group: compile ``init``, evaluate the shared initial design, checkpoint it.

    ``keys`` are the sharded (possibly padded) seed keys, of which ``count`` are real;
    ``pretrain_g`` ``(count, pretrain_size)``, the pre-collection's values
    (:mod:`amppi.study.pre_collection`), or ``None`` where no optimiser asks for one.

    Returns:
        ``(carry, host history, elapsed seconds per iteration)``.
    """
    args = (keys,) if pretrain_g is None else (keys, multi_device.shard_batch(pretrain_g, mesh))
    with progress.compiling():
        init = jax.jit(multi_device.sharded_vmap(chunks.init, mesh)).lower(*args).compile()
    progress.run_clock()
    carry, design = init(*args)
    history = _host(design, count)
    progress(np.arange(chunks.design_size), history.g)
    elapsed = progress.finished[: chunks.design_size].copy()
    save(carry, history, elapsed)
    return carry, history, elapsed


def run_group(
    config: SweepConfig,
    group: Group,
    out_dir: Path,
    on_stall: Callable[[float], None] | None = None,
    budget: _Budget | None = None,
) -> dict:
    """Compute one group chunk by chunk, checkpointing after each, and write its cells.

    Resumes from the group's checkpoint where there is one
    (see :func:`amppi.study.resume.resume_from`).
    With ``on_stall``, a :class:`~amppi.study.watchdog.StallWatchdog` calls it when no
    iteration finishes for ``config.stall_timeout`` seconds (or 10x the longest idle wait).

    Returns:
        The group's timing for the manifest.

    Raises:
        TimeBudgetReached: ``budget`` does not allow the next chunk; the checkpoint
            holds every chunk done.
        Interrupted: ``budget.stop`` was requested; the checkpoint holds every chunk done.
        CheckpointError: the checkpoint cannot be resumed.
    """
    budget = _Budget(None) if budget is None else budget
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
    progress = Progress(config.iterations, label, config.progress)
    chunks = _chunked_run(config, group.system, methods, progress)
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
        carry, history, elapsed = _start(chunks, mesh, keys, len(seeds), progress, save, pretrain_g)
        if chunks.pretrain_size:
            pretrain_path.unlink(missing_ok=True)  # the fitted states are in the checkpoint
        resumed_at = 0.0
        budget.ran_a_chunk |= chunks.design_size > 0
    else:
        template, _ = jax.eval_shape(jax.vmap(chunks.init), seed_keys)
        host_carry, history, elapsed, _ = checkpoint.load(path, template)
        carry = multi_device.shard_batch(host_carry, mesh)
        resumed_at = float(elapsed[-1]) if len(elapsed) else 0.0
        progress.resume(elapsed)
    done = len(elapsed)

    def stopped_at() -> str:
        return (
            f"{group.system} stopped after iteration {done} of {config.iterations}; "
            f"its checkpoint is {path}"
        )

    budget.stop.check(stopped_at())
    sizes = _chunk_sizes(config.iterations - done, config.chunk_iterations)
    with progress.compiling():
        compiled = {
            n: jax.jit(multi_device.sharded_vmap(functools.partial(chunks.advance, n=n), mesh))
            .lower(carry)
            .compile()
            for n in sorted(set(sizes))
        }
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
    _write_cells(config, group, out_dir, methods, seeds, history, elapsed)
    resume.remove_checkpoint(out_dir, path)
    return {
        "system": group.system,
        "methods": list(methods),
        "seeds": list(seeds),
        "compile_s": compile_s,
        "run_s": run_s,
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
    budget = _Budget(config.time_budget, stop)
    atomic.remove_stale_temporaries(out_dir)
    manifest_path = out_dir / "manifest.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {}
    timings = manifest.get("timings", {})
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
    for timing in executors.run(config.executor, work, groups, config.address, config.progress):
        timings.setdefault(timing["system"], []).append(timing)
    budget.stop.check("every cell is finished, the outputs are not written")
    rows = result_rows.merge_cells(
        out_dir, cells, config.iterations, config.design_size(), config.batch
    )
    write_manifest(manifest_path, run_manifest(asdict(config), timings))
    results_csv = out_dir / "results.csv"
    report.write_outputs(rows, out_dir, [report.source(results_csv, len(rows))])
    warnings, _ = nonfinite(config, rows)
    for line in warnings:
        print(line, file=sys.stderr)
    return rows


def _rollouts_per_evaluation(config: SweepConfig, system: str) -> int:
    """K x n_e x n_s: the MPPI rollouts behind one evaluation of g on ``system``."""
    sizes = config.eval_config().resolve(config.task(system))
    return sizes.num_samples * sizes.num_episodes * sizes.episode_length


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
        per_rollouts = _rollouts_per_evaluation(config, system)
        bad_g, bad_rollouts, evaluations, named = 0, 0, 0, []
        for (method, seed), cell in cells.items():
            bad = sum(not np.isfinite(r["g"]) for r in cell)
            bad_g, evaluations = bad_g + bad, evaluations + len(cell)
            bad_rollouts += sum(int(r["nonfinite_rollouts"]) for r in cell)
            if bad:
                named.append(f"{method} seed {seed}: {bad} of {len(cell)}")
            if bad == len(cell):
                failed.append(f"{system} {method} seed {seed}")
        if bad_g or bad_rollouts:
            cells_named = f" ({', '.join(named)})" if named else ""
            warnings.append(
                f"warning: {system}: {bad_g} of {evaluations} evaluations gave a non-finite g"
                f"{cells_named}; {bad_rollouts} of {evaluations * per_rollouts} rollouts "
                "were non-finite"
            )
    return warnings, failed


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
    print(summary(rows, config.out))
    _, failed = nonfinite(config, rows)
    if failed:
        print(
            f"error: every evaluation of {len(failed)} cell(s) gave a non-finite g "
            f"({', '.join(failed)}): the simulation diverges (NaN or inf in its states or "
            "rewards) for every candidate; check the system's dynamics and its ranges",
            file=sys.stderr,
        )
        sys.exit(EXIT_FAILED)


def summary(rows: Sequence[dict], out: str) -> str:
    """The sweep's closing lines (stdout): where its outputs are, each method's best g.

    Per system, each method's best g over its seeds and iterations, and the mean over
    seeds of each seed's best; methods in the order of the rows.
    """
    lines = [f"results in {out}: results.csv, {', '.join(report.OUTPUTS)}, manifest.json"]
    best: dict[tuple[str, str], dict[int, float]] = {}
    for row in rows:
        g = row["g"]
        per_seed = best.setdefault((row["system"], row["method"]), {})
        if np.isfinite(g):
            per_seed[row["seed"]] = max(per_seed.get(row["seed"], -np.inf), g)
    for (system, method), per_seed in best.items():
        if per_seed:
            values = list(per_seed.values())
            lines.append(
                f"  {system} {method}: best g {max(values):.6g} (mean of each seed's best "
                f"{np.mean(values):.6g} over {len(values)} seed{'s' if len(values) != 1 else ''})"
            )
        else:
            lines.append(f"  {system} {method}: no finite g")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
