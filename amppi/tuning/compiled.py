"""``amppi.tune``: Algorithm 3 on one system, the whole run compiled (:func:`tune`).

The run is the sweep's (:meth:`amppi.outer_loop.builder.RunPlan.chunked_run`): the
methods in lock-step, the seeds vmapped, the same method ids and seed keys as the sweep,
so the same settings give the same history. Given ``out``, it checkpoints after every
chunk as the sweep does (:mod:`amppi.outer_loop.checkpoint`) and a later call with the
same settings goes on from there (:mod:`amppi.tuning.storage`).

Nothing recompiles when only the search ranges or the true theta change: they are traced
(a copy of the task whose search space decodes with the :class:`~amppi.spaces.Bounds`
pytree passed as an argument), and the compiled executables are cached per static part
(the env's functions, action bounds, sizes, methods and options). A user's ``Env`` is
cached by its functions' identity.

Across processes: no program of a default call holds a host callback (progress is fed
from Python after each chunk, as in the sweep), so JAX's persistent compilation cache
(where configured) keeps them; and with the store switched on (``AMPPI_COMPILE_STORE=1``)
and all the programs trace amppi's (a system by name, registry methods:
:mod:`amppi.tuning.stored`), the compiled executables are kept on disk by
:mod:`amppi.compile_cache`, so that a rerun of the same call in a new process neither
traces nor compiles them. A user's ``Env`` or ``Task`` object (code outside amppi, which
no key covers) is never stored or loaded: its programs are compiled in every process.
"""

from __future__ import annotations

import contextlib
import functools
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from amppi import compile_cache
from amppi.checks import check_int
from amppi.compile import compile_side_by_side
from amppi.envs.base import Env, Task
from amppi.outer_loop import ChunkedRun, EvalConfig, RunResult, checkpoint
from amppi.outer_loop.builder import RunPlan
from amppi.records import lock, provenance
from amppi.tuning import storage, stored
from amppi.tuning.common import Method, failure_warning, make_plan, make_result, seeds_tuple
from amppi.tuning.progress import Progress, run_label
from amppi.tuning.result import TuneResult
from amppi.tuning.user_task import _static_part, _TracedTask, _Values, _values, as_task

__all__ = ["tune"]


@dataclass(frozen=True)
class _RunSpec:
    """The static part of a tuning run: what a compilation is cached by."""

    task: Task  # placeholders where values are traced (_static_part)
    plan: RunPlan
    config: EvalConfig
    # Progress from inside the scan, per iteration (a host callback, which keeps the
    # program out of JAX's persistent compilation cache and amppi.compile_cache; an
    # opt-in, progress="iteration"); False: per chunk, from Python.
    per_iteration: bool = False


class _Compiled:
    """The jitted ``init`` and ``advance`` of one :class:`_RunSpec`, compiled per shape."""

    def __init__(self, spec: _RunSpec):
        self.spec = spec
        self.progress: Progress | None = None
        self.executables: dict[tuple, Any] = {}
        self.carry_shapes: dict[tuple, Any] = {}  # init's output shapes, by its key
        self.init = jax.jit(self._init)
        self.advance = jax.jit(self._advance, static_argnames="n")

    def _on_iteration(self, t, g) -> None:
        if self.progress is not None:
            self.progress(t, g)

    def chunks(self, values: _Values) -> ChunkedRun:
        spec = self.spec
        fields = {f: getattr(spec.task, f) for f in Task.__dataclass_fields__}
        task = _TracedTask(**fields | {"true_theta": values.true_theta}, values=values)
        on_iteration = self._on_iteration if spec.per_iteration else None
        return spec.plan.chunked_run(task, spec.config, on_iteration)

    def _init(self, values: _Values, keys: Array):
        return jax.vmap(self.chunks(values).init)(keys)

    def _advance(self, values: _Values, carry, n: int):
        chunks = self.chunks(values)
        return jax.vmap(lambda c: chunks.advance(c, n))(carry)

    @staticmethod
    def _key(name: str, n: int | None, args) -> tuple:
        shapes = [
            (a.shape, str(a.dtype), getattr(a, "weak_type", False)) for a in jax.tree.leaves(args)
        ]
        return (name, n, jax.tree.structure(args), tuple(shapes))

    def lower(self, name: str, n: int | None, args: tuple):
        """``init`` or ``advance(·, n)`` lowered at the shapes of ``args``."""
        return self.init.lower(*args) if name == "init" else self.advance.lower(*args, n=n)

    def start_programs(
        self, values: _Values, keys: Array, lengths: set[int], description: dict | None = None
    ) -> tuple:
        """``(init, {n: advance(·, n)})`` compiled for a fresh run, side by side: the chunks
        lowered on ``init``'s output shapes (kept, so that a second run of these shapes
        lowers nothing).

        ``description`` (:func:`amppi.tuning.stored.description`) names the programs in
        :mod:`amppi.compile_cache`: where every one is stored there, they are loaded and
        nothing is traced or compiled; else all are compiled and stored. ``None``: not
        kept (a user's code, a host callback).
        """
        request = ("init", None, (values, keys))
        key = self._key(*request)
        if key in self.carry_shapes:  # made in this process
            wanted = {n: ("advance", n, (values, self.carry_shapes[key])) for n in lengths}
            programs = self.executables_for({"init": request, **wanted}, description)
            return programs.pop("init"), programs

        def lower() -> dict:
            init = self.lower(*request)
            shapes = init.out_info[0]
            return {"init": init} | {n: self.lower("advance", n, (values, shapes)) for n in lengths}

        names = ["init", *sorted(lengths)]
        if description is None:
            programs = compile_side_by_side(lower())
        else:
            programs = compile_cache.load_or_compile(
                lower, "tune", description, names, (values, keys), stored.folder()
            )
        self.carry_shapes[key] = shapes = programs["init"].out_info[0]
        self.executables[key] = programs.pop("init")
        for n, program in programs.items():
            self.executables[self._key("advance", n, (values, shapes))] = program
        return self.executables[key], programs

    def executables_for(self, wanted: dict[Any, tuple], description: dict | None = None) -> dict:
        """``{label: compiled}`` for ``wanted`` ``{label: (name, n, args)}``: ``init`` or
        ``advance(·, n)`` at those argument shapes (arrays or ``jax.ShapeDtypeStruct``),
        cached; the missing ones lowered and compiled side by side
        (:func:`amppi.compile.compile_side_by_side`), or, with a ``description``, read
        from :mod:`amppi.compile_cache` where every one is stored there (and stored
        where not). The stored programs' keys hold their labels and the first request's
        arguments' shapes."""
        keys = {label: self._key(*request) for label, request in wanted.items()}
        missing = {
            label: request
            for label, request in wanted.items()
            if keys[label] not in self.executables
        }
        if missing:

            def lower() -> dict:
                return {label: self.lower(*request) for label, request in missing.items()}

            if description is None:
                found = compile_side_by_side(lower())
            else:
                args = next(iter(missing.values()))[2]
                found = compile_cache.load_or_compile(
                    lower, "tune", description, list(missing), args, stored.folder()
                )
            self.executables |= {keys[label]: program for label, program in found.items()}
        return {label: self.executables[key] for label, key in keys.items()}


@functools.lru_cache(maxsize=16)
def _compiled(spec: _RunSpec) -> _Compiled:
    return _Compiled(spec)


def tune(
    system: str | Task | Env,
    methods: Method | Sequence[Method] = "bore-mlp",
    *,
    iterations: int = 20,
    seeds: int | Sequence[int] = 1,
    options: Mapping[str, Mapping[str, Any]] | None = None,
    num_samples: int | None = None,
    horizon: int | None = None,
    num_episodes: int | None = None,
    episode_length: int | None = None,
    num_initial: int | None = None,
    initial_design: str = "uniform",
    chunk_iterations: int | None = None,
    batch: int = 1,
    progress: bool | str = True,
    out: str | Path | None = None,
    callback: Callable[[int, np.ndarray], None] | None = None,
    **task_fields: Any,
) -> TuneResult:
    """Tune MPPI's phi = (temperature, noise std) and psi = Gamma(mean, std) of theta.

    Algorithm 3 of the paper: each iteration every method asks a candidate x in
    ``[0, 1]^d``, it is decoded to (phi, psi) and scored by ``g``, the mean over
    ``num_episodes`` closed-loop episodes of ``episode_length`` steps of the cumulative
    reward, MPPI planning with theta_k ~ Gamma(psi) (Eq. 5) and acting on the true
    system; the method is told ``g``. All methods run in lock-step in one compiled
    ``lax.scan``, the seeds vmapped (:func:`amppi.outer_loop.make_chunked_run`).

    Args:
        system: a system name (:data:`amppi.envs.NAMES`), a ``Task``, or a user's
            ``Env`` (then ``task_fields`` give its action bounds, true theta and search
            ranges; see :func:`as_task`).
        methods: a name of :data:`amppi.optim.registry.NAMES`, or several; an entry
            may be a ``(name, factory)`` pair for an optimiser of your own, where
            ``factory(dim, budget, *, num_initial=..., **options) -> Optimiser``
            (:mod:`amppi.optim.base`).
        iterations: n, iterations per method and seed (the initial design included);
            with ``batch=1``, its evaluations.
        seeds: a count (seeds ``0 .. seeds-1``) or the seeds themselves; seed ``s``
            runs from ``jax.random.key(s)`` as in the sweep.
        options: method name -> its factory's keyword options
            (:func:`amppi.optim.registry.option_names`), e.g.
            ``{"bore-mlp": {"epochs": 100}}``; values must be hashable.
        num_samples, horizon, num_episodes, episode_length: K, T, n_e and n_s of the
            evaluation; ``None`` takes the task's (Table 1 for ours).
        num_initial: points of the initial design every method of a seed shares
            (:func:`amppi.outer_loop.make_chunked_run`); ``None``: the sweep's 5
            (:data:`~amppi.outer_loop.builder.DEFAULT_NUM_INITIAL`); ``0``: none, each
            method starts with its own (its factory's ``num_initial``, which
            ``options`` may then set). The design is part of the ``iterations`` and
            must fit in them (:func:`~amppi.outer_loop.builder.check_design`, the sweep's
            rule too): ``tune(iterations=3)`` needs ``num_initial <= 3``.
        initial_design: ``"uniform"`` or ``"worst"`` (the paper's Figure 3 start).
        chunk_iterations: iterations per compiled chunk; ``None``: one chunk. Chunks
            bound the time between host returns (two compiled shapes at most).
        batch: ``q``, the candidates each method asks per iteration after the
            initial design (beyond the paper; :mod:`amppi.optim.batch`), all
            ``methods x q`` evaluated in one batched call; the history then has one
            row per evaluation (:attr:`TuneResult.iteration` gives each row's
            iteration). ``1``: Algorithm 3, one candidate per iteration.
        progress: report on stderr (:class:`~amppi.tuning.progress.Progress`): a line
            while compiling, a bar of iterations with the best g, one final line. The
            bar is fed from Python after the initial design and after each chunk, so it
            moves once a chunk (``chunk_iterations`` sets how often) and no compiled
            program holds a host callback: JAX's persistent compilation cache (where
            configured) keeps them and, for a system by name with
            ``AMPPI_COMPILE_STORE=1``, :mod:`amppi.compile_cache` too, so that the same
            call in a new process neither traces nor compiles them
            (:func:`amppi.tuning.stored.folder`: JAX's cache folder, else amppi's, as
            the sweep's: ``$JAX_CACHE_DIR`` or the user's cache). ``False``: quiet.
            ``"iteration"`` (an opt-in): a bar that moves every iteration, reported from
            inside the compiled scan by a host callback; such programs are compiled in
            every process (neither cache can keep them). The history is the same in
            all three.
        out: a folder for a run that continues: after the initial design and after
            every chunk the run's carry and history are written to
            ``out/checkpoint.npz`` (atomically, the sweep's format,
            :mod:`amppi.outer_loop.checkpoint`), and at the end the result
            (:meth:`TuneResult.save`: ``results.csv``, ``manifest.json``). A later call
            with the same settings and ``out`` goes on from the last chunk written and
            returns the history an uninterrupted call returns, bit for bit; once the run
            is complete, it returns that result without computing (as Optuna's
            ``load_if_exists``). Settings are everything but ``chunk_iterations``,
            ``progress`` and ``callback`` (:func:`amppi.tuning.storage.settings_record`);
            the folder is locked for the call (:func:`amppi.records.lock.hold`).
        callback: ``callback(iteration, g)`` from Python after the initial design and
            after every chunk (with ``chunk_iterations=1``, every iteration):
            ``iteration`` the iterations done, ``g`` ``(methods, seeds, evaluations)``
            every value so far (NaN: failed). An exception it raises stops the run; with
            ``out``, the chunk it saw is already saved, so a later call goes on from it.
        **task_fields: :class:`~amppi.envs.Task` fields (see :func:`as_task`).

    Returns:
        A :class:`TuneResult`: ``best[method]`` the best (phi, psi) by name,
        ``history`` ``(methods, seeds, evaluations, ...)`` arrays (evaluations =
        iterations with ``batch=1``; :func:`amppi.outer_loop.evaluations`) and
        ``controller(method)`` the tuned MPPI.

    Raises:
        ValueError: naming the field, for a search range with low above high, a theta
            of the wrong length, an ``Env`` whose ``step`` changes the state's shape,
            an unknown method or option, sizes out of range, an initial design
            longer than the run, or an ``out`` that is a file.
        amppi.outer_loop.checkpoint.CheckpointError: ``out`` holds a checkpoint made
            under other settings or by other amppi code (every difference named), an
            unreadable one, or another run's results without a checkpoint.
        amppi.records.lock.FolderLocked: another live process writes into ``out``.

    Warns:
        UserWarning: when some evaluations gave a non-finite g (a diverged simulation,
            an ``Env`` that returns NaN), with their count per method.

    Example (compiles the run once: about a minute on 2 CPU cores)::

        import amppi

        result = amppi.tune(
            "pendulum", ["random", "bore-mlp"], iterations=10, seeds=2,
            num_episodes=2, theta_mean_ranges=[(0.5, 1.6)],  # overrides Table 1's
        )
        print(result.summary())  # best g and (phi, psi) by name, per method
        result.history.g.shape  # (2, 2, 10): (methods, seeds, iterations)
        result.best["bore-mlp"].psi["length_mean"]  # the tuned Gamma mean of l
        tuned = result.controller()  # the best method's MPPI (TunedController)

    A run that continues (stop it, with Ctrl-C or a ``callback`` that raises, and call
    again)::

        result = amppi.tune("pendulum", "bore-mlp", iterations=50, chunk_iterations=5,
                            out="runs/pendulum")

    Your own system: pass an :class:`~amppi.envs.Env` with its ``action_low``,
    ``action_high``, ``true_theta`` and ranges (``examples/README.md``,
    ``examples/own_system_cartpole.py``).
    """
    task = as_task(system, **task_fields)
    seed_list = seeds_tuple(seeds)
    sizes = {
        "num_samples": num_samples,
        "horizon": horizon,
        "num_episodes": num_episodes,
        "episode_length": episode_length,
    }
    for field, value in sizes.items():
        check_int(field, value, 1, optional=True)
    config = EvalConfig(**sizes).resolve(task)
    check_int("chunk_iterations", chunk_iterations, 1, optional=True)
    if progress not in (True, False, "iteration"):
        raise ValueError(f'progress must be True, False or "iteration", got {progress!r}')
    plan = make_plan(task, methods, options, iterations, num_initial, initial_design, batch)
    per_iteration = progress == "iteration"
    spec = _RunSpec(task=_static_part(task), plan=plan, config=config, per_iteration=per_iteration)
    compiled = _compiled(spec)
    description = stored.description(system, task_fields, spec)
    values = _values(task)
    keys = jnp.stack([jax.random.key(s) for s in seed_list])
    folder = None if out is None else storage.run_folder(out)
    record = storage.settings_record(task, plan, config, seed_list)

    label = "tune " + run_label(task.name, len(plan.methods), len(seed_list), batch)
    per_evaluation = config.num_samples * config.num_episodes * config.episode_length
    compiled.progress = progress = Progress(
        iterations,
        label,
        bool(progress),
        methods=plan.names,
        rollouts_per_evaluation=per_evaluation,
    )
    held = contextlib.nullcontext() if folder is None else lock.hold(folder)
    try:
        with held:
            carry, parts = _run(
                compiled, values, keys, folder, record, chunk_iterations, callback, description
            )
    finally:
        progress.close()
        compiled.progress = None
    result = make_result(task, plan, seed_list, config, _history(parts), progress)
    if folder is not None:
        result.save(folder)
    line = failure_warning(plan.names, result.history.g)
    if line is not None:
        warnings.warn(f"tune: {line}", stacklevel=2)
    return result


def _history(parts: Sequence[RunResult]) -> RunResult:
    """Chunks' ``(seeds, methods, rows, ...)`` joined, as ``(methods, seeds, rows, ...)``."""
    return RunResult(
        *(np.swapaxes(np.concatenate(leaves, axis=2), 0, 1) for leaves in zip(*parts, strict=True))
    )


def _chunk_sizes(remaining: int, chunk_iterations: int | None) -> list[int]:
    """The chunks of ``remaining`` iterations: ``chunk_iterations`` each, the rest last."""
    if remaining <= 0:
        return []
    step = remaining if chunk_iterations is None else chunk_iterations
    return [step] * (remaining // step) + ([remaining % step] if remaining % step else [])


def _run(compiled, values, keys, folder, record, chunk_iterations, callback, description):
    """The run from its start or ``folder``'s checkpoint: ``(carry, parts)``, the
    history's chunks ``(seeds, methods, rows, ...)``, checkpointed after each with a
    ``folder``, ``callback`` told after each; ``description`` names the programs in
    :mod:`amppi.compile_cache` (``None``: not kept)."""
    plan, progress = compiled.spec.plan, compiled.progress
    path = None if folder is None else folder / storage.CHECKPOINT_FILE
    manifest = None if folder is None else storage.resumable(folder, record)
    stamp = {"settings": record, "code": provenance.code_record(), "iterations": plan.iterations}

    def finished(carry, parts: list, done: int) -> None:
        if path is not None:
            history = RunResult(*(np.concatenate(p, axis=2) for p in zip(*parts, strict=True)))
            elapsed = progress.finished[:done].copy()
            checkpoint.save(path, carry, history, elapsed, stamp | {"iteration": done})
        if callback is not None and done > 0:
            g = np.swapaxes(np.concatenate([p.g for p in parts], axis=2), 0, 1)
            callback(done, g)

    if manifest is None:
        start = "the initial design" if plan.design_size else "the optimisers' start"
        lengths = set(_chunk_sizes(plan.iterations - plan.design_size, chunk_iterations))
        with progress.compiling(start + "".join(f" and {n}-iteration chunks" for n in lengths)):
            init, advances = compiled.start_programs(values, keys, lengths, description)
        progress.run_clock()
        carry, design_history = init(values, keys)
        parts = [jax.device_get(design_history)]
        done = plan.design_size
        progress(np.arange(done), parts[0].g, parts[0].nonfinite_rollouts)
        finished(carry, parts, done)
    else:
        template, _ = jax.eval_shape(compiled.init, values, keys)
        carry, history, elapsed, _ = checkpoint.load(path, template)
        parts, done = [history], len(elapsed)
        progress.resume(elapsed)
        # no new iteration: the best g and the failures so far
        progress(np.zeros(0, int), history.g, history.nonfinite_rollouts)
        advances = {}
    sizes = _chunk_sizes(plan.iterations - done, chunk_iterations)
    missing = set(sizes) - advances.keys()  # a resumed run's: none compiled yet
    if missing:
        what = f"chunks of {' and '.join(map(str, sorted(missing)))} iterations"
        with progress.compiling(what):
            wanted = {n: ("advance", n, (values, carry)) for n in missing}
            advances |= compiled.executables_for(wanted, description)
    progress.start()
    for n in sizes:
        carry, chunk = advances[n](values, carry)
        parts.append(jax.device_get(chunk))
        if compiled.spec.per_iteration:  # g came per iteration, the rollouts with the chunk
            progress(np.zeros(0, int), None, parts[-1].nonfinite_rollouts)
        else:
            progress(np.arange(done, done + n), parts[-1].g, parts[-1].nonfinite_rollouts)
        done += n
        finished(carry, parts, done)
    return carry, parts
