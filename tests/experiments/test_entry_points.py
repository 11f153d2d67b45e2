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
