"""Old import paths keep working, with a DeprecationWarning, as the objects of their new
homes (``amppi.loop`` -> ``amppi.outer_loop``, ``amppi.runtime`` -> ``amppi.workarounds``,
``amppi.tuning.builder`` -> ``amppi.outer_loop.builder``)."""

import importlib
import subprocess
import sys

import pytest

import amppi.outer_loop
import amppi.outer_loop.builder
import amppi.workarounds.linalg

MOVED = {
    "amppi.loop.objective": "amppi.outer_loop.objective",
    "amppi.loop.run": "amppi.outer_loop.run",
    "amppi.runtime.xla_flags": "amppi.workarounds.xla_flags",
    "amppi.runtime.linalg": "amppi.workarounds.linalg",
    "amppi.tuning.builder": "amppi.outer_loop.builder",
}


@pytest.mark.parametrize("old", sorted(MOVED))
def test_an_old_module_path_is_the_new_module(old):
    assert importlib.import_module(old) is importlib.import_module(MOVED[old])


def test_the_old_loop_package_exports_the_new_names():
    loop = importlib.import_module("amppi.loop")
    assert set(loop.__all__) == set(amppi.outer_loop.__all__)
    for name in loop.__all__:
        assert getattr(loop, name) is getattr(amppi.outer_loop, name)


def test_each_old_name_warns_when_first_imported():
    old = ["amppi.loop", *sorted(MOVED)]
    code = (
        "import importlib, warnings\n"
        "with warnings.catch_warnings(record=True) as caught:\n"
        "    warnings.simplefilter('always', DeprecationWarning)\n"
        f"    for name in {old!r}:\n"
        "        importlib.import_module(name)\n"
        "print('\\n'.join(str(w.message) for w in caught))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    for name in old:
        assert f"{name} is deprecated: import amppi." in done.stdout, name


def test_the_gp_modules_first_names_stay_importable():
    from amppi.optim import gp_bo, gp_regression
    from amppi.optim.gp import factories, regression

    for module in (gp_bo, gp_regression):
        assert all(hasattr(module, name) for name in module.__all__)
    assert gp_bo.make_gp_homo is factories.make_gp_homo
    assert gp_regression.fit_homoscedastic is regression.fit_homoscedastic
