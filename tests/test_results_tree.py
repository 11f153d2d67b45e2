"""``results/``: REPORT.md names only folders that exist, and every run says what made it.

A run folder is one holding ``results.csv`` or ``cells/``. Each must have a
``manifest.json`` whose ``code`` and ``device`` records are filled, or a ``README.md`` with a
``- Code:`` line naming a commit or sha256 and a ``- Device:`` line. A folder with ``cells/``
and ``checkpoints/`` but no ``results.csv`` is a sweep still running (its manifest is written
at the end) and is left out until it finishes.

Every ``stats.md`` that tests the paper's claims comes from the current ``experiments.stats``:
its claims section says the difference's interval is a paired bootstrap, and every claim row
where the other method leads prints the reversed test (its test column names the method
ahead).

Paths in REPORT.md are the backquoted names that start with ``paper/``, ``panda_wide/`` or
``results/`` (relative to ``results/``); globs (``*``) and ``commit:path`` references (kept
by git, not the tree) are not checked. Standard library only: no JAX, well under a second.
"""

from __future__ import annotations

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
