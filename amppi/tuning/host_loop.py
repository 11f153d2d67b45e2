"""``amppi.tune_host``: Algorithm 3 where g is a Python function (:func:`tune_host`).

The optimisers' ask and tell are compiled (:meth:`amppi.outer_loop.builder.RunPlan.steps`,
the seeds vmapped, the methods in lock-step); the loop runs in Python and calls the
user's ``evaluate(phi, psi) -> g`` once per candidate.

Given ``out``, the run is checkpointed after every evaluation and a later call goes on
from the first candidate not evaluated (:mod:`amppi.tuning.host_run`).
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from amppi.envs.base import Env, Task
from amppi.outer_loop import EvalConfig, RunResult
from amppi.records import lock, provenance
from amppi.tuning import storage
from amppi.tuning.common import Method, failure_warning, make_plan, make_result, seeds_tuple
from amppi.tuning.host_run import HostRun
from amppi.tuning.progress import Progress, counted, run_label
from amppi.tuning.result import TuneResult
from amppi.tuning.user_task import as_task

__all__ = ["tune_host"]


def tune_host(
    evaluate: Callable[[Any, Any], float],
    system: str | Task | Env,
    methods: Method | Sequence[Method] = "bore-mlp",
    *,
    iterations: int = 20,
    seeds: int | Sequence[int] = 1,
    options: Mapping[str, Mapping[str, Any]] | None = None,
    num_initial: int | None = None,
    initial_design: str = "uniform",
    batch: int = 1,
    progress: bool = True,
    out: str | Path | None = None,
    **task_fields: Any,
) -> TuneResult:
    """Tune phi and psi where g is a Python function: a simulator JAX cannot trace, a robot.

    :func:`tune`'s Algorithm 3 with the same methods, seeds, options, initial design,
    progress, errors and :class:`TuneResult`; only g differs. The optimisers' ask and
    tell are compiled (:meth:`amppi.outer_loop.builder.RunPlan.steps`, the seeds vmapped,
    the methods in lock-step) and the loop runs in Python, calling
    ``evaluate(phi, psi)`` once per candidate: ``seeds x methods x batch`` calls per
    iteration (seed-major, then method, then candidate), the initial design's
    ``num_initial`` per seed (shared by its methods; point by point, each for every
    seed). The asks use the same keys as :func:`tune`'s (a method whose asks ignore g,
    such as ``random``, asks the same points).

    A sibling of :func:`tune` rather than an option of it: g is not compiled, so
    :func:`tune`'s evaluation sizes (``num_samples``, ``horizon``, ``num_episodes``,
    ``episode_length``) and ``chunk_iterations`` mean nothing here; ``evaluate`` owns
    its episodes, its random numbers and its time.

    Args:
        evaluate: ``evaluate(phi, psi) -> g``, ``phi`` an
            :class:`~amppi.control.MPPIParams` of Python floats (temperature, noise
            std), ``psi`` a :class:`~amppi.distributions.GammaParams` of ``(P,)`` NumPy
            arrays (Gamma mean and std per uncertain parameter); ``g`` a number to
            maximise (non-finite: a failed evaluation, recorded as such).
        system: the search space and the model for :meth:`TuneResult.controller`, as
            in :func:`tune` (a name, a ``Task``, or an ``Env`` with ``task_fields``).
        methods, iterations, seeds, options, num_initial, initial_design, batch,
            task_fields: as in :func:`tune`.
        progress: as in :func:`tune`; the bar opens before the initial design (a line
            says how many points it evaluates) and counts its iterations as they finish.
        out: a folder for a run that continues: after every call of ``evaluate`` the
            run's state (the optimisers' carry, the rows told, the values of the
            iteration under way) is written to ``out/checkpoint.npz`` (atomically,
            :func:`tune`'s format, :mod:`amppi.outer_loop.checkpoint`), and at the end
            the result (:meth:`TuneResult.save`: ``results.csv``, ``manifest.json``). A
            later call with the same settings and ``out`` goes on from the first
            candidate not evaluated (none is evaluated twice) and returns the history an
            uninterrupted call returns, bit for bit, given an ``evaluate`` that returns
            the same g for the same (phi, psi); once the run is complete, it returns
            that result without calling ``evaluate``. Settings are every argument but
            ``evaluate`` and ``progress`` (:func:`amppi.tuning.storage.settings_record`):
            ``evaluate`` is not compared, so that a run may go on with a fixed one (one
            that computes another g mixes two objectives in one history). The folder is
            locked for the call (:func:`amppi.records.lock.hold`).

    Returns:
        A :class:`TuneResult`; its history's ``g_std`` is NaN and its rollout counts
        are ``-1`` (not known to a host-side g).

    Raises:
        ValueError: as :func:`tune` does, and when ``evaluate`` returns something that
            is not a number (``None``, a string, a boolean, a finite value beyond
            float32's range).
        amppi.outer_loop.checkpoint.CheckpointError: ``out`` holds a checkpoint made
            under other settings, by :func:`tune`, or by other amppi code (every
            difference named), an unreadable one, or another run's results without a
            checkpoint.
        amppi.records.lock.FolderLocked: another live process writes into ``out``.
        Exception: whatever ``evaluate`` raises (or a ``KeyboardInterrupt``) propagates
            with the iterations finished before it kept: its ``partial_result``
            attribute is their :class:`TuneResult` (``None`` if none finished), and a
            note says what was kept and, with ``out``, how to go on (every evaluation
            returned before it is in the checkpoint).

    Warns:
        UserWarning: when some evaluations returned a non-finite g, with their count
            per method.

    Example (``examples/gym_pendulum_host.py`` tunes MPPI on gymnasium's Pendulum-v1)::

        def evaluate(phi, psi):  # a Python g: here a stand-in for a simulator's episode
            return -abs(phi.temperature - 1.0) - float(np.sum(psi.std))

        result = amppi.tune_host(evaluate, "pendulum", "bore-mlp", iterations=20)

    A run that continues (stop it, or let ``evaluate`` fail, and call again)::

        result = amppi.tune_host(evaluate, "pendulum", "bore-mlp", iterations=50,
                                 out="runs/pendulum-host")
    """
    task = as_task(system, **task_fields)
    seed_list = seeds_tuple(seeds)
    if not callable(evaluate):
        raise ValueError(f"evaluate must be callable as evaluate(phi, psi), got {evaluate!r}")
    config = EvalConfig().resolve(task)
    plan = make_plan(task, methods, options, iterations, num_initial, initial_design, batch)
    folder = None if out is None else storage.run_folder(out)
    record = storage.settings_record(task, plan, config, seed_list, runner="tune_host")
    label = "tune_host " + run_label(task.name, len(plan.methods), len(seed_list), batch)
    report = Progress(iterations, label, progress, methods=plan.names)  # rollouts: not counted
    stamp = {
        "settings": record,
        "code": provenance.code_record(),
        "iterations": plan.iterations,
        "evaluate": provenance.jsonable(evaluate),  # for the record, not compared
    }
    path = None if folder is None else folder / storage.CHECKPOINT_FILE
    run = HostRun(evaluate, task, plan, seed_list, report, path, stamp)
    held = contextlib.nullcontext() if folder is None else lock.hold(folder)
    try:
        with held:
            if folder is not None:
                run.resume(folder, record)
            try:
                run.run()
            except BaseException as error:  # the user's simulator, or Ctrl-C: keep what finished
                report.close()
                error.partial_result = _result(task, plan, seed_list, config, run, report)
                error.add_note(_note(error.partial_result, run, folder))
                raise
            result = _result(task, plan, seed_list, config, run, report)
            report.close()
            if folder is not None:
                result.save(folder)
    finally:
        report.close()
    line = failure_warning(plan.names, result.history.g)
    if line is not None:
        warnings.warn(f"tune_host: {line}", stacklevel=2)
    return result


def _result(task, plan, seed_list, config, run: HostRun, report) -> TuneResult | None:
    """The :class:`TuneResult` of the rows ``run`` has told (``None``: none)."""
    if not run.parts:
        return None
    history = RunResult(*(np.swapaxes(a, 0, 1) for a in run.history()))
    return make_result(task, plan, seed_list, config, history, report)


def _note(partial: TuneResult | None, run: HostRun, folder: Path | None) -> str:
    """What an interrupted run kept, and (with ``folder``) how to go on."""
    done = 0 if partial is None else partial.history.g.shape[-1]
    line = (
        f"amppi.tune_host: the {done} finished evaluation rows per method and seed are "
        "in this exception's partial_result"
    )
    if folder is None:
        return line + "; give out=FOLDER to keep a run that a later call goes on from"
    if run.saved == 0:
        return line + f"; {folder} holds no evaluation yet: a later call starts anew"
    return (
        f"{line}; {counted(run.saved, 'evaluation')} are saved in "
        f"{folder / storage.CHECKPOINT_FILE}: call tune_host again with the same settings "
        f"and out={str(folder)!r} to go on from evaluation {run.saved + 1}"
    )
