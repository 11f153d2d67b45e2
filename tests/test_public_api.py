"""The public API is documented: every exported name has a docstring, and the cheap examples run.

(a) reads the source with ``ast`` (nothing imported or compiled): each name in a module's
``__all__`` is a function or class with a docstring (its public methods too), a constant
with a ``#:`` comment above it or a string below it, or a re-export of a documented name.
(b) runs the ``>>>`` examples listed in ``DOCTESTS``: eager JAX on arrays of a few
entries, nothing compiled beyond single operations. Examples that compile (``amppi.tune``,
``amppi.control.mppi``, ``amppi.control.realtime``, ``amppi.outer_loop.make_run``,
``amppi.optim.minimize``) are ``Example::`` literal blocks; they and the ``>>>`` examples
of ``SLOW_DOCTESTS`` run with the slow tests (``pytest -m slow``, minutes). The default
part takes about 3 s of pytest time on the 2-core CI machine, half of it JAX's first
operations.
"""

import ast
import doctest
import functools
import importlib
import textwrap
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "amppi"
MODULES = sorted(
    ".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts).removesuffix(".__init__")
    for path in PACKAGE.rglob("*.py")
)


def _path(module: str) -> Path:
    base = PACKAGE.parent.joinpath(*module.split("."))
    return base / "__init__.py" if base.is_dir() else base.with_suffix(".py")


@functools.cache
def _tree(module: str) -> tuple[ast.Module, list[str]]:
    source = _path(module).read_text()
    return ast.parse(source), source.splitlines()


def _exported(tree: ast.Module) -> list[str] | None:
    """The literal ``__all__`` (``[*a.__all__, ...]`` entries are checked in ``a``)."""
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets
        ):
            return [e.value for e in node.value.elts if isinstance(e, ast.Constant)]
    return None


def _undocumented(module: str, name: str) -> str | None:
    """Why ``module.name`` lacks documentation, or ``None`` when it has some."""
    tree, lines = _tree(module)
    for i, node in enumerate(tree.body):
        if isinstance(node, ast.FunctionDef | ast.ClassDef) and node.name == name:
            if not ast.get_docstring(node):
                return f"{module}.{name} has no docstring"
            if isinstance(node, ast.ClassDef):
                for item in node.body:
                    public = isinstance(item, ast.FunctionDef) and not item.name.startswith("_")
                    if public and not ast.get_docstring(item):
                        return f"{module}.{name}.{item.name} has no docstring"
            return None
        targets = (
            node.targets
            if isinstance(node, ast.Assign)
            else [node.target]
            if isinstance(node, ast.AnnAssign)
            else []
        )
        if any(isinstance(t, ast.Name) and t.id == name for t in targets):
            above = lines[node.lineno - 2].strip() if node.lineno > 1 else ""
            nxt = tree.body[i + 1] if i + 1 < len(tree.body) else None
            below = isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)
            return None if above.startswith("#:") or below else f"{module}.{name}: no #: comment"
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("amppi"):
            if any(alias.name == name and alias.asname in (None, name) for alias in node.names):
                return _undocumented(node.module, name)
    for node in tree.body:  # a lazy name, imported inside the module's ``__getattr__``
        if isinstance(node, ast.FunctionDef) and node.name == "__getattr__":
            for inner in ast.walk(node):
                if isinstance(inner, ast.ImportFrom) and any(a.name == name for a in inner.names):
                    return _undocumented(inner.module, name)
    for node in tree.body:  # star imports last: a name defined here wins
        if isinstance(node, ast.ImportFrom) and any(a.name == "*" for a in node.names):
            if name in (_exported(_tree(node.module)[0]) or []):
                return _undocumented(node.module, name)
    return f"{module}.{name} is exported but not defined in its source"


@pytest.mark.parametrize("module", MODULES)
def test_every_exported_name_is_documented(module):
    tree, _ = _tree(module)
    assert ast.get_docstring(tree), f"{module} has no module docstring"
    missing = [why for name in _exported(tree) or [] if (why := _undocumented(module, name))]
    assert not missing, "\n".join(missing)


# The cheap ``>>>`` examples (eager JAX on a few numbers, well under a second each).
DOCTESTS = [
    ("amppi.spaces", "Box"),
    ("amppi.distributions", "GammaParams"),
    ("amppi.control.mppi", "MPPIConfig"),
    ("amppi.control.mppi", "MPPIParams"),
    ("amppi.envs", "make"),
    ("amppi.envs.base", "Env"),
    ("amppi.envs.base", "Task"),
    ("amppi.tuning.user_task", "as_task"),
]
# ``>>>`` examples that compile small programs (about a second each on 2 cores).
SLOW_DOCTESTS = [
    ("amppi.optim.base", "Optimiser"),
    ("amppi.optim.registry", "make"),
    ("amppi.optim.batch", "ask_batch"),
]


def _run_doctest(module: str, name: str) -> None:
    namespace = vars(importlib.import_module(module))
    docstring = namespace[name].__doc__
    assert ">>>" in docstring
    test = doctest.DocTestParser().get_doctest(docstring, dict(namespace), name, module, 0)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    runner.run(test, out=print)
    assert runner.failures == 0, f"{module}.{name}: {runner.failures} example(s) failed"


@pytest.mark.parametrize(("module", "name"), DOCTESTS, ids=[".".join(d) for d in DOCTESTS])
def test_example_runs(module, name):
    _run_doctest(module, name)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("module", "name"), SLOW_DOCTESTS, ids=[".".join(d) for d in SLOW_DOCTESTS]
)
def test_compiling_doctest_runs(module, name):
    _run_doctest(module, name)


def _docstrings(module: str):
    """``(qualified name, docstring)`` of every function and class of ``module``."""
    tree, _ = _tree(module)
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.ClassDef) and ast.get_docstring(node):
            yield f"{module}.{node.name}", ast.get_docstring(node)


def _blocks(docstring: str) -> list[str]:
    """The literal blocks after a line ``Example...::`` (they compile, so not doctests)."""
    lines, blocks = docstring.splitlines(), []
    for i, line in enumerate(lines):
        if line.lstrip().startswith("Example") and line.rstrip().endswith("::"):
            indent, body = len(line) - len(line.lstrip()), []
            for later in lines[i + 1 :]:
                if later.strip() and len(later) - len(later.lstrip()) <= indent:
                    break
                body.append(later)
            blocks.append(textwrap.dedent("\n".join(body)))
    return blocks


BLOCKS = {name: block for m in MODULES for name, doc in _docstrings(m) for block in _blocks(doc)}


def test_every_example_is_listed():
    """A ``>>>`` example outside the lists would never run: every one is listed."""
    listed = {f"{m}.{n}" for m, n in DOCTESTS + SLOW_DOCTESTS}
    for module in MODULES:
        for name, doc in _docstrings(module):
            assert name in listed or ">>>" not in doc, f"{name}: unlisted >>> example"
    assert "amppi.tuning.compiled.tune" in BLOCKS and "amppi.control.mppi.mppi" in BLOCKS


@functools.cache
def _tuned() -> dict:
    """The namespace after :func:`amppi.tune`'s example: other examples use its ``result``."""
    namespace = {"__name__": "example"}
    exec(BLOCKS["amppi.tuning.compiled.tune"], namespace)
    return namespace


@pytest.mark.slow  # compiles controllers and tuning runs: minutes on 2 cores
@pytest.mark.parametrize("name", sorted(BLOCKS))
def test_compiling_example_runs(name):
    block = BLOCKS[name]
    uses_result = "result" in block and "result =" not in block
    namespace = dict(_tuned()) if uses_result else {"__name__": "example"}
    exec(
        "import jax, jax.numpy as jnp, numpy as np\nimport amppi\n" + block,
        namespace,
    )
