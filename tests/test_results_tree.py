"""``results/``: REPORT.md names only folders that exist, and every run says what made it.

A run folder is one holding ``results.csv`` or ``cells/``. Each must have a
``manifest.json`` whose ``code`` and ``device`` records are filled, or a ``README.md`` with a
``- Code:`` line naming a commit or sha256 and a ``- Device:`` line. A folder with ``cells/``
and ``checkpoints/`` but no ``results.csv`` is a sweep still running (its manifest is
rewritten when it ends) and is left out until it finishes.

Every ``stats.md`` that tests the paper's claims comes from the current ``experiments.stats``:
its claims section says the difference's interval is a paired bootstrap, and every claim row
where the other method leads prints the reversed test (its test column names the method
ahead).

Every finished run folder (one holding ``results.csv``) has a ``manifest.json`` with the
fields of :mod:`amppi.study.manifest` (issue 38): the code (sources sha256), the resolved
settings of each system (K, T, episode length, n_e, iterations, initial design), each
method's options and fit protocol (GP-BO online or pre-fitted), the processes with their
device and code, and ``config.out`` ``"."``; the older runs' manifests were filled from
their cells by ``benchmarks/backfill_manifests.py``, which writes ``"unknown"`` where the
cells and README do not say, and only :data:`MAY_BE_UNKNOWN` may be.

Paths in REPORT.md are the backquoted names that start with ``paper/``, ``panda_wide/`` or
``results/`` (relative to ``results/``); globs (``*``) and ``commit:path`` references (kept
by git, not the tree) are not checked. Standard library only: no JAX, well under a second.
"""

from __future__ import annotations

import fnmatch
import json
import re
from pathlib import Path

import pytest

RESULTS = Path(__file__).resolve().parents[1] / "results"
REPORT = RESULTS / "REPORT.md"

_NAMED = re.compile(r"`((?:results/)?(?:paper|panda_wide)(?:/[^`\s]*)?)`")
_CODE_LINE = re.compile(r"^- Code:.*`[0-9a-f]{7,}`", re.MULTILINE)
_DEVICE_LINE = re.compile(r"^- Device: *\S", re.MULTILINE)


def named_paths(text: str) -> list[str]:
    """The results paths a markdown text names in backquotes, relative to ``results/``."""
    out = []
    for name in _NAMED.findall(text):
        if "*" in name:
            continue
        name = name.removeprefix("results/").rstrip("/")
        if name not in out:
            out.append(name)
    return out


def missing_paths(text: str, root: Path = RESULTS) -> list[str]:
    """The paths :func:`named_paths` finds in ``text`` that do not exist under ``root``."""
    return [name for name in named_paths(text) if not (root / name).exists()]


def run_folders(root: Path = RESULTS) -> list[Path]:
    """Every folder under ``root`` holding ``results.csv`` or ``cells/``, except live sweeps."""
    found = set()
    for marker in (*root.rglob("results.csv"), *root.rglob("cells")):
        folder = marker.parent
        if "cells" in folder.relative_to(root).parts:
            continue  # a results.csv inside cells/ belongs to its run, not a run of its own
        running = (folder / "cells").is_dir() and (folder / "checkpoints").is_dir()
        if running and not (folder / "results.csv").exists():
            continue
        found.add(folder)
    return sorted(found)


def provenance_problem(folder: Path) -> str | None:
    """Why ``folder`` does not say which code and device made it, or None when it does."""
    manifest = folder / "manifest.json"
    if manifest.exists():
        try:
            record = json.loads(manifest.read_text())
        except json.JSONDecodeError as error:
            return f"manifest.json does not parse: {error}"
        code = record.get("code") or {}
        device = record.get("device") or {}
        if code.get("amppi_sha256") and (device.get("devices") or device.get("backend")):
            return None
    readme = folder / "README.md"
    if readme.exists():
        text = readme.read_text()
        if _CODE_LINE.search(text) and _DEVICE_LINE.search(text):
            return None
        return "README.md lacks a '- Code: `<commit or sha256>`' or a '- Device:' line"
    return "neither a manifest.json with code and device nor a README.md"


#: The manifest fields that may read "unknown" (fnmatch patterns over dotted paths,
#: list items as ``[i]``): what the older runs' cells and READMEs do not record.
MAY_BE_UNKNOWN = (
    "code.commit",
    "code.pinned",
    "code.git.head_*",
    "settings.*.initial_design.iterations",
    "settings.*.evaluations_per_cell",
    "methods.*.resolved",
    "methods.*.fit_protocol",
    "methods.*.fit_protocol.refit",
    "processes[[]*[]].started",
    "processes[[]*[]].ended",
    "processes[[]*[]].outcome",
    "processes[[]*[]].executor",
    "processes[[]*[]].versions",
    "processes[[]*[]].timings",
    "processes[[]*[]].code.git.head_*",
    "processes[[]*[]].groups[[]*[]].*",
)
#: The keys of :func:`amppi.records.manifest.run_manifest` that the report, the statistics
#: and final_choice read, and the sweep's own (:func:`amppi.study.manifest.sweep_manifest`).
MANIFEST_KEYS = ("config", "versions", "device", "git_revision", "code", "timings")
SWEEP_KEYS = ("settings", "methods", "processes")
_SIZES = ("num_samples", "horizon", "episode_length", "num_episodes", "iterations")
_SHA256 = re.compile(r"[0-9a-f]{64}")
_GP_BO = ("gp-homo", "gp-hetero")  # the paper's GP-BO: its protocol must be known


def unknown_paths(value, path: str = "") -> list[str]:
    """The dotted paths in a JSON value whose value is the string ``"unknown"``."""
    if value == "unknown":
        return [path]
    if isinstance(value, dict):
        items = ((f"{path}.{k}" if path else k, v) for k, v in value.items())
    elif isinstance(value, list):
        items = ((f"{path}[{i}]", v) for i, v in enumerate(value))
    else:
        return []
    return [found for p, v in items for found in unknown_paths(v, p)]


def _may_be_unknown(path: str) -> bool:
    return any(fnmatch.fnmatchcase(path, pattern) for pattern in MAY_BE_UNKNOWN)


def _device_named(device) -> bool:
    return isinstance(device, dict) and bool(device.get("devices") or device.get("backend"))


def manifest_problem(record: dict) -> str | None:
    """Why a finished run's manifest does not say what made it, or None when it does."""
    missing = [k for k in (*MANIFEST_KEYS, *SWEEP_KEYS) if k not in record]
    if missing:
        return f"no {', '.join(missing)}"
    config = record["config"]
    if config.get("out") != ".":
        return f"config.out is {config.get('out')!r}, not '.' (paths relative to the run)"
    if not _SHA256.fullmatch(str((record["code"] or {}).get("amppi_sha256"))):
        return "code.amppi_sha256 is not a sha256"
    for system in config.get("systems", ()):
        settings = record["settings"].get(system)
        if not isinstance(settings, dict):
            return f"settings.{system} missing"
        sizes = [k for k in _SIZES if not isinstance(settings.get(k), int)]
        design = settings.get("initial_design") or {}
        if sizes or not (isinstance(design.get("kind"), str) and "num_initial" in design):
            return f"settings.{system}: {sizes or 'initial_design'} not resolved"
    for method in config.get("methods", ()):
        options = record["methods"].get(method)
        if not isinstance(options, dict) or not isinstance(options.get("given"), dict):
            return f"methods.{method}: no given options"
        if not ({"resolved", "fit_protocol"} <= set(options)):
            return f"methods.{method}: no resolved options or fit_protocol"
        fit = options["fit_protocol"]
        kind = fit.get("kind") if isinstance(fit, dict) else None
        if method in _GP_BO and kind not in ("online", "pre-fitted"):
            return f"methods.{method}: GP-BO neither online nor pre-fitted: {fit!r}"
    processes = record["processes"]
    if not processes:
        return "no processes"
    for i, entry in enumerate(processes):
        sha = (entry.get("code") or {}).get("amppi_sha256")
        if not _device_named(entry.get("device")) or not _SHA256.fullmatch(str(sha)):
            return f"processes[{i}]: no device or code"
    stray = [p for p in unknown_paths(record) if not _may_be_unknown(p)]
    return f"unknown where it must be known: {', '.join(stray)}" if stray else None


_PAIRED_NOTE = "resamples the seeds both methods hold pair by pair"


def stats_problem(text: str) -> str | None:
    """Why a ``stats.md`` text predates the paired intervals and reversed p, or None."""
    if "## The paper's section 5.4 claims" not in text:
        return None
    if _PAIRED_NOTE not in text:
        return "its claims section does not say the intervals are paired"
    for line in text.splitlines():
        cells = [c.strip() for c in line.split("|")[1:-1]]
        if len(cells) != 10 or " ahead of " not in cells[1]:
            continue
        difference = cells[4].split(" ")[0]
        if difference.startswith("-") and "reversed:" not in cells[6]:
            return f"a claim where the other method leads prints the forward p: {line}"
    return None


def test_every_stats_md_has_paired_intervals_and_reversed_p():
    found = sorted(RESULTS.rglob("stats.md"))
    assert found, "no stats.md under results/"
    problems = {str(f.relative_to(RESULTS)): stats_problem(f.read_text()) for f in found}
    assert {k: v for k, v in problems.items() if v} == {}


def test_a_stale_stats_md_is_caught():
    header = "## The paper's section 5.4 claims\n\n"
    row = (
        "| p | a ahead of b | end | 10 vs 10 | -5.0 [-9.0, -1.0] | -1% [-2%, 0%] "
        "| paired | 1 | 1 | not shown |"
    )
    assert stats_problem("# no claims\n") is None
    assert "paired" in stats_problem(header + row)
    assert "forward p" in stats_problem(header + _PAIRED_NOTE + "\n" + row)
    fixed = row.replace("| paired |", "| paired, reversed: b ahead |")
    assert stats_problem(header + _PAIRED_NOTE + "\n" + fixed) is None


def test_report_names_only_folders_that_exist():
    text = REPORT.read_text()
    assert named_paths(text), "REPORT.md names no results folder: the pattern is stale"
    assert missing_paths(text) == []


def test_every_run_folder_names_its_code_and_device():
    folders = run_folders()
    assert folders, "no run folder found under results/"
    problems = {str(f.relative_to(RESULTS)): provenance_problem(f) for f in folders}
    assert {k: v for k, v in problems.items() if v} == {}


def test_every_finished_run_has_a_manifest_of_code_settings_options_and_devices():
    folders = [f for f in run_folders() if (f / "results.csv").exists()]
    assert folders, "no finished run folder under results/"
    problems = {}
    for folder in folders:
        path = folder / "manifest.json"
        record = json.loads(path.read_text()) if path.exists() else None
        problems[str(folder.relative_to(RESULTS))] = (
            "no manifest.json" if record is None else manifest_problem(record)
        )
    assert {k: v for k, v in problems.items() if v} == {}


def _manifest(**changes) -> dict:
    """A finished run's manifest as the sweep writes it, with ``changes`` (dotted keys)."""
    sha = "ab" * 32
    record = {
        "config": {"systems": ["pendulum"], "methods": ["gp-homo", "tpe"], "out": "."},
        "versions": {},
        "device": {"backend": "cpu"},
        "git_revision": None,
        "code": {"amppi_sha256": sha, "git": None},
        "timings": {},
        "settings": {
            "pendulum": {
                **dict.fromkeys(_SIZES, 10),
                "initial_design": {"kind": "uniform", "num_initial": 5, "iterations": 5},
            }
        },
        "methods": {
            "gp-homo": {"given": {}, "resolved": {}, "fit_protocol": {"kind": "online"}},
            "tpe": {"given": {}, "resolved": {}, "fit_protocol": None},
        },
        "processes": [{"device": {"devices": ["cpu"]}, "code": {"amppi_sha256": sha}}],
    }
    for dotted, value in changes.items():
        *parents, last = dotted.split("__")
        target = record
        for key in parents:
            target = target[int(key)] if isinstance(target, list) else target[key]
        target[last] = value
    return record


@pytest.mark.parametrize(
    ("changes", "problem"),
    [
        ({}, None),
        ({"methods__tpe__resolved": "unknown", "processes__0__started": "unknown"}, None),
        ({"config__out": "/tmp/run"}, "config.out"),
        ({"code__amppi_sha256": "unknown"}, "sha256"),
        ({"settings__pendulum__horizon": None}, "not resolved"),
        ({"settings__pendulum__num_samples": "unknown"}, "not resolved"),
        ({"methods__gp-homo__fit_protocol": "unknown"}, "GP-BO"),
        ({"methods__tpe__given": "unknown"}, "given"),
        ({"processes": []}, "no processes"),
        ({"processes__0__device": {}}, "processes[0]"),
        ({"device": "unknown"}, "unknown where it must be known: device"),
        ({"timings": None, "settings__pendulum__batch": "unknown"}, "settings.pendulum.batch"),
    ],
)
def test_a_manifest_without_code_settings_options_or_devices_is_caught(changes, problem):
    found = manifest_problem(_manifest(**changes))
    assert (found is None) if problem is None else (problem in found), found


def test_a_manifest_of_the_old_form_is_caught():
    old = _manifest()
    for key in SWEEP_KEYS:
        del old[key]
    assert manifest_problem(old) == "no settings, methods, processes"


def test_a_fake_name_is_caught(tmp_path):
    (tmp_path / "paper" / "pendulum").mkdir(parents=True)
    text = "see `paper/pendulum/` and `paper/no_such_run/`, not `84e1a29:results/old/`"
    assert named_paths(text) == ["paper/pendulum", "paper/no_such_run"]
    assert missing_paths(text, tmp_path) == ["paper/no_such_run"]


@pytest.mark.parametrize(
    ("files", "problem"),
    [
        ({}, "neither"),
        ({"manifest.json": '{"code": {}, "device": {"devices": ["cpu"]}}'}, "neither"),
        ({"README.md": "# a run\n\n- Device: cpu\n"}, "lacks"),
        ({"README.md": "- Code: sha256 `25f316ec406e`\n- Device: the CPU\n"}, None),
        ({"manifest.json": '{"code": {"amppi_sha256": "ab"}, "device": {"backend": "cpu"}}'}, None),
    ],
)
def test_a_run_without_provenance_is_caught(tmp_path, files, problem):
    run = tmp_path / "paper" / "run"
    (run / "cells").mkdir(parents=True)
    (run / "results.csv").write_text("system,method,seed,iteration,g\n")
    for name, text in files.items():
        (run / name).write_text(text)
    assert run_folders(tmp_path) == [run]
    found = provenance_problem(run)
    assert (found is None) if problem is None else (problem in found)


def test_a_live_sweep_is_left_out_until_it_writes_results(tmp_path):
    run = tmp_path / "paper" / "live"
    (run / "cells").mkdir(parents=True)
    (run / "checkpoints").mkdir()
    assert run_folders(tmp_path) == []
    (run / "results.csv").write_text("system\n")
    assert run_folders(tmp_path) == [run]
