"""Which of :func:`amppi.tune`'s compiled programs :mod:`amppi.compile_cache` may keep, and
the description they are kept by (:func:`description`).

A stored program is loaded without tracing, so its key must cover every piece of code
the program traces. amppi's own code is covered by
:func:`amppi.records.provenance.code_fingerprint` (the package's source files) and the
traced libraries by :func:`amppi.compile_cache.environment` (their versions); a user's
code is covered by nothing. So a run is kept only where all it traces is amppi's and the
libraries': a built-in system given by name (``tune("pendulum", ...)``, no ``env=``
among the overrides), registry methods only, and every static setting with an exact JSON
form. A user's ``Env`` or ``Task`` object, a ``(name, factory)`` method, or an option
whose value is code (a callable) or has no exact JSON form makes :func:`description`
``None``: such a run's programs are compiled in every process and never stored or loaded
(JAX's persistent cache, keyed by the lowered program itself, may still serve their XLA
compile where it is configured).

Nor does the key see amppi code that a process patches or reloads while it runs, so the
store is off unless switched on (``AMPPI_COMPILE_STORE=1``, :func:`folder`), as for every
caller of :mod:`amppi.compile_cache` but the sweep's command line.
"""

from __future__ import annotations

import dataclasses
import numbers
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jax

from amppi import compile_cache
from amppi.optim import registry
from amppi.records import provenance
from amppi.workarounds import xla_flags

__all__ = ["description", "exact_json", "folder"]


def folder() -> Path | None:
    """Where :func:`~amppi.tuning.tune` keeps its programs, where the store is on
    (:data:`amppi.compile_cache.SWITCH`: ``AMPPI_COMPILE_STORE=1``; off by default, since
    no key sees amppi code that a process patches or reloads while it runs):
    :func:`amppi.compile_cache.folder` (in JAX's persistent cache folder) where that cache
    has a folder; else amppi's cache folder, the sweep's
    (:func:`amppi.workarounds.xla_flags.compilation_cache_dir`: ``$JAX_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/amppi/jax`` or ``~/.cache/amppi/jax``), so that a script need not
    configure JAX's cache. ``None`` (nothing read or stored): the store is off, or JAX's
    cache is switched off (``jax_enable_compilation_cache``)."""
    found = compile_cache.folder()
    if found is not None or os.environ.get(compile_cache.SWITCH) != "1":
        return found
    if not jax.config.jax_enable_compilation_cache:
        return None
    return compile_cache.folder_in(xla_flags.compilation_cache_dir())


class _NoExactForm(TypeError):
    """A value with no exact JSON form (code, an unknown object)."""


def exact_json(value: Any) -> Any:
    """``value`` in JSON types, exactly: ``None``, bools, ints, floats (their ``repr``
    round-trips), strings, and tuples, lists, mappings with string keys and amppi's own
    dataclasses of those (a dataclass as its class's qualified name and its fields).

    Raises:
        TypeError: for anything else (a callable, a user's object, a key that is not a
            string), whose JSON form (a name, a ``repr``) would not tell apart two values
            that trace differently.
    """
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    if isinstance(value, list | tuple) and not hasattr(value, "_fields"):
        return [exact_json(v) for v in value]
    if isinstance(value, Mapping):
        if not all(isinstance(k, str) for k in value):
            raise _NoExactForm(f"a mapping with a key that is not a string: {value!r}")
        return {k: exact_json(v) for k, v in value.items()}
    kind = type(value)
    if dataclasses.is_dataclass(value) and kind.__module__.split(".")[0] == "amppi":
        fields = {f.name: exact_json(getattr(value, f.name)) for f in dataclasses.fields(value)}
        return {"class": f"{kind.__module__}.{kind.__qualname__}", "fields": fields}
    raise _NoExactForm(f"no exact JSON form for {kind.__name__} {value!r}")


def description(system: Any, task_fields: Mapping[str, Any], spec: Any) -> dict | None:
    """What builds the programs of a :func:`~amppi.tuning.tune` run, in JSON types, or
    ``None`` where they must not be kept (see the module's docstring).

    Args:
        system: ``tune``'s ``system``: kept only where it is a name.
        task_fields: ``tune``'s Task overrides (``solver=`` among them).
        spec: the run's :class:`~amppi.tuning.compiled._RunSpec` (the task's static part,
            the plan, the evaluation sizes): everything static its programs close over.

    Returns:
        ``{"code", "runner", "solver", "task", "evaluation", "plan"}``: the amppi code's
        fingerprint and every static field of ``spec`` but the env's functions (the
        system's name and solver stand for them); the seeds' count and the chunk lengths
        are in the programs' argument shapes and names.
    """
    if spec.per_iteration or not isinstance(system, str) or "env" in task_fields:
        return None
    plan = spec.plan
    for method in plan.methods:
        if method.name not in registry.NAMES or method.factory is not registry.get(method.name):
            return None
    task = {f.name: getattr(spec.task, f.name) for f in dataclasses.fields(spec.task)}
    del task["env"]
    try:
        return {
            "code": provenance.code_fingerprint(),
            "runner": "tune",
            "solver": exact_json(task_fields.get("solver")),
            "task": exact_json(task),
            "evaluation": exact_json(dataclasses.asdict(spec.config)),
            "plan": {
                "iterations": plan.iterations,
                "num_initial": plan.num_initial,
                "initial_design": plan.initial_design,
                "batch": plan.batch,
                "methods": [
                    [m.name, m.stream, exact_json([list(pair) for pair in m.options])]
                    for m in plan.methods
                ],
            },
        }
    except _NoExactForm:
        return None
