"""What a sweep may reuse: finished cells and checkpoints made under the same settings.

A run's *settings record* (:func:`settings`) names all that shapes its numbers; a
finished cell keeps it beside its CSV (:func:`cell_record`) and a checkpoint in its
manifest. Before any compute the sweep checks every finished cell
(:func:`check_finished_cells`), and before a group runs, whether its checkpoint can be
resumed (:func:`resume_from`); what does not fit is refused with the differing fields
named (:func:`amppi.records.provenance.differences`).
"""

from __future__ import annotations

import dataclasses
import functools
import sys
from collections.abc import Sequence
from pathlib import Path

from amppi import envs
from amppi.optim import registry as optim
from amppi.records import host, provenance
from amppi.records import rows as result_rows
from amppi.study import checkpoint
from amppi.study.cell_groups import Group
from amppi.study.config import SweepConfig
from amppi.workarounds import xla_flags

__all__ = [
    "cell_record",
    "check_finished_cells",
    "checkpoint_path",
    "recorded_settings",
    "remove_checkpoint",
    "resume_from",
    "settings",
]


@functools.cache
def _solver_record(system: str, solver: object) -> dict | None:
    """The MJX solver options a system runs with (None without MJX), loaded once."""
    return envs.solver_settings(system, solver) if system in envs.MJX_SYSTEMS else None


def settings(config: SweepConfig, system: str, methods: Sequence[str]) -> dict:
    """The settings record of a run of ``methods`` on ``system``: all that shapes its numbers.

    The system's Task fields (Table 1 ranges, true theta, default sizes), for a MuJoCo
    system (:data:`amppi.envs.MJX_SYSTEMS`) its solver and the physics it runs on
    (``"physics"``: ``"c"``, ``"jax"`` or ``"warp"``, :func:`amppi.envs.physics` of its
    ``impl`` option, so ``impl=None`` records what it resolved to here), the
    evaluation sizes in effect, the iterations, the candidates per iteration
    (``--batch``), each method's random stream and ``--set`` options, and whether XLA
    compiled at LLVM's level 1 (``fast_compile``, ``--fast-compile``: other rounding)
    (:mod:`amppi.records.provenance` compares records on resume; a record from before a
    field existed is read with that field's old meaning, :func:`recorded_settings`).
    Chunking, progress, executors and the watchdog do not change a number and are
    not part of it.
    """
    task = config.task(system)
    evaluation = config.eval_config().resolve(task)
    options = dict(config.system_options_for(system))
    physics = (
        {"physics": envs.physics(system, options.get("impl"))} if system in envs.MJX_SYSTEMS else {}
    )
    return provenance.jsonable(
        {
            "system": {
                f.name: getattr(task, f.name) for f in dataclasses.fields(task) if f.name != "env"
            },
            "system_options": options,
            "solver": _solver_record(system, options.get("solver")),
            **physics,
            "evaluation": dataclasses.asdict(evaluation),
            "iterations": config.iterations,
            "batch": config.batch,
            "initial_design": {"num_initial": config.num_initial, "kind": config.initial_design},
            "methods": {
                m: {"id": optim.NAMES.index(m), "options": config.method_options(m)}
                for m in methods
            },
            "fast_compile": config.fast_compile,
        }
    )


# fields added to the settings record later, and the value every older record meant
_BEFORE = {"batch": 1, "fast_compile": False}


def recorded_settings(record: dict, system: str) -> dict:
    """A stored settings record of a run on ``system``, with the fields it predates at
    the value they had then.

    :data:`_BEFORE`: a record without ``batch`` was made with one candidate per
    iteration, one without ``fast_compile`` at XLA's default optimisation level. A
    MuJoCo system's record without ``physics`` ran on the physics its ``impl`` system
    option names, and on ``"jax"`` (MJX) without one. An empty record stays empty.
    """
    if not record:
        return record
    before = dict(_BEFORE)
    if system in envs.MJX_SYSTEMS:
        before["physics"] = (record.get("system_options") or {}).get("impl") or "jax"
    return {**before, **record}


def _differences(recorded: dict, expected: dict) -> list[str]:
    """:func:`amppi.records.provenance.differences`, a differing compile mode explained."""
    found = provenance.differences(recorded, expected)
    if recorded.get("fast_compile") != expected.get("fast_compile"):
        made = "with" if recorded.get("fast_compile") else "without"
        found = [
            f"{line} (made {made} --fast-compile, which rounds otherwise: rerun {made} it, "
            f"{xla_flags.FAST_COMPILE}=1 counting as with it)"
            if line.startswith("fast_compile:")
            else line
            for line in found
        ]
    return found


def cell_record(config: SweepConfig, system: str, method: str, seed: int) -> dict:
    """What a finished cell's JSON holds: its settings (compared on resume) and provenance."""
    return {
        "cell": {"system": system, "method": method, "seed": seed},
        "settings": settings(config, system, (method,)),
        "code": provenance.code_record(),
        "versions": host.versions(),
        "device": host.description(),
    }


def check_finished_cells(config: SweepConfig, out_dir: Path) -> None:
    """Validate every finished cell of the sweep before any compute.

    Raises:
        ResultsError: a cell is corrupt, has no settings record, or was computed
            under settings other than ``config``'s (the differing fields named).
    """
    other_code = []
    for system in config.systems:
        for method in config.methods:
            expected = settings(config, system, (method,))
            for seed in range(config.seeds):
                path = result_rows.cell_path(out_dir, system, method, seed)
                if not path.exists():
                    continue
                record = result_rows.read_settings(path)
                recorded = recorded_settings(record.get("settings", {}), system)
                found = _differences(recorded, expected)
                if found:
                    raise result_rows.ResultsError(
                        f"{path}: computed under other settings than this run's: "
                        f"{'; '.join(found)}. Rerun with the settings it was made with, "
                        "use another --out, or delete the cell to recompute it"
                    )
                result_rows.read_cell(
                    path,
                    system,
                    method,
                    seed,
                    config.iterations,
                    config.design_size(),
                    config.batch,
                )
                if record.get("code", {}).get("amppi_sha256") != provenance.code_fingerprint():
                    other_code.append(path)
    if other_code:
        print(
            f"warning: {len(other_code)} finished cell(s) were computed by other amppi code "
            f"(e.g. {other_code[0]}); they are kept, and each cell's JSON names its code",
            file=sys.stderr,
        )


def checkpoint_path(out_dir: Path, group: Group) -> Path:
    """Where ``group``'s checkpoint lives in the sweep's folder."""
    return out_dir / "checkpoints" / f"{group.name or group.system}.npz"


def _cells_finished(out_dir: Path, system: str, methods, seeds) -> bool:
    return all(
        result_rows.cell_path(out_dir, system, m, s).exists() for m in methods for s in seeds
    )


def resume_from(config: SweepConfig, group: Group, out_dir: Path) -> dict | None:
    """The manifest of the group's checkpoint if the run can go on from it, else ``None``.

    A checkpoint of this group's methods and seeds, made by this code under these
    settings, is resumed. A finished one (every iteration done, killed while its cells
    were written) serves any group whose cells it holds. A finished one whose cells are
    all written is stale and deleted. Anything else is refused.

    Raises:
        CheckpointError: unreadable, or made under other settings, code, methods or
            seeds (every difference named).
    """
    path = checkpoint_path(out_dir, group)
    if not path.exists():
        return None
    manifest = checkpoint.read_manifest(path)
    methods, seeds = tuple(manifest["methods"]), tuple(manifest["seeds"])
    shared = [m for m in methods if m in group.methods]
    recorded = recorded_settings(dict(manifest["settings"]), group.system)
    recorded["methods"] = {m: v for m, v in recorded["methods"].items() if m in shared}
    found = _differences(recorded, settings(config, group.system, shared))
    if manifest["code"]["amppi_sha256"] != provenance.code_fingerprint():
        found.append(
            f"code: amppi sources {manifest['code']['amppi_sha256'][:12]} there, "
            f"{provenance.code_fingerprint()[:12]} now (git {manifest['code']['git']} there)"
        )
    complete = manifest["iteration"] == config.iterations
    holds = set(group.methods) <= set(methods) and set(group.seeds) <= set(seeds)
    if not found and ((methods, seeds) == (group.methods, group.seeds) or (complete and holds)):
        return manifest
    if not found and complete and _cells_finished(out_dir, group.system, methods, seeds):
        remove_checkpoint(out_dir, path)
        return None
    if (methods, seeds) != (group.methods, group.seeds):
        found.append(
            f"methods {list(methods)} x seeds {list(seeds)} there, "
            f"{list(group.methods)} x {list(group.seeds)} now (the unfinished cells)"
        )
    raise checkpoint.CheckpointError(
        f"{path}: checkpoint of another run, at iteration {manifest['iteration']} of "
        f"{manifest['iterations']}: {'; '.join(found)}. Rerun with the settings it was made "
        "with to finish it, or delete it to start this group from iteration 0"
    )


def remove_checkpoint(out_dir: Path, path: Path) -> None:
    """Delete a finished group's checkpoint and the folders it leaves empty."""
    path.unlink()
    folder, root = path.parent, out_dir / "checkpoints"
    while folder.is_relative_to(root) and not any(folder.iterdir()):
        folder.rmdir()
        if folder == root:
            break
        folder = folder.parent
