"""Build the API reference pages of ``amppi`` (the study in :mod:`amppi.study` included)
from its docstrings; ``experiments/`` holds only thin command-line entries.

Run from the repository root (pdoc comes with the ``docs`` extra)::

    .venv/bin/python docs/build.py            # -> docs/_build/api/index.html (git-ignored)
    .venv/bin/python docs/build.py --out DIR

pdoc follows a package's ``__all__``, which in ``amppi`` names the top-level API only, so
the submodules such an ``__all__`` leaves out are passed to pdoc by name. A warning pdoc
raises while reading or rendering (an unresolved name in ``__all__``, a docstring it
cannot parse, a module that fails to import) fails the build, so the pages stay in step
with the code. One kind is let through: pdoc cannot evaluate the string annotations of an
``__init__`` that ``dataclasses`` or ``NamedTuple`` generated (it looks the names up in the
generated function's namespace, not the module's) and shows them as written, which is what
the source says.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
import warnings
from pathlib import Path

import pdoc
import pdoc.render

PACKAGES = ("amppi",)
#: Old names kept for old imports, each an alias of the module that replaced it.
DEPRECATED = ("amppi.loop", "amppi.runtime", "amppi.tuning.builder")


def modules_to_name(package: str) -> list[str]:
    """The package, and each public submodule that pdoc would not reach from its parent
    because the parent's ``__all__`` leaves it out."""
    root = importlib.import_module(package)
    names = [package]
    for info in pkgutil.walk_packages(root.__path__, prefix=f"{package}."):
        parent, _, child = info.name.rpartition(".")
        if any(part.startswith("_") for part in info.name.split(".")):
            continue
        if any(info.name == d or info.name.startswith(d + ".") for d in DEPRECATED):
            continue
        exported = getattr(importlib.import_module(parent), "__all__", None)
        if exported is not None and child not in exported:
            names.append(info.name)
    return names


def is_generated_init_annotation(message: str) -> bool:
    """pdoc's warning for a string annotation of a generated ``__init__`` (see above)."""
    return message.startswith("Error parsing type annotation") and ".__init__. Import of" in message


def resolve_lazy_exports(module_name: str) -> None:
    """Bind the names of ``__all__`` that a module-level ``__getattr__`` provides, since
    pdoc looks them up in the module's ``__dict__`` only (``amppi.tune`` is one)."""
    module = importlib.import_module(module_name)
    for name in getattr(module, "__all__", ()):
        if name not in vars(module):
            setattr(module, name, getattr(module, name))


def build(out: Path) -> list[str]:
    """Render the pages into ``out``; returns pdoc's warnings (empty on success)."""
    pdoc.render.configure(docformat="google", footer_text="amppi API reference")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        modules = [name for package in PACKAGES for name in modules_to_name(package)]
        for name in modules:
            resolve_lazy_exports(name)
        pdoc.pdoc(*modules, output_directory=out)
    return [
        f"{w.filename}:{w.lineno}: {w.message}"
        for w in caught
        if Path(w.filename).is_relative_to(Path(pdoc.__file__).parent)
        and not is_generated_init_annotation(str(w.message))
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python docs/build.py", description=__doc__.split("\n")[0]
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path(__file__).parent / "_build" / "api",
        help="output folder (default: %(default)s)",
    )
    args = parser.parse_args(argv)
    problems = build(args.out)
    for line in problems:
        print(f"warning: {line}", file=sys.stderr)
    if problems:
        print(f"error: {len(problems)} pdoc warning(s); pages in {args.out}", file=sys.stderr)
        return 1
    print(f"API reference: {args.out / 'index.html'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
