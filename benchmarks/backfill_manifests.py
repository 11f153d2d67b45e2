"""Give finished sweeps made before issue 38 the manifest fields a new sweep writes.

``python -m benchmarks.backfill_manifests [RESULTS]``: each ``manifest.json`` beside a
``results.csv`` that the sweep did not write (no ``processes``, or ``backfilled``) gets
:mod:`amppi.study.manifest`'s fields as far as the cells (``cells/SYSTEM/METHOD/seedN``
``.json``, ``.csv``) record them, ``config.out`` ``"."``, and from ``README.md``
(``"source": "README"``): the commits its Code line names whose ``amppi/`` tree has the
cells' sha256, ``pinned``, and GP-BO's ``fit_protocol`` where a
:data:`README_PROTOCOLS` quote is in it. The rest is ``"unknown"``; other keys are kept.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import re
import subprocess
import tarfile
from collections import Counter, defaultdict
from pathlib import Path

from amppi.records.manifest import sources_digest, write_manifest
from amppi.study.resume import recorded_settings

UNKNOWN = "unknown"
ROOT = Path(__file__).resolve().parents[1]
_GP, _MAP = ("gp-homo", "gp-hetero"), ("gp-homo-map", "gp-hetero-map")
_ENDS = [f"{w}_{e}" for w in ("iterations", "pre_collection_rows") for e in ("from", "to")]
_ONLINE = {"kind": "online", "pre_collected_points": 0, "refit": "always"}
_PREFIT = {"kind": "pre-fitted", "pre_collected_points": 400, "refit": "never"}
_KINDS = {  # the methods a README sentence is about, and the protocol it gives them
    "online": (_GP, _ONLINE),
    "map": (_MAP, {**_ONLINE, "refit": UNKNOWN}),
    "prefit": (_GP, _PREFIT),
    "prefit?": (_GP, {**_PREFIT, "refit": UNKNOWN}),
}
#: (folder relative to results/, a _KINDS key, the quote of its README.md that says so)
README_PROTOCOLS = [
    ("paper/pendulum", "online", 'refit by marginal likelihood at every ask (`refit="always"`'),
    ("paper/pendulum", "map", "`gp-homo-map` / `gp-hetero-map`: MAP under the informative"),
    ("paper/panda_reach", "online", "GP-BO refit at every ask (online)"),
    ("paper/panda_reach", "map", "the `-map` variants MAP-online with zero prior mean"),
    ("paper/half_cheetah", "online", "online (hyper-parameters refitted each iteration on the"),
    ("paper/half_cheetah", "map", "at this code the sweep had no pre-collection"),
    ("paper/fetch_reach", "online", "online (hyper-parameters refitted each iteration on the"),
    ("paper/fetch_reach", "map", "at this code the sweep had no pre-collection"),
    ("paper/pendulum_gp_pretrained", "prefit", "hyper-parameters fitted once on 400 pre-collected"),
    ("paper/pendulum_lambda_log_gp", "prefit?", "400 points (`PAPER_PRETRAIN_POINTS`), and the"),
    ("panda_wide/cpu_reduced", "online", "`gp-homo` and `gp-hetero` refit at every ask (online)"),
    ("paper/half_cheetah_c_gp", "prefit", "hyper-parameters fitted once on 400 uniform points"),
    ("paper/fetch_reach_c_gp", "prefit", "hyper-parameters fitted once on 400 uniform points"),
]


def _git(*args: str) -> bytes | None:
    done = subprocess.run(["git", *args], capture_output=True, cwd=ROOT)
    return done.stdout if done.returncode == 0 else None


def tree_sha256(commit: str) -> tuple[str, str] | None:
    """``(full commit, its amppi/ .py files' code_fingerprint)``; ``None``: no such commit."""
    full = _git("rev-parse", "--verify", "-q", f"{commit}^{{commit}}")
    tar = full and _git("archive", "--format=tar", full.decode().strip(), "amppi")
    if not tar:
        return None
    with tarfile.open(fileobj=io.BytesIO(tar)) as files:
        py = [f for f in files if f.isfile() and f.name.endswith(".py")]
        digest = sources_digest((f.name[len("amppi/") :], files.extractfile(f).read()) for f in py)
    return full.decode().strip(), digest


def code_record(code: dict) -> dict:
    """A cell's ``{"amppi_sha256", "git"}`` as :func:`amppi.records.manifest.code_that_ran`'s."""
    git, sha256 = code.get("git") or {}, code.get("amppi_sha256")
    head = git.get("commit") and tree_sha256(git["commit"])
    sha, same = (head[1], head[1] == sha256) if head else (UNKNOWN, UNKNOWN)
    git = {**git, "head_amppi_sha256": sha, "head_is_code": same} if git.get("commit") else None
    return {"amppi_sha256": sha256, "git": git}


def readme_code(readme: str, sha256: str) -> dict:
    """``commit`` and ``pinned`` from the README's Code line: the commits it names whose
    ``amppi/`` tree rehashes to ``sha256`` (``rehashed``), and whether it says pinned."""
    line = re.search(r"^- (?:\*\*)?Code(?:\*\*)?:(.*?)(?=^- |\Z)", readme, re.M | re.S)
    text = line.group(1) if line else ""
    named = [tree_sha256(c) for c in re.findall(r"`([0-9a-f]{7,40})`", text)]
    commits = list(dict.fromkeys(full for full, sha in filter(None, named) if sha == sha256))
    found = {"commits": commits, "source": "README", "rehashed": True} if commits else UNKNOWN
    pinned = {"value": True, "source": "README"} if re.search(r"\bpinned\b", text) else UNKNOWN
    return {"commit": found, "pinned": pinned}


def _one(values):  # the value every cell agrees on, else "unknown"
    texts = {json.dumps(v, sort_keys=True) for v in values}
    return json.loads(texts.pop()) if len(texts) == 1 else UNKNOWN


def system_record(system: str, cells: dict, rows: dict) -> dict:
    """:func:`amppi.study.manifest.system_settings`' fields from ``system``'s cells; the
    design's iterations: the first ones, where every method (2+) of a seed asks one x."""
    mine = [recorded_settings(r["settings"], system) for k, r in cells.items() if k[0] == system]
    rows = {k: v for k, v in rows.items() if k[0] == system}
    asked: dict = defaultdict(lambda: defaultdict(set))  # seed -> iteration -> x
    for (_, _, seed), cell in rows.items():
        for row in cell:
            asked[seed][int(row["iteration"])].add(row["x"])
    shared = [next(k for k in range(len(a) + 1) if len(a.get(k, ())) != 1) for a in asked.values()]
    design = _one([s["initial_design"] for s in mine])
    if design != UNKNOWN:
        several = len({method for _, method, _ in rows}) > 1
        design = {**design, "iterations": _one(shared) if several else UNKNOWN}
    sizes = ("num_samples", "horizon", "episode_length", "num_episodes")
    record = {
        **{k: _one([s["evaluation"][k] for s in mine]) for k in sizes},
        **{k: _one([s[k] for s in mine]) for k in ("iterations", "batch")},
        "evaluations_per_cell": _one([len(v) for v in rows.values()]),
        "initial_design": design,
        "system_options": _one([s["system_options"] for s in mine]),
    }
    physics = {"physics": _one([s["physics"] for s in mine])} if "physics" in mine[0] else {}
    return {**record, **physics}  # a MuJoCo system's: its impl option, else MJX (jax)


def process_record(keys: list, cells: dict) -> dict:
    """One entry of ``processes`` for the cells ``keys``, which share code and device."""
    groups = []
    for system in sorted({k[0] for k in keys}):
        mine = [k for k in keys if k[0] == system]
        seen = {"methods": sorted({k[1] for k in mine}), "seeds": sorted({k[2] for k in mine})}
        groups.append({"group": UNKNOWN, "system": system, **seen, **dict.fromkeys(_ENDS, UNKNOWN)})
    return {
        "derived_from": "cells",
        "note": "the process(es) that wrote these cells; earlier chunks are not recorded",
        "cells": len(keys),
        **dict.fromkeys(("started", "ended", "outcome", "executor"), UNKNOWN),
        "device": cells[keys[0]]["device"],
        "versions": _one([cells[k]["versions"] for k in keys]),
        "code": code_record(cells[keys[0]]["code"]),
        "groups": groups,
        "timings": UNKNOWN,
    }


def backfill(folder: Path, relative: str) -> dict:
    """``folder``'s manifest with the fields its cells and README give."""
    manifest = json.loads((folder / "manifest.json").read_text())
    cells, rows = {}, {}
    for path in sorted((folder / "cells").glob("*/*/seed*.json")):
        record = json.loads(path.read_text())
        key = (record["cell"]["system"], record["cell"]["method"], record["cell"]["seed"])
        cells[key] = record
        rows[key] = list(csv.DictReader(path.with_suffix(".csv").read_text().splitlines()))
    readme = (folder / "README.md").read_text() if (folder / "README.md").exists() else ""
    flat = " ".join(readme.split())
    said = [(_KINDS[k], q) for w, k, q in README_PROTOCOLS if w == relative and q in flat]
    protocols = {m: {**fit, "source": "README", "quote": q} for (ms, fit), q in said for m in ms}
    methods = {}
    for m in manifest["config"]["methods"]:
        given = [r["settings"]["methods"][m]["options"] for k, r in cells.items() if k[1] == m]
        fit = protocols.get(m, UNKNOWN)
        methods[m] = {"given": _one(given), "resolved": UNKNOWN, "fit_protocol": fit}
    shared: dict = defaultdict(list)
    for key, record in cells.items():
        shared[json.dumps([record["code"], record["device"]], sort_keys=True)].append(key)
    counted = Counter(json.dumps(r["code"], sort_keys=True) for r in cells.values())
    one = len(counted) == 1  # else cell_code and processes tell the codes apart
    top = code_record(json.loads(next(iter(counted)))) if one else {"amppi_sha256": UNKNOWN}
    top.update({"git": top.get("git", UNKNOWN), **readme_code(readme, top["amppi_sha256"])})
    return {
        **manifest,
        "config": {**manifest["config"], "out": "."},
        "code": top,
        "settings": {s: system_record(s, cells, rows) for s in manifest["config"]["systems"]},
        "methods": methods,
        "processes": [process_record(keys, cells) for keys in shared.values()],
        "processes_all_recorded": False,
        "cell_code": [{**json.loads(c), "cells": n} for c, n in counted.items()],
        "backfilled": "by benchmarks/backfill_manifests.py (issue 38) from the cells' JSON and "
        "CSV, and README.md where a field says source README; unknown: what neither records",
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, nargs="?", default=ROOT / "results")
    results = parser.parse_args().results
    for done in sorted(results.rglob("results.csv")):
        folder, relative = done.parent, str(done.parent.relative_to(results))
        if "cells" in Path(relative).parts:
            continue  # a cell's own file
        manifest = json.loads((folder / "manifest.json").read_text())
        if "processes" in manifest and "backfilled" not in manifest:
            continue  # the sweep wrote it
        write_manifest(folder / "manifest.json", backfill(folder, relative))
        print(f"{relative}: backfilled")


if __name__ == "__main__":
    main()
