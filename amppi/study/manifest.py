"""A sweep folder's ``manifest.json``: the code, settings, options and processes that made it.

Beside :func:`amppi.records.manifest.run_manifest`'s keys (``config``, ``versions``,
``device``, ``git_revision``, ``code``, ``xla_flags``, ``timings``), a sweep's manifest
holds:

- ``settings``: per system, the sizes as resolved (K, T, episode length, n_e, the
  initial design, the iterations), not the command line's ``None`` defaults
  (:func:`system_settings`);
- ``methods``: per method, its ``--set`` options, every factory option as resolved, and
  how a model-based method fits (:func:`method_record`; GP-BO pre-fitted on N
  pre-collected points or refitted online);
- ``processes``: one entry per process that ran in the folder, appended across resumes
  (:func:`process_entry`, :func:`finished_entry`): its start and end, outcome, device,
  versions, code, and each group's iterations done from and to;
- ``cell_code``: the code records of the finished cells, counted (:func:`cell_code`).

Paths are relative to the run folder (``config.out`` is ``"."``). The sweep writes the
manifest when a process starts (its entry appended, ``outcome`` ``"running"``) and when
it ends, however it ends (:func:`recorded_process`); a process killed outright leaves
its entry ``"running"`` with no end.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import inspect
import json
import math
import signal
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from amppi import envs
from amppi.optim import registry as optim
from amppi.records import host, provenance
from amppi.records import rows as result_rows
from amppi.records.manifest import code_that_ran, run_manifest, write_manifest
from amppi.study import cell_groups, checkpoint, pre_collection, resume
from amppi.study.cell_groups import Group
from amppi.study.config import SweepConfig
from amppi.study.stopping import Interrupted, TimeBudgetReached

__all__ = [
    "MANIFEST_FILE",
    "ProcessLog",
    "cell_code",
    "finished_entry",
    "fit_protocol",
    "group_progress",
    "merged_timings",
    "method_record",
    "outcome_of",
    "process_entry",
    "read_manifest",
    "recorded_process",
    "relative_config",
    "resolved_options",
    "sweep_manifest",
    "system_settings",
]

#: The manifest's name in a sweep's folder.
MANIFEST_FILE = "manifest.json"


def _strict_json(value: Any) -> Any:
    """``value`` as JSON types (:func:`amppi.records.provenance.jsonable`), non-finite
    floats as the strings ``"inf"``, ``"-inf"``, ``"nan"`` (strict JSON has none)."""
    value = provenance.jsonable(value)
    if isinstance(value, dict):
        return {k: _strict_json(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_strict_json(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


def relative_config(config: SweepConfig) -> dict:
    """The sweep's :class:`~amppi.study.config.SweepConfig` fields as given, ``out`` as
    ``"."`` (the run folder the manifest lies in)."""
    return {**dataclasses.asdict(config), "out": "."}


def system_settings(config: SweepConfig, system: str) -> dict:
    """The sizes a sweep ran ``system`` with, as resolved from the task's defaults.

    Returns:
        ``{"num_samples": K, "horizon": T, "episode_length", "num_episodes": n_e,
        "iterations", "batch", "evaluations_per_cell", "initial_design": {"kind",
        "num_initial", "iterations"}, "system_options", "fast_compile"}`` (compiled at
        LLVM's level 1, ``--fast-compile``), and ``"physics"`` for a MuJoCo system.
        ``initial_design.num_initial`` 0: each method draws its own (its resolved
        ``num_initial``); ``iterations``: those the shared design takes.
    """
    evaluation = config.eval_config().resolve(config.task(system))
    options = dict(config.system_options_for(system))
    record = {
        "num_samples": evaluation.num_samples,
        "horizon": evaluation.horizon,
        "episode_length": evaluation.episode_length,
        "num_episodes": evaluation.num_episodes,
        "iterations": config.iterations,
        "batch": config.batch,
        "evaluations_per_cell": config.evaluations(),
        "initial_design": {
            "kind": config.initial_design,
            "num_initial": config.num_initial,
            "iterations": config.design_size(),
        },
        "system_options": options,
        "fast_compile": config.fast_compile,
    }
    if system in envs.MJX_SYSTEMS:
        record["physics"] = envs.physics(system, options.get("impl"))
    return _strict_json(record)


def resolved_options(method: str, given: Mapping[str, Any]) -> dict:
    """Every keyword option of ``method``'s factory: its signature's default, replaced
    by ``given`` (the ``--set`` options and the shared ``num_initial``)."""
    parameters = list(inspect.signature(optim.get(method)).parameters.values())[2:]
    defaults = {p.name: p.default for p in parameters if p.default is not inspect.Parameter.empty}
    return {**defaults, **given}


def fit_protocol(options: Mapping[str, Any], pre_collected: int | None) -> dict | None:
    """How a model-based method fits its hyper-parameters, or ``None`` for one without.

    Args:
        options: the method's :func:`resolved_options`.
        pre_collected: the points its optimiser asks to be pre-collected
            (``Optimiser.pretrain.num_points``), ``None`` when it asks for none.

    Returns:
        ``{"kind": "pre-fitted", "pre_collected_points": N, "refit": "never"}`` (fitted
        once on N pre-collected evaluations, then held), ``{"kind": "online",
        "pre_collected_points": 0, "refit": "always" | "once"}`` (fitted on the run's
        own data), or ``None`` (no ``hyperparameters`` option and no pre-collection).
    """
    if pre_collected is not None:
        return {"kind": "pre-fitted", "pre_collected_points": pre_collected, "refit": "never"}
    if "hyperparameters" in options:
        return {"kind": "online", "pre_collected_points": 0, "refit": options.get("refit")}
    return None


def method_record(config: SweepConfig, method: str) -> dict:
    """``{"given": --set options, "resolved": every factory option, "fit_protocol"}``
    of ``method`` in the sweep (:func:`resolved_options`, :func:`fit_protocol`; its
    optimiser built for the first system, as the sweep builds it)."""
    given = config.factory_options(method)
    dim = config.task(config.systems[0]).space.ndim
    optimiser = optim.make(method, dim, config.evaluations(), **given)
    resolved = resolved_options(method, given)
    pretrain = getattr(optimiser, "pretrain", None)
    pre_collected = None if pretrain is None else pretrain.num_points
    return _strict_json(
        {
            "given": config.method_options(method),
            "resolved": resolved,
            "fit_protocol": fit_protocol(resolved, pre_collected),
        }
    )


def _pre_collection_rows(path: Path) -> int | None:
    """Rows per seed in a pre-collection file (``None``: no file, or unreadable)."""
    if not path.exists():
        return None
    try:
        with checkpoint.open_archive(path) as archive:
            return int(checkpoint.read_member(path, archive, "g").shape[1])
    except (checkpoint.CheckpointError, IndexError):  # the run itself reports the file
        return None


def group_progress(config: SweepConfig, out_dir: Path, group: Group) -> dict:
    """How far ``group`` is in ``out_dir``, read from its cells and checkpoints.

    Returns:
        ``{"iteration": iterations done (``config.iterations`` once its cells are
        written, the checkpoint's, else 0; ``None``: checkpoint unreadable),
        "pre_collection_rows": rows per seed in its pre-collection file (``None``: none)}``.
    """
    finished = all(
        result_rows.cell_path(out_dir, group.system, m, s).exists() for m, s in group.cells
    )
    path = resume.checkpoint_path(out_dir, group)
    rows = _pre_collection_rows(pre_collection.path_for(path))
    if finished:
        return {"iteration": config.iterations, "pre_collection_rows": rows}
    iteration: int | None = 0
    if path.exists():
        try:
            iteration = int(checkpoint.read_manifest(path)["iteration"])
        except (checkpoint.CheckpointError, KeyError, OSError, ValueError):
            iteration = None
    return {"iteration": iteration, "pre_collection_rows": rows}


def process_entry(
    started: str, executor: str, device: dict, versions: dict, code: dict, groups: Sequence
) -> dict:
    """A process's entry in ``processes`` when it starts.

    Args:
        started: its start, ISO 8601 UTC.
        executor: ``--executor``.
        device, versions, code: :func:`amppi.records.host.description`,
            :func:`amppi.records.host.versions`, :func:`amppi.records.manifest.code_that_ran`.
        groups: ``(Group, progress)`` pairs, progress :func:`group_progress` at start.
    """
    return {
        "started": started,
        "ended": None,
        "outcome": "running",
        "executor": executor,
        "device": device,
        "versions": versions,
        "code": code,
        "groups": [
            {
                "group": group.name or group.system,
                "system": group.system,
                "methods": list(group.methods),
                "seeds": list(group.seeds),
                "iterations_from": progress["iteration"],
                "iterations_to": None,
                "pre_collection_rows_from": progress["pre_collection_rows"],
                "pre_collection_rows_to": None,
            }
            for group, progress in groups
        ],
        "timings": [],
    }


def finished_entry(
    entry: dict, progress: Sequence[dict], outcome: str, ended: str, timings: Sequence
) -> dict:
    """``entry`` (:func:`process_entry`) once its process ends: ``progress`` (one
    :func:`group_progress` per group, in order) as ``*_to``, its outcome, end and the
    timings of the groups it finished."""
    groups = [
        {
            **group,
            "iterations_to": done["iteration"],
            "pre_collection_rows_to": done["pre_collection_rows"],
        }
        for group, done in zip(entry["groups"], progress, strict=True)
    ]
    return {**entry, "ended": ended, "outcome": outcome, "groups": groups, "timings": list(timings)}


def outcome_of(error: BaseException, out_dir: Path) -> str:
    """A process's ``outcome`` when ``error`` ended it: ``"stopped: time budget"``,
    ``"stopped: SIGTERM"`` (or the signal), or ``"error: Type: message"`` with ``out_dir``
    written as ``.``."""
    if isinstance(error, TimeBudgetReached):
        return "stopped: time budget"
    if isinstance(error, Interrupted):
        return f"stopped: {signal.Signals(error.signum).name}"
    if isinstance(error, KeyboardInterrupt | SystemExit):
        return f"stopped: {type(error).__name__}"
    text = str(error)
    for folder in sorted({str(out_dir.resolve()), str(out_dir)}, key=len, reverse=True):
        text = text.replace(folder, ".")
    return f"error: {type(error).__name__}: {text}"[:500]


def merged_timings(previous: Mapping[str, list], timings: Sequence[dict]) -> dict:
    """``previous`` timings by system, with ``timings`` (one per group) appended."""
    merged = {system: list(entries) for system, entries in previous.items()}
    for timing in timings:
        merged.setdefault(timing["system"], []).append(timing)
    return merged


def cell_code(config: SweepConfig, out_dir: Path) -> list[dict]:
    """The code records of the sweep's finished cells, each with its count of cells.

    Returns:
        ``[{"amppi_sha256", "git", "cells"}]``, one per distinct record, in the order
        of ``results.csv``'s cells.
    """
    found: dict[str, dict] = {}
    for system, method, seed in cell_groups.cells(config):
        path = result_rows.cell_path(out_dir, system, method, seed)
        if not path.exists():
            continue
        code = result_rows.read_settings(path).get("code") or {}
        key = json.dumps(code, sort_keys=True)
        record = found.setdefault(
            key, {"amppi_sha256": code.get("amppi_sha256"), "git": code.get("git"), "cells": 0}
        )
        record["cells"] += 1
    return list(found.values())


def sweep_manifest(config: SweepConfig, base: Mapping, processes: Sequence, cells: list) -> dict:
    """The sweep's whole manifest: ``base`` (:func:`amppi.records.manifest.run_manifest`
    of :func:`relative_config`) with ``settings`` (:func:`system_settings` per system),
    ``methods`` (:func:`method_record` per method), ``processes`` and ``cell_code``."""
    return {
        **base,
        "settings": {system: system_settings(config, system) for system in config.systems},
        "methods": {method: method_record(config, method) for method in config.methods},
        "processes": list(processes),
        "cell_code": cells,
    }


def read_manifest(path: Path) -> dict:
    """The manifest at ``path``, ``{}`` when there is none."""
    return json.loads(path.read_text()) if path.exists() else {}


def _now() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")


@dataclasses.dataclass
class ProcessLog:
    """What the running process adds to its entry: the timing of each group it finished."""

    timings: list = dataclasses.field(default_factory=list)


@contextlib.contextmanager
def recorded_process(config: SweepConfig, out_dir: Path, groups: Sequence[Group]) -> Iterator:
    """Append this process's entry to ``out_dir``'s manifest around the sweep's work.

    On entry the manifest is written with the entry (``outcome`` ``"running"``; a new
    folder's manifest is built whole from ``config``, an existing one keeps its other
    keys). On a normal exit the whole manifest is rewritten (:func:`sweep_manifest`);
    on an exception the entry gets its outcome (:func:`outcome_of`) and the exception
    goes on. Call it with the folder's lock held.

    Yields:
        A :class:`ProcessLog` to which the caller appends each group's timing.
    """
    path = out_dir / MANIFEST_FILE
    previous = read_manifest(path)
    processes = list(previous.get("processes", []))
    all_recorded = previous.get("processes_all_recorded", not previous)
    code = code_that_ran()
    entry = process_entry(
        _now(),
        config.executor,
        host.description(),
        host.versions(),
        code,
        [(group, group_progress(config, out_dir, group)) for group in groups],
    )
    start = previous or sweep_manifest(config, run_manifest(relative_config(config), {}), [], [])
    flags = {"processes_all_recorded": all_recorded}
    write_manifest(path, {**start, **flags, "processes": [*processes, entry]})
    log = ProcessLog()
    outcome = "finished"
    try:
        yield log
    except BaseException as error:
        outcome = outcome_of(error, out_dir)
        raise
    finally:
        progress = [group_progress(config, out_dir, group) for group in groups]
        done = [*processes, finished_entry(entry, progress, outcome, _now(), log.timings)]
        timings = merged_timings(previous.get("timings", {}), log.timings)
        if outcome == "finished":
            base = run_manifest(relative_config(config), timings)
            manifest = sweep_manifest(config, base, done, cell_code(config, out_dir))
        else:
            manifest = {**read_manifest(path), "timings": timings, "processes": done}
        write_manifest(path, {**manifest, **flags})
