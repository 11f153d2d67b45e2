"""Compiled programs kept on disk, so that a rerun neither traces, lowers nor compiles them.

JAX's persistent compilation cache is keyed by the lowered program's hash, so a rerun
still traces and lowers every program before the cache is read (about 2-3 s for the
sweep's ``init`` and ``advance`` on 2 CPU cores). This store keys each compiled
executable by what builds it instead: the caller's description of the program (the
amppi code's fingerprint and the run's settings), its name, its arguments' shapes,
dtypes and shardings, and :func:`environment` (JAX's and the traced libraries'
versions, the backend and its devices, ``XLA_FLAGS`` and JAX's configuration). A rerun
that finds every program it needs calls the stored executables; any miss, mismatch or
unreadable entry returns ``None`` and the caller traces and compiles as before.

The entries are the executables XLA compiled, serialised as
:mod:`jax.experimental.serialize_executable` does, so a stored program computes exactly
what the compiled one did. An executable that JAX's persistent cache served is stored
with that cache entry's bytes: re-serialised, such an executable is not whole on the CPU
(jaxlib 0.10.2: the copy fails at dispatch, "Function ... not found"). Where those bytes
cannot be had (JAX's private cache interface changed), it is not stored. Programs holding
a host callback or an effect (whose executables point into the process that made them)
never are. The entries live in ``amppi-executables/`` of JAX's persistent cache folder
(:func:`folder`: on for the sweep's command line, opt-in elsewhere, since the key cannot see
code changed while a process runs); like that cache's entries they are
loaded without checks, so the folder must be the user's own.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.metadata
import io
import json
import logging
import os
import pickle
import threading
from collections.abc import Callable, Hashable, Mapping, Sequence
from pathlib import Path
from typing import Any

import jax
from jax.experimental import serialize_executable

from amppi.compile import compile_side_by_side

__all__ = [
    "compile_and_store",
    "environment",
    "folder",
    "folder_in",
    "load",
    "load_or_compile",
    "program_key",
    "store",
]

#: The libraries whose code a program traces, or whose files it is built from (the MJX
#: systems' models are gymnasium's and gymnasium-robotics' XML): their versions are part
#: of every key.
LIBRARIES = (
    "jax",
    "jaxlib",
    "numpy",
    "ml_dtypes",
    "flax",
    "optax",
    "chex",
    "numpyro",
    "distrax",
    "mujoco",
    "mujoco-mjx",
    "warp-lang",
    "gymnasium",
    "gymnasium-robotics",
)
#: JAX settings that cannot change a compiled program (caching, logging, dumps).
_NOT_IN_PROGRAM = ("cache", "log", "explain", "dump", "pprint", "traceback")
_FORMAT = 1  # the entries' layout: bump when it changes
_ENTRY = "amppi-executables"


#: The environment variable that turns the store on (``1``) or off (anything else).
SWITCH = "AMPPI_COMPILE_STORE"


def folder() -> Path | None:
    """Where the executables are kept: ``amppi-executables/`` in JAX's persistent
    compilation cache folder (``jax_compilation_cache_dir``); ``None`` (nothing read or
    stored) unless :data:`SWITCH` is ``1``, or while that cache is disabled or has no folder.

    The key covers amppi's source files, not what a process changes in amppi while it runs
    (a test's or a notebook's monkeypatch of a task or a function): a stored program made
    before such a change would be loaded after it. So the store is on where nothing can have
    changed the code: the sweep's command line (``amppi-sweep``, ``python -m
    experiments.sweep``) turns it on for its fresh process unless :data:`SWITCH` is set; in
    one's own Python, ``AMPPI_COMPILE_STORE=1`` turns it on."""
    directory = jax.config.jax_compilation_cache_dir
    if os.environ.get(SWITCH) != "1" or not directory:
        return None
    if not jax.config.jax_enable_compilation_cache:
        return None
    return Path(directory) / _ENTRY


def folder_in(directory: str | os.PathLike) -> Path:
    """The store's folder in a persistent-cache folder ``directory``, as :func:`folder`
    names it in JAX's: ``directory/amppi-executables``."""
    return Path(directory) / _ENTRY


@functools.cache  # installed versions do not change while a process runs
def _version(name: str) -> str | None:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def environment() -> dict:
    """Everything outside the caller's description that shapes a compiled program: the
    versions of :data:`LIBRARIES`, the backend (platform and version), the devices,
    ``XLA_FLAGS`` and every JAX setting but caching's and logging's."""
    backend = jax.devices()[0].client
    return {
        "format": _FORMAT,
        "libraries": {name: _version(name) for name in LIBRARIES},
        "backend": [backend.platform, backend.platform_version],
        "devices": [[d.id, d.device_kind] for d in jax.devices()],
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "jax_config": {
            name: repr(value)
            for name, value in sorted(jax.config.values.items())
            if not any(word in name for word in _NOT_IN_PROGRAM)
        },
    }


def _signature(args: Any) -> list:
    """The tree, shapes, dtypes, weak types and shardings of ``args`` (arrays or
    ``jax.ShapeDtypeStruct``)."""
    leaves, tree = jax.tree.flatten(args)
    return [
        str(tree),
        [
            [
                list(leaf.shape),
                str(leaf.dtype),
                bool(getattr(leaf, "weak_type", False)),
                repr(getattr(leaf, "sharding", None)),
            ]
            for leaf in leaves
        ],
    ]


def program_key(name: str, description: Any, args: Any = ()) -> str:
    """The SHA-256 key of the program ``name`` built as ``description`` says (JSON
    types: the code's fingerprint, the settings, static arguments) and called on
    arguments shaped as ``args``, in this :func:`environment`."""
    record = [name, description, _signature(args), environment()]
    return hashlib.sha256(json.dumps(record, sort_keys=True, default=repr).encode()).hexdigest()


def load(where: Path | None, key: str):
    """The ``jax.stages.Compiled`` stored under ``key`` in ``where``; ``None`` where there is
    none, or it is unreadable or another key's (such an entry is deleted)."""
    if where is None:
        return None
    path = where / f"{key}.pkl"
    try:
        data = path.read_bytes()
    except OSError:
        return None
    try:
        stored_format, stored_key, payload, in_tree, out_tree = pickle.loads(data)
        if (stored_format, stored_key) != (_FORMAT, key):
            raise ValueError("another key's entry")
        return serialize_executable.deserialize_and_load(payload, in_tree, out_tree)
    except Exception:  # noqa: BLE001  (any unreadable entry is a miss)
        with contextlib.suppress(OSError):
            path.unlink()
        return None


def _without_effects(lowered) -> bool:
    """Whether the ``jax.stages.Lowered`` program holds no host callback and no effect
    (read from its compile arguments; unknown counts as holding one)."""
    try:
        arguments = lowered._lowering.compile_args
        names = ("host_callbacks", "ordered_effects", "unordered_effects")
        return all(len(arguments[name]) == 0 for name in names)
    except (AttributeError, KeyError, TypeError):
        return False


class _Pickler(serialize_executable._JaxPjrtPickler):
    """``serialize_executable``'s pickler, the executable given as ``executable`` bytes
    where they are known (JAX's cache entry) instead of serialised again."""

    def __init__(self, file, executable: bytes | None):
        super().__init__(file)
        self.executable = executable

    def persistent_id(self, obj):
        found = super().persistent_id(obj)
        if found is not None and found[0] == "exec" and self.executable is not None:
            return ("exec", self.executable)
        return found


def _serialise(compiled, executable: bytes | None) -> tuple:
    """``serialize_executable.serialize(compiled)``, the executable's bytes ``executable``
    where given."""
    unloaded = compiled._executable._unloaded_executable
    if unloaded is None or compiled._params.const_args:
        raise ValueError("this executable cannot be serialised")
    args_info, in_tree = jax.tree.flatten(compiled.args_info)
    with io.BytesIO() as file:
        _Pickler(file, executable).dump((unloaded, args_info, compiled._no_kwargs))
        return file.getvalue(), in_tree, compiled.out_tree


def _cached_bytes(cache_key: str) -> bytes:
    """The serialised executable of JAX's persistent-cache entry ``cache_key``."""
    from jax._src import compilation_cache

    cache = compilation_cache._get_cache(jax.devices()[0].client)
    entry = cache.get(cache_key)
    if entry is None:
        raise KeyError(cache_key)
    serialised, _ = compilation_cache.extract_executable_and_time(
        compilation_cache.decompress_executable(entry)
    )
    return serialised


def store(where: Path | None, key: str, compiled, cache_key: str | None = None) -> bool:
    """Write the ``jax.stages.Compiled`` under ``key`` in ``where`` (atomically: a reader
    sees the whole entry or none); ``cache_key``: JAX's persistent cache served it from
    that entry, whose bytes are stored. ``False`` where it cannot be serialised or
    written."""
    if where is None:
        return False
    temporary = where / f".{key}.{os.getpid()}.{threading.get_ident()}.tmp"
    try:
        executable = None if cache_key is None else _cached_bytes(cache_key)
        payload, in_tree, out_tree = _serialise(compiled, executable)
        data = pickle.dumps((_FORMAT, key, payload, in_tree, out_tree))
        where.mkdir(parents=True, exist_ok=True)
        temporary.write_bytes(data)
        os.replace(temporary, where / f"{key}.pkl")
        return True
    except Exception:  # noqa: BLE001  (a program that cannot be kept is compiled next time)
        with contextlib.suppress(OSError):
            temporary.unlink(missing_ok=True)
        return False


_served = threading.local()  # what served this thread's compile: .hit, .cache_key
_HIT = "Persistent compilation cache hit for "


def _on_event(event: str, **_: Any) -> None:
    if event == "/jax/compilation_cache/cache_hits":
        _served.hit = True


class _CacheKeys(logging.Filter):
    """Keeps the persistent-cache key of a hit from JAX's compiler log, in the compiling
    thread, and lets through only the records the logger would have passed without it
    (at or above ``level``): the DEBUG record it reads reaches no handler."""

    def __init__(self, level: int):
        super().__init__()
        self.level = level

    def filter(self, record: logging.LogRecord) -> bool:
        if str(record.msg).startswith(_HIT) and len(record.args or ()) == 2:
            _served.cache_key = record.args[1]
        return record.levelno >= self.level


jax.monitoring.register_event_listener(_on_event)
_COMPILER_LOG = logging.getLogger("jax._src.compiler")


@contextlib.contextmanager
def _hit_keys_logged():
    """While inside, JAX's compiler logs its persistent-cache hits (at DEBUG) to
    :class:`_CacheKeys`, which reads their keys and drops every record the logger would
    not have passed before, so no handler sees more than it did."""
    level, effective = _COMPILER_LOG.level, _COMPILER_LOG.getEffectiveLevel()
    keys = _CacheKeys(effective)
    _COMPILER_LOG.addFilter(keys)
    _COMPILER_LOG.setLevel(logging.DEBUG)
    try:
        yield
    finally:
        _COMPILER_LOG.setLevel(level)
        _COMPILER_LOG.removeFilter(keys)


class _Tracked:
    """A ``Lowered`` whose ``compile()`` also says which persistent-cache entry served it
    (``None``: XLA compiled it here; ``""``: the cache, its entry unknown)."""

    def __init__(self, lowered):
        self.lowered = lowered

    def compile(self) -> tuple[Any, str | None]:
        _served.hit, _served.cache_key = False, None
        compiled = self.lowered.compile()
        return compiled, (_served.cache_key or "") if _served.hit else None


def compile_and_store(
    lowered: Mapping[Hashable, Any], keys: Mapping[Hashable, str], where: Path | None
) -> dict[Hashable, Any]:
    """``{name: program.compile()}`` side by side
    (:func:`amppi.compile.compile_side_by_side`), each program that holds no host
    callback or effect stored under ``keys[name]`` in ``where``."""
    with _hit_keys_logged() if where is not None else contextlib.nullcontext():
        results = compile_side_by_side({name: _Tracked(p) for name, p in lowered.items()})
    for name, (compiled, cache_key) in results.items():
        if cache_key != "" and _without_effects(lowered[name]):
            store(where, keys[name], compiled, cache_key)
    return {name: compiled for name, (compiled, _) in results.items()}


def load_or_compile(
    lower: Callable[[], Mapping[Hashable, Any]],
    name: str,
    description: Any,
    programs: Sequence[Hashable],
    args: Any = (),
    where: Path | None = None,
) -> dict[Hashable, Any]:
    """``{program: compiled}`` for ``programs``, read from :func:`folder` where every one
    of them is stored there; else ``lower()`` (``{program: Lowered}``) compiled side by
    side and stored (:func:`compile_and_store`).

    Args:
        lower: traces and lowers every program, called only on a miss.
        name, description: what builds them (:func:`program_key`); ``description``
            ``None``: nothing is read or stored.
        programs: the programs' names.
        args: the arguments (or their shapes) of the first program's call, in each key.
        where: the store's folder instead of :func:`folder` (:func:`folder_in`).
    """
    if where is None:
        where = None if description is None else folder()
    elif description is None:
        where = None
    keys = {p: program_key(name, [description, p], args) for p in programs}
    loaded = {p: load(where, key) for p, key in keys.items()}
    if all(program is not None for program in loaded.values()):
        return loaded
    return compile_and_store(lower(), keys, where)
