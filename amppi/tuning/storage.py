"""A :class:`~amppi.tuning.TuneResult` on disk, in a sweep's own files, and the checkpoint
of a run that continues (``amppi.tune(..., out=folder)``, ``amppi.tune_host(..., out=folder)``).

``results.csv`` in :data:`amppi.records.rows.COLUMNS` and ``manifest.json``
(:func:`amppi.records.manifest.run_manifest`, ``config.source`` :data:`SOURCE`, and the
task's ranges and sizes), so ``python -m experiments.report`` and ``python -m
experiments.stats`` read a saved folder as they read a sweep's.

A run given ``out`` also keeps ``checkpoint.npz`` there (:data:`CHECKPOINT_FILE`,
:mod:`amppi.outer_loop.checkpoint`'s format, the sweep's), with its settings record
(:func:`settings_record`, which names the function that wrote it: ``tune`` or
``tune_host``); :func:`resumable` says whether a call may go on from it.
"""

from __future__ import annotations

import dataclasses
import json
import types
from pathlib import Path
from typing import Any, TypeVar

import jax.numpy as jnp
import numpy as np

from amppi.envs.base import Task
from amppi.outer_loop import EvalConfig, RunResult, checkpoint, row_iterations
from amppi.outer_loop.builder import RunPlan
from amppi.records import provenance
from amppi.records.atomic import write_atomic
from amppi.records.manifest import run_manifest, write_manifest
from amppi.records.rows import read_results, to_csv
from amppi.tuning.tuned import best_point

#: The result class :func:`load` builds (:class:`~amppi.tuning.TuneResult`).
Result = TypeVar("Result")

__all__ = [
    "CHECKPOINT_FILE",
    "MANIFEST_FILE",
    "RESULTS_FILE",
    "SOURCE",
    "load",
    "resumable",
    "run_folder",
    "save",
    "settings_record",
]

#: The rows file :func:`save` writes into its folder.
RESULTS_FILE = "results.csv"
#: The manifest file :func:`save` writes beside it.
MANIFEST_FILE = "manifest.json"
#: ``manifest.json``'s ``config.source`` for a saved :class:`~amppi.tuning.TuneResult`.
SOURCE = "amppi.tune"
#: The checkpoint a run given ``out`` keeps in that folder (``tune``: after every chunk;
#: ``tune_host``: after every evaluation).
CHECKPOINT_FILE = "checkpoint.npz"


def save(result: Any, folder: str | Path) -> Path:
    """Write a :class:`~amppi.tuning.TuneResult`'s ``folder/results.csv`` and
    ``folder/manifest.json`` (:meth:`~amppi.tuning.TuneResult.save`).

    Returns:
        The folder.
    """
    folder = Path(folder)
    rows = result.rows()
    iterations = int(result.iteration[-1]) + 1 if result.iteration.size else 0
    config = {
        "source": SOURCE,
        "systems": [result.task.name],
        "methods": list(result.methods),
        "seeds": [int(s) for s in result.seeds],
        "iterations": iterations,
        "num_initial": result.design_size,
        "design_size": result.design_size,
        "batch": result.batch,
        **provenance.jsonable(result.config),
    }
    timings = {"compile_s": result.compile_s, "run_s": result.run_s}
    manifest = run_manifest(config, timings)
    task = {f.name: getattr(result.task, f.name) for f in dataclasses.fields(result.task)}
    manifest["task"] = provenance.jsonable({k: v for k, v in task.items() if k != "env"})
    write_atomic(folder / RESULTS_FILE, to_csv(rows))
    write_manifest(folder / MANIFEST_FILE, manifest)
    return folder


def load(cls: type[Result], folder: str | Path, task: Task | None = None) -> Result:
    """The ``cls`` instance :func:`save` wrote into ``folder``
    (:meth:`~amppi.tuning.TuneResult.load`).

    Raises:
        ValueError: as :meth:`~amppi.tuning.TuneResult.load` says.
        amppi.records.rows.ResultsError: ``results.csv`` is corrupt.
    """
    from amppi import envs

    folder = Path(folder)
    try:
        manifest = json.loads((folder / MANIFEST_FILE).read_text())
    except (OSError, ValueError) as error:
        raise ValueError(f"{folder}: no saved tuning run ({MANIFEST_FILE}: {error})") from None
    config = manifest.get("config", {})
    if config.get("source") != SOURCE or "task" not in manifest:
        raise ValueError(
            f"{folder}: {MANIFEST_FILE} is not a saved TuneResult's (a sweep's folder? "
            "python -m experiments.report and experiments.stats read those)"
        )
    name = config["systems"][0]
    if task is None:
        if name not in envs.NAMES:
            raise ValueError(
                f"{folder}: system {name!r} is not one of ours ({', '.join(envs.NAMES)}); "
                "pass its Task: TuneResult.load(folder, task=...)"
            )
        from amppi.tuning.user_task import as_task

        fields = {k: v for k, v in manifest["task"].items() if k != "name"}
        task = as_task(name, **fields)
    rows = read_results(folder / RESULTS_FILE)
    methods, seeds = tuple(config["methods"]), tuple(config["seeds"])
    shape = (len(methods), len(seeds))
    if not rows or len(rows) % (shape[0] * shape[1]):
        raise ValueError(
            f"{folder}: {len(rows)} rows do not fill {shape[0]} methods x {shape[1]} seeds"
        )
    evaluations = len(rows) // (shape[0] * shape[1])
    column = lambda key, dtype: np.asarray([r[key] for r in rows], dtype).reshape(
        *shape, evaluations, *np.shape(rows[0][key])
    )
    history = RunResult(
        x=column("x", np.float32),
        g=column("g", np.float32),
        g_std=column("g_std", np.float32),
        nonfinite_rollouts=column("nonfinite_rollouts", np.int32),
        kept_plan_steps=column("kept_plan_steps", np.int32),
    )
    if [r["method"] for r in rows[:: shape[1] * evaluations]] != list(methods):
        raise ValueError(f"{folder}: {RESULTS_FILE}'s rows are not in the manifest's order")
    named = task.named_values(jnp.asarray(history.x))
    for part in ("phi", "psi"):
        for key, values in named[part].items():
            saved = np.asarray([r[part].get(key, np.nan) for r in rows]).reshape(values.shape)
            if not np.allclose(np.asarray(values), saved, rtol=1e-4, equal_nan=True):
                raise ValueError(
                    f"{folder}: the task's ranges do not decode the saved x to the saved "
                    f"{part} {key!r}: pass the Task that was tuned"
                )
    sizes = EvalConfig(**{f.name: config[f.name] for f in dataclasses.fields(EvalConfig)})
    batch, design = int(config["batch"]), int(config["design_size"])
    iteration = row_iterations(evaluations, design, batch)
    best = {
        method: best_point(task, method, history, seeds, m, iteration)
        for m, method in enumerate(methods)
    }
    timings = manifest.get("timings", {})
    return cls(
        task=task,
        methods=methods,
        seeds=seeds,
        config=sizes,
        history=history,
        best=types.MappingProxyType(best),
        compile_s=float(timings.get("compile_s", 0.0)),
        run_s=float(timings.get("run_s", 0.0)),
        batch=batch,
        design_size=design,
    )


def settings_record(
    task: Task,
    plan: RunPlan,
    config: EvalConfig,
    seeds: tuple[int, ...],
    runner: str = "tune",
) -> dict:
    """All that shapes a run's numbers, as JSON types (compared on resume).

    The function that runs it (``runner``: ``"tune"`` or ``"tune_host"``, whose carries
    and checkpoints differ), the task's fields (ranges, true theta, sizes; a user's
    ``Env`` by its functions' qualified names), the evaluation sizes, the iterations,
    the initial design, the batch, each method's random stream, factory and options,
    and the seeds. Chunking, progress and callbacks change no number and are not part
    of it; nor is ``tune_host``'s ``evaluate``, which a run may go on with after a fix.
    """
    fields = {f.name: getattr(task, f.name) for f in dataclasses.fields(task)}
    return provenance.jsonable(
        {
            "runner": runner,
            "system": fields,
            "evaluation": dataclasses.asdict(config),
            "iterations": plan.iterations,
            "batch": plan.batch,
            "initial_design": {"num_initial": plan.num_initial, "kind": plan.initial_design},
            "methods": {
                m.name: {"id": m.stream, "factory": m.factory, "options": dict(m.options)}
                for m in plan.methods
            },
            "seeds": list(seeds),
        }
    )


def run_folder(out: str | Path) -> Path:
    """``out`` as a run's folder: a folder, or a path where none exists yet.

    Raises:
        ValueError: ``out`` is an existing file, not a folder.
    """
    folder = Path(out)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"out={str(out)!r} is a file; out names the run's folder")
    return folder


def resumable(folder: Path, record: dict) -> dict | None:
    """The manifest of ``folder``'s checkpoint if a run of settings ``record``
    (:func:`settings_record`) may go on from it; ``None`` where there is none to go on from.

    Raises:
        amppi.outer_loop.checkpoint.CheckpointError: the checkpoint is unreadable, or
            was made under other settings or by other amppi code (every difference
            named), or the folder holds another run's results and no checkpoint.
    """
    path = folder / CHECKPOINT_FILE
    if not path.exists():
        if (folder / MANIFEST_FILE).exists():
            raise checkpoint.CheckpointError(
                f"{folder} holds the results of another run ({MANIFEST_FILE}) and no "
                f"{CHECKPOINT_FILE} to go on from: give another out, or empty the folder"
            )
        return None
    manifest = checkpoint.read_manifest(path)
    found = provenance.differences(manifest.get("settings", {}), record)
    there = manifest.get("code", {}).get("amppi_sha256", "?")
    if there != provenance.code_fingerprint():
        found.append(
            f"code: amppi sources {there[:12]} there, {provenance.code_fingerprint()[:12]} now"
        )
    if found:
        runner = manifest.get("settings", {}).get("runner", "tune")  # the one that made it
        raise checkpoint.CheckpointError(
            f"{path}: checkpoint of another run, at iteration {manifest.get('iteration')} of "
            f"{manifest.get('settings', {}).get('iterations')}: {'; '.join(found)}. Call "
            f"{runner} with the settings it was made with to go on, or give another out to "
            "start anew"
        )
    return manifest
