"""The import graph flows one way: the library never imports the study code above it.

Read with ``ast`` (nothing is imported): every ``import`` and ``from ... import`` of every
module, at module level or inside a function, so that a lazy import counts as much as a
top-level one.

- No ``amppi`` module imports ``experiments``, ``benchmarks`` or ``tests``.
- Between rooms (``amppi/<room>/`` or ``amppi/<module>.py``), imports go down
  :data:`ROOMS`' order: a room imports only itself and the rooms listed after it.
- Inside the library, the modules' import graph has no cycle. Imports of the root
  package itself (``import amppi``, for its version or its folder) and of the
  deprecated names kept for old imports (:data:`DEPRECATED`) are left out: the root
  imports everything lazily, and a shim only forwards to its new home.
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "amppi"

#: The rooms from the top down: each may import the rooms after it, never those before.
ROOMS = (
    "study",  # the sweep, its resume and executors, report, final choice, render
    "integrations",  # adapters to other tools (Optuna)
    "tuning",  # amppi.tune, tune_host, TuneResult
    "outer_loop",  # Algorithm 3: g, the scan over iterations, the run's builder
    "records",  # results.csv, manifests, provenance
    "analysis",  # statistics, Figure 3 and Table 2
    "multi_device",
    "envs",
    "control",
    "optim",
    "spaces",
    "distributions",
    "workarounds",  # XLA flags, LAPACK off the thread pool
    "compile_cache",  # compiled programs kept on disk by what builds them
    "compile",  # lowered programs compiled side by side
    "checks",  # argument checks
    "defaults",  # defaults shared by several rooms
)
#: Old names kept for old imports: each forwards to the room that replaced it.
DEPRECATED = {"loop": "outer_loop", "runtime": "workarounds"}


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts).removesuffix(".__init__")


@functools.cache
def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _imports(path: Path, name: str | None = None) -> set[str]:
    """Every module ``path`` (the module ``name``, by default its path's) imports,
    absolute: ``from a import b`` gives ``a.b`` where ``a.b`` is a module of ours, else
    ``a``."""
    tree = ast.parse(path.read_text())
    found: set[str] = set()
    name = _module_name(path) if name is None else name
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - node.level + 1]
                base = ".".join([*anchor, *([base] if base else [])])
            for alias in node.names:
                child = f"{base}.{alias.name}"
                found.add(child if child in _modules() else base)
    return found


def _room(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def _rank(room: str) -> int:
    return ROOMS.index(DEPRECATED.get(room, room))


def test_every_module_is_in_a_room():
    rooms = {_room(m) for m in _modules()} - {""}
    unknown = rooms - set(ROOMS) - set(DEPRECATED)
    assert not unknown, f"rooms missing from ROOMS (place them in the order): {sorted(unknown)}"


def test_the_library_never_imports_the_study_code_above_it():
    upward = [
        f"{module} imports {name}"
        for module, path in _modules().items()
        for name in sorted(_imports(path))
        if name.split(".")[0] in ("experiments", "benchmarks", "tests")
    ]
    assert not upward, "\n".join(upward)


def test_rooms_import_only_the_rooms_below_them():
    upward = []
    for module, path in _modules().items():
        room = _room(module)
        if not room:  # amppi/__init__.py: the top, its names imported on first use
            continue
        for name in sorted(_imports(path)):
            if not name.startswith("amppi."):
                continue
            target = _room(name)
            if target != room and _rank(target) < _rank(room):
                upward.append(f"{module} ({room}) imports {name} ({target}), a room above it")
    assert not upward, "\n".join(upward)


def test_no_import_cycle_in_the_library():
    def deprecated(module: str) -> bool:
        return _room(module) in DEPRECATED

    graph = {
        module: {
            name
            for name in _imports(path)
            if name in _modules() and name != "amppi" and not deprecated(name)
        }
        for module, path in _modules().items()
        if module != "amppi" and not deprecated(module)
    }
    # a package's __init__ importing its own modules, and they their package's, is
    # one module's names split over files, not a cycle of two modules
    graph = {m: {n for n in edges if not m.startswith(n + ".")} for m, edges in graph.items()}
    cycle = _find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def _find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as a path that ends where it starts, or ``None``."""
    state: dict[str, int] = {}  # 1: on the stack, 2: done
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return [*stack[stack.index(nxt) :], nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_the_checks_catch_an_upward_import(tmp_path):
    """The walker sees a lazy import inside a function, and the cycle finder a cycle."""
    module = tmp_path / "m.py"
    module.write_text("import numpy\n\n\ndef f():\n    from experiments import plots\n")
    assert _imports(module, "amppi.m") == {"numpy", "experiments"}
    assert _find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _find_cycle({"a": {"b"}, "b": set()}) is None
