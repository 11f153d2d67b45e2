"""A sweep's manifest.json: the code that ran, resolved settings and options, every process."""

import contextlib
import json
import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest

import amppi
from amppi.records import host, provenance
from amppi.records.manifest import checkout_record, code_that_ran, sources_digest
from amppi.study import checkpoint
from amppi.study import manifest as sweep_manifest
from amppi.study.cell_groups import Group
from amppi.study.stopping import Interrupted, StopRequest, TimeBudgetReached
from amppi.study.sweep import SweepConfig, run_sweep
from tests.experiments.test_sweep import TINY  # one tiny sweep: its programs compile once


def _git(folder: Path, *args: str) -> None:
    subprocess.run(["git", *args], cwd=folder, check=True, capture_output=True)


def test_the_digest_of_the_files_on_disk_is_the_code_fingerprint():
    root = Path(amppi.__file__).resolve().parent
    files = [(str(p.relative_to(root)), p.read_bytes()) for p in root.rglob("*.py")]
    assert sources_digest(files) == provenance.code_fingerprint()


def test_checkout_record_says_whether_head_is_the_code_that_ran(tmp_path):
    package = tmp_path / "pkg"
    (package / "sub").mkdir(parents=True)
    (package / "a.py").write_text("x = 1\n")
    (package / "sub" / "b.py").write_text("y = 2\n")
    assert checkout_record(package, "0" * 64) is None  # no .git: nothing guessed

    _git(tmp_path, "init", "-q")
    _git(tmp_path, "add", ".")
    _git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "c")
    files = [("a.py", b"x = 1\n"), ("sub/b.py", b"y = 2\n")]
    clean = checkout_record(package, sources_digest(files))
    assert (clean["dirty"], clean["head_is_code"], len(clean["commit"])) == (False, True, 40)

    (package / "a.py").write_text("x = 3\n")
    edited = sources_digest([("a.py", b"x = 3\n"), files[1]])
    dirty = checkout_record(package, edited)
    assert (dirty["dirty"], dirty["head_is_code"]) == (True, False)
    assert dirty["head_amppi_sha256"] == clean["head_amppi_sha256"] != edited
    given = {"commit": dirty["commit"], "dirty": True}  # HEAD already read: git asked less
    assert checkout_record(package, edited, given) == dirty
    assert checkout_record(package, edited, {"commit": None, "dirty": None}) is None


def test_the_code_that_ran_is_read_once_per_process(monkeypatch):
    first, revision, found = code_that_ran(), host.git_revision(), host.versions()
    if first["git"] is not None:  # one reading of HEAD for both records
        assert revision == {k: first["git"][k] for k in ("commit", "dirty")}

    def fail(*args, **kwargs):
        raise AssertionError("read again")

    monkeypatch.setattr(subprocess, "run", fail)
    monkeypatch.setattr(host.metadata, "version", fail)
    again = code_that_ran()
    assert again == first and host.git_revision() == revision and host.versions() == found
    again["amppi_sha256"] = again["git"] = None  # each call's record is the caller's own
    assert code_that_ran() == first


def test_settings_are_resolved_and_methods_say_how_gp_bo_fits():
    config = SweepConfig(**{**TINY, "methods": ("random", "gp-homo", "gp-homo-map")}, out=".")
    settings = sweep_manifest.system_settings(config, "pendulum")
    task = config.task("pendulum")
    assert (settings["num_samples"], settings["horizon"]) == (task.num_samples, task.horizon)
    assert (settings["episode_length"], settings["num_episodes"]) == (15, 2)
    assert settings["initial_design"] == {"kind": "uniform", "num_initial": 1, "iterations": 1}
    homo, online = (sweep_manifest.method_record(config, m) for m in ("gp-homo", "gp-homo-map"))
    assert homo["fit_protocol"] == {
        "kind": "pre-fitted",
        "pre_collected_points": 400,
        "refit": "never",
    }
    assert online["fit_protocol"]["kind"] == "online" and online["resolved"]["refit"] == "always"
    assert homo["given"] == {} and homo["resolved"]["num_initial"] == 1
    assert sweep_manifest.method_record(config, "random")["fit_protocol"] is None
    bore = SweepConfig(**{**TINY, "methods": ("bore-mlp",)}, options=(("bore-mlp", "epochs", 3),))
    resolved = sweep_manifest.method_record(bore, "bore-mlp")["resolved"]
    assert resolved["epochs"] == 3 and resolved["saturation"] == "inf"  # strict JSON


def test_a_process_entry_records_its_outcome_and_iterations(tmp_path):
    group = Group("pendulum", ("random",), (0, 1), (("random", 0), ("random", 1)))
    progress = {"iteration": 2, "pre_collection_rows": None}
    entry = sweep_manifest.process_entry("t0", "local", {}, {}, {}, [(group, progress)])
    assert entry["outcome"] == "running" and entry["groups"][0]["iterations_from"] == 2
    done = sweep_manifest.finished_entry(
        entry, [{"iteration": 3, "pre_collection_rows": None}], "finished", "t1", []
    )
    assert (done["ended"], done["groups"][0]["iterations_to"]) == ("t1", 3)
    assert sweep_manifest.outcome_of(TimeBudgetReached("x"), tmp_path) == "stopped: time budget"
    assert sweep_manifest.outcome_of(Interrupted(signal.SIGTERM, "x"), tmp_path).endswith("SIGTERM")
    error = ValueError(f"{tmp_path.resolve()}/cells/a.csv is broken")
    assert (
        sweep_manifest.outcome_of(error, tmp_path) == "error: ValueError: ./cells/a.csv is broken"
    )
    merged = sweep_manifest.merged_timings({"pendulum": [{"run_s": 1}]}, [{"system": "pendulum"}])
    assert len(merged["pendulum"]) == 2


@contextlib.contextmanager
def monkeypatch_iteration(iteration: int):
    """Within the block, every checkpoint reads as holding ``iteration`` iterations."""
    original = checkpoint.read_manifest
    checkpoint.read_manifest = lambda path: {"iteration": iteration}
    try:
        yield
    finally:
        checkpoint.read_manifest = original


class StopAfter(StopRequest):
    """A stop requested once the checkpoint at ``path`` holds ``iterations``."""

    def __init__(self, path: Path, iterations: int):
        super().__init__()
        self.path, self.iterations = path, iterations

    def check(self, where: str) -> None:
        if (
            self.path.exists()
            and checkpoint.read_manifest(self.path)["iteration"] >= self.iterations
        ):
            self.signum = signal.SIGTERM
        super().check(where)


def test_each_process_appends_its_entry_and_keeps_the_earlier_ones(tmp_path):
    """Without compute: a process stopped by the time budget at a checkpoint of iteration
    2, then one that finishes, as the sweep's two processes would record them."""
    config = SweepConfig(**TINY, out=str(tmp_path))
    group = Group("pendulum", ("random",), (0, 1), (("random", 0), ("random", 1)))
    path = tmp_path / "checkpoints" / "pendulum.npz"
    with pytest.raises(TimeBudgetReached), monkeypatch_iteration(2):
        with sweep_manifest.recorded_process(config, tmp_path, [group]):
            running = json.loads((tmp_path / "manifest.json").read_text())
            assert running["processes"][0]["outcome"] == "running"
            path.parent.mkdir()
            path.write_bytes(b"")  # stands for the group's checkpoint, at iteration 2
            raise TimeBudgetReached("stopped")
    with monkeypatch_iteration(2):
        with sweep_manifest.recorded_process(config, tmp_path, [group]) as process:
            process.timings.append({"system": "pendulum", "run_s": 1.0})
    first, second = json.loads((tmp_path / "manifest.json").read_text())["processes"]
    assert (first["outcome"], second["outcome"]) == ("stopped: time budget", "finished")
    assert first["groups"][0]["iterations_from"] == 0
    assert first["groups"][0]["iterations_to"] == second["groups"][0]["iterations_from"] == 2
    assert second["timings"] == [{"system": "pendulum", "run_s": 1.0}]


@pytest.mark.slow  # two compiled sweeps: about 20 s on a shared CPU
def test_a_resumed_sweep_appends_its_process(tmp_path):
    config = SweepConfig(**TINY, chunk_iterations=1, out=str(tmp_path))
    with pytest.raises(Interrupted):
        run_sweep(config, stop=StopAfter(tmp_path / "checkpoints" / "pendulum.npz", 2))
    stopped = json.loads((tmp_path / "manifest.json").read_text())
    assert [p["outcome"] for p in stopped["processes"]] == ["stopped: SIGTERM"]
    run_sweep(config)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    first, second = manifest["processes"]
    assert first == stopped["processes"][0]
    spans = [
        (p["groups"][0]["iterations_from"], p["groups"][0]["iterations_to"])
        for p in (first, second)
    ]
    assert spans == [(0, 2), (2, 3)] and second["outcome"] == "finished"
    assert second["device"]["backend"] and second["code"]["amppi_sha256"]
    assert manifest["config"]["out"] == "." and manifest["processes_all_recorded"] is True
    assert manifest["settings"]["pendulum"]["num_samples"] is not None
    assert manifest["cell_code"][0]["cells"] == 2
    assert manifest["git_revision"].keys() == {"commit", "dirty"}  # HEAD when written, as before


def test_a_pre_collection_file_gives_its_rows_and_an_unreadable_one_none(tmp_path):
    path = tmp_path / "pendulum.pretrain.npz"
    assert sweep_manifest._pre_collection_rows(path) is None  # no file
    np.savez(path, g=np.zeros((2, 7)))
    assert sweep_manifest._pre_collection_rows(path) == 7
    path.write_bytes(b"not an archive")
    assert sweep_manifest._pre_collection_rows(path) is None
    np.savez(path, other=np.zeros(3))
    assert sweep_manifest._pre_collection_rows(path) is None  # no member g
