"""The study's commands: ``python -m experiments.*`` from a checkout, console scripts installed.

The wheel installs ``amppi`` only (no top-level ``experiments`` package to collide with a
user's own); every console script names a function of :mod:`amppi.study`, and each
``experiments`` entry module is, imported, the library module it runs.
"""

import importlib
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from amppi.study import programs

ROOT = Path(__file__).resolve().parents[2]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_the_wheel_installs_amppi_alone():
    assert PYPROJECT["tool"]["setuptools"]["packages"]["find"]["include"] == ["amppi*"]


@pytest.mark.parametrize("script", sorted(PYPROJECT["project"]["scripts"]))
def test_every_console_script_names_a_function_of_the_library(script):
    module, _, function = PYPROJECT["project"]["scripts"][script].partition(":")
    assert module.startswith("amppi.study.")
    assert callable(getattr(importlib.import_module(module), function))


@pytest.mark.parametrize("name", ["sweep", "report", "final_choice", "render"])
def test_an_entry_module_is_the_library_module_it_runs(name):
    assert importlib.import_module(f"experiments.{name}") is importlib.import_module(
        f"amppi.study.{name}"
    )


def test_a_command_names_itself_as_it_was_typed(monkeypatch):
    monkeypatch.setattr(sys, "argv", ["/venv/bin/amppi-final-choice"])
    assert programs.program("final_choice") == "amppi-final-choice"
    monkeypatch.setattr(sys, "argv", ["/repo/experiments/final_choice.py"])
    assert programs.program("final_choice") == "python -m experiments.final_choice"


def test_python_m_experiments_sweep_runs_from_a_checkout():
    done = subprocess.run(
        [sys.executable, "-m", "experiments.sweep", "--help"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("usage: python -m experiments.sweep ")


def _run_without_jax(code: str, *argv: str) -> subprocess.CompletedProcess:
    """Run ``code`` with ``argv`` in a fresh interpreter in the checkout; on exit it
    prints whether JAX was imported (stdout's last line: True or False)."""
    wrapped = f"import atexit, sys\natexit.register(lambda: print('jax' in sys.modules))\n{code}"
    return subprocess.run(
        [sys.executable, "-c", wrapped, *argv],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.parametrize(
    ("argv", "code", "message"),
    [
        (["--help"], 0, "usage: python -m experiments.sweep "),
        (["--bogus"], 2, "unrecognized arguments: --bogus"),
        (["--seeds", "two"], 2, "argument --seeds: invalid int value: 'two'"),
        (["--executor", "dask"], 2, "invalid choice: 'dask'"),
        (["--set", "bore-mlp"], 2, "expected METHOD.KEY=VALUE"),
    ],
)
def test_the_sweep_answers_help_and_bad_arguments_before_importing_jax(argv, code, message):
    run_as_main = "import runpy; runpy.run_module('experiments.sweep', run_name='__main__')"
    done = _run_without_jax(run_as_main, *argv)
    assert done.returncode == code, done.stderr
    assert message in done.stdout + done.stderr
    assert done.stdout.splitlines()[-1] == "False"


def test_importing_amppi_and_the_sweep_s_command_line_imports_no_jax():
    done = _run_without_jax("import amppi, amppi.study.arguments\nassert 'tune' in dir(amppi)")
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1] == "False"


def test_amppi_s_public_names_import_on_first_use():
    import amppi
    from amppi import tuning

    assert amppi.tune is tuning.tune and amppi.tune_host is tuning.tune_host
    assert set(amppi.__all__) <= set(dir(amppi))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        amppi.nope  # noqa: B018


def test_the_sweep_s_command_line_restates_the_library_s_names_and_defaults():
    import dataclasses

    from amppi import envs, outer_loop
    from amppi.optim import registry
    from amppi.study import arguments, config, executors

    assert arguments.SYSTEMS == envs.NAMES
    assert arguments.METHODS == registry.NAMES
    assert arguments.EXECUTORS == executors.NAMES
    assert arguments.INITIAL_DESIGNS == outer_loop.INITIAL_DESIGNS
    assert arguments._EXIT_TIME_BUDGET == config.EXIT_TIME_BUDGET
    assert arguments.DEFAULTS["methods"] == config.DEFAULT_METHODS
    assert arguments.DEFAULTS == {
        f.name: f.default if f.default is not dataclasses.MISSING else f.default_factory()
        for f in dataclasses.fields(config.SweepConfig)
    }
    for text in ("0.02", "None", "(32, 32)", "elu", "[1", "2e-3"):
        assert arguments.parse_option(f"m.k={text}")[2] == registry.option_value(text)
