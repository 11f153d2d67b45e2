"""``--fast-compile``: LLVM's level 1 reaches XLA before JAX starts, the run's settings
record the mode, and a resume under the other mode is refused (no timing here: the
figures are ``benchmarks/fast_compile.py``'s)."""

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from amppi.records import provenance
from amppi.records import rows as result_rows
from amppi.study import cell_groups, checkpoint, resume
from amppi.study import manifest as sweep_manifest
from amppi.study.sweep import SweepConfig, parse_args
from amppi.workarounds import xla_flags
from tests.experiments.test_sweep import TINY

ROOT = Path(__file__).resolve().parents[2]
DEFAULT = SweepConfig(**TINY)
FAST = dataclasses.replace(DEFAULT, fast_compile=True)


@pytest.fixture
def cpu_process(monkeypatch):
    """This process as a CPU one whose JAX has not started, amppi's flags set, fast
    compile off; every variable it changes restored after the test."""
    monkeypatch.setenv(xla_flags.FAST_COMPILE, "0")
    monkeypatch.setenv(xla_flags.OPT_OUT, "1")
    monkeypatch.setattr(xla_flags, "has_cuda_plugin", lambda: False)
    monkeypatch.setattr(xla_flags, "jax_started", lambda: False)
    monkeypatch.setenv("XLA_FLAGS", xla_flags.cpu_flags())


def test_the_flag_turns_fast_compile_on_and_into_the_config(cpu_process):
    assert parse_args([]) == SweepConfig()  # off by default: XLA_FLAGS untouched
    assert xla_flags.FAST_COMPILE_FLAGS not in os.environ["XLA_FLAGS"]
    assert parse_args(["--fast-compile"]) == SweepConfig(fast_compile=True)
    assert os.environ["XLA_FLAGS"].endswith(f" {xla_flags.FAST_COMPILE_FLAGS}")
    assert os.environ[xla_flags.FAST_COMPILE] == "1"  # for the processes the sweep starts


def test_the_environment_variable_alone_is_recorded_as_the_mode(cpu_process, monkeypatch):
    monkeypatch.setenv(xla_flags.FAST_COMPILE, "1")
    assert parse_args([]).fast_compile


def test_a_gpu_build_ignores_the_flag_and_records_the_default(cpu_process, monkeypatch):
    monkeypatch.setattr(xla_flags, "has_cuda_plugin", lambda: True)
    with pytest.warns(RuntimeWarning, match="applies to CPU runs"):
        assert not parse_args(["--fast-compile"]).fast_compile


@pytest.mark.parametrize(
    ("argv", "started", "message"),
    [
        (["--fast-compile"], True, "--fast-compile: fast compile must be turned on before JAX"),
        (
            ["--fast-compile", "--executor", "ray", "--address", "local"],
            False,
            "--fast-compile applies to --executor local only",
        ),
    ],
)
def test_the_flag_where_it_cannot_apply_is_a_usage_error(
    cpu_process, monkeypatch, capsys, argv, started, message
):
    monkeypatch.setattr(xla_flags, "jax_started", lambda: started)
    with pytest.raises(SystemExit) as exit_info:
        parse_args(argv)
    assert exit_info.value.code == 2 and message in capsys.readouterr().err


def test_the_manifest_and_each_cell_record_the_mode():
    for config in (DEFAULT, FAST):
        cell = resume.cell_record(config, "pendulum", "random", 0)
        assert cell["settings"]["fast_compile"] is config.fast_compile
        assert sweep_manifest.system_settings(config, "pendulum")["fast_compile"] is (
            config.fast_compile
        )
        assert sweep_manifest.relative_config(config)["fast_compile"] is config.fast_compile


def _write_cell(out: Path, config: SweepConfig, drop_mode: bool = False) -> None:
    made = resume.cell_record(config, "pendulum", "random", 0)
    if drop_mode:  # a cell made before the field existed
        del made["settings"]["fast_compile"]
    result_rows.write_cell(result_rows.cell_path(out, "pendulum", "random", 0), [], made)


@pytest.mark.parametrize(
    ("made", "now", "message"),
    [
        (FAST, DEFAULT, "fast_compile: true there, false now (made with --fast-compile"),
        (DEFAULT, FAST, "fast_compile: false there, true now (made without --fast-compile"),
    ],
)
def test_a_cell_of_the_other_mode_is_refused(tmp_path, made, now, message):
    _write_cell(tmp_path, made)
    with pytest.raises(result_rows.ResultsError, match=message.replace("(", r"\(")):
        resume.check_finished_cells(now, tmp_path)


def test_an_old_record_reads_as_the_default_mode():
    old = resume.settings(DEFAULT, "pendulum", ("random",))
    del old["fast_compile"]
    recorded = resume.recorded_settings(json.loads(json.dumps(old)), "pendulum")
    assert recorded["fast_compile"] is False
    assert provenance.differences(recorded, resume.settings(DEFAULT, "pendulum", ("random",))) == []
    found = provenance.differences(recorded, resume.settings(FAST, "pendulum", ("random",)))
    assert found == ["fast_compile: false there, true now"]


@pytest.mark.parametrize("drop_mode", [False, True])
def test_a_checkpoint_resumes_in_its_own_mode_only(tmp_path, monkeypatch, drop_mode):
    group = cell_groups.Group("pendulum", ("random",), (0, 1), (("random", 0), ("random", 1)))
    made = resume.settings(DEFAULT, "pendulum", group.methods)
    if drop_mode:  # a checkpoint written before the field existed
        del made["fast_compile"]
    stored = {
        "methods": list(group.methods),
        "seeds": list(group.seeds),
        "settings": json.loads(json.dumps(made)),
        "code": {"amppi_sha256": provenance.code_fingerprint(), "git": None},
        "iteration": 1,
        "iterations": DEFAULT.iterations,
    }
    path = resume.checkpoint_path(tmp_path, group)
    path.parent.mkdir(parents=True)
    path.touch()
    monkeypatch.setattr(checkpoint, "read_manifest", lambda _: stored)
    assert resume.resume_from(DEFAULT, group, tmp_path) is stored
    with pytest.raises(checkpoint.CheckpointError, match="fast_compile: false there, true now"):
        resume.resume_from(FAST, group, tmp_path)


# The real command in a fresh interpreter (no XLA_FLAGS, no AMPPI_FAST_COMPILE): the
# XLA_FLAGS each JAX backend started with, printed at exit.
SPY = (
    "import atexit, json, os, runpy\n"
    "import jax._src.xla_bridge as bridge\n"
    "started, init = [], bridge._init_backend\n"
    "def spy(platform):\n"
    "    started.append(os.environ.get('XLA_FLAGS', ''))\n"
    "    return init(platform)\n"
    "bridge._init_backend = spy\n"
    "atexit.register(lambda: print(json.dumps(started)))\n"
    "runpy.run_module('experiments.sweep', run_name='__main__')\n"
)


@pytest.mark.skipif(xla_flags.has_cuda_plugin(), reason="GPU builds take no CPU flags")
def test_the_command_sets_the_flag_before_jax_starts_and_refuses_the_other_mode(tmp_path):
    # a cell made without the mode: the sweep starts JAX, then refuses before any compute
    _write_cell(tmp_path, SweepConfig(**{**TINY, "out": str(tmp_path)}))
    argv = ["--fast-compile", "--systems", "pendulum", "--methods", "random", "--seeds", "2"]
    argv += ["--iterations", "3", "--num-initial", "1", "--num-episodes", "2"]
    argv += ["--episode-length", "15", "--no-progress", "--out", str(tmp_path)]
    unset = ("XLA_FLAGS", xla_flags.FAST_COMPILE, xla_flags.OPT_OUT)
    done = subprocess.run(
        [sys.executable, "-c", SPY, *argv],
        cwd=ROOT,
        env={k: v for k, v in os.environ.items() if k not in unset},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 1, done.stderr
    assert "fast_compile: false there, true now (made without --fast-compile" in done.stderr
    started = json.loads(done.stdout.splitlines()[-1])
    assert started and all(
        flags.split()[-1] == xla_flags.FAST_COMPILE_FLAGS
        and set(xla_flags.cpu_flags().split()) <= set(flags.split())
        for flags in started
    )
