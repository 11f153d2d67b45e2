"""Compiled programs kept on disk (:mod:`amppi.compile_cache`): a stored program is the
compiled one, a stale or corrupt entry is a miss, and a program with a host callback is
never stored."""

import json
import logging
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from amppi import compile_cache
from tests.experiments.test_sweep_compile import REPO, TINY, _rows


@pytest.fixture
def store_here(tmp_path, monkeypatch):
    """The store in a fresh folder of this test's, JAX's own persistent cache left on."""
    monkeypatch.setattr(compile_cache, "folder", lambda: tmp_path / "executables")
    return tmp_path / "executables"


def _program(x, key):
    return jnp.sin(x) * jax.random.normal(key, x.shape)


def _args():
    return jnp.linspace(0.0, 1.0, 7), jax.random.key(3)


def _compile(where, key_name="tiny", fn=_program):
    args = _args()
    keys = {"f": compile_cache.program_key(key_name, {"size": 7}, args)}
    compiled = compile_cache.compile_and_store({"f": jax.jit(fn).lower(*args)}, keys, where)
    return compiled["f"], keys["f"], args


def test_a_stored_program_is_the_compiled_one(store_here):
    compiled, key, args = _compile(store_here)
    loaded = compile_cache.load(store_here, key)
    assert loaded is not None
    np.testing.assert_array_equal(np.asarray(loaded(*args)), np.asarray(compiled(*args)))


def test_the_key_follows_the_description_and_the_argument_shapes():
    args = _args()
    key = compile_cache.program_key("tiny", {"size": 7}, args)
    assert key == compile_cache.program_key("tiny", {"size": 7}, args)
    assert key != compile_cache.program_key("tiny", {"size": 8}, args)
    assert key != compile_cache.program_key("tiny", {"size": 7}, (args[0][:3], args[1]))
    assert key != compile_cache.program_key("tiny", {"size": 7}, (args[0].astype(int), args[1]))


@pytest.mark.parametrize("damage", ["truncated", "garbage", "another key's"])
def test_a_corrupt_or_stale_entry_is_a_miss_and_is_removed(store_here, damage):
    _, key, _ = _compile(store_here)
    path = store_here / f"{key}.pkl"
    data = path.read_bytes()
    if damage == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "garbage":
        path.write_bytes(b"not an entry")
    else:
        other = compile_cache.program_key("other", {}, ())
        (store_here / f"{other}.pkl").write_bytes(data)
        path, key = store_here / f"{other}.pkl", other
    assert compile_cache.load(store_here, key) is None
    assert not path.exists()
    assert compile_cache.load(store_here, "absent") is None
    assert compile_cache.load(None, key) is None


def test_a_program_with_a_host_callback_is_compiled_but_never_stored(store_here):
    def with_callback(x, key):
        jax.debug.callback(lambda v: None, x)
        return _program(x, key)

    compiled, key, args = _compile(store_here, "with callback", with_callback)
    assert np.isfinite(np.asarray(compiled(*args))).all()
    assert compile_cache.load(store_here, key) is None


@pytest.fixture
def cache_dir():
    """Sets ``jax_compilation_cache_dir`` for the test, restored after it."""
    before = jax.config.jax_compilation_cache_dir
    yield lambda folder: jax.config.update("jax_compilation_cache_dir", folder)
    jax.config.update("jax_compilation_cache_dir", before)


def test_the_store_follows_jax_s_persistent_cache_folder(tmp_path, cache_dir, monkeypatch):
    monkeypatch.setenv(compile_cache.SWITCH, "1")
    cache_dir(str(tmp_path))
    assert compile_cache.folder() == tmp_path / "amppi-executables"
    cache_dir(None)
    assert compile_cache.folder() is None


def test_the_store_is_on_only_where_its_switch_is_1(tmp_path, cache_dir, monkeypatch):
    cache_dir(str(tmp_path))
    for value in ("0", "", "yes"):
        monkeypatch.setenv(compile_cache.SWITCH, value)
        assert compile_cache.folder() is None
    monkeypatch.delenv(compile_cache.SWITCH)
    assert compile_cache.folder() is None  # one's own Python: off unless asked


def test_the_sweep_s_command_line_turns_the_store_on_unless_told_otherwise(monkeypatch):
    from amppi.study import entry, sweep

    seen = []
    monkeypatch.setattr(
        sweep, "main", lambda argv: seen.append(os.environ.get("AMPPI_COMPILE_STORE"))
    )
    monkeypatch.delenv("AMPPI_COMPILE_STORE")
    entry.main(["--no-progress"])
    monkeypatch.setenv("AMPPI_COMPILE_STORE", "0")
    entry.main(["--no-progress"])
    assert seen == ["1", "0"]


def test_a_program_served_by_jax_s_persistent_cache_is_stored_whole(store_here):
    """Re-serialised, an executable read from JAX's cache fails at dispatch on the CPU:
    the store keeps the cache entry's own bytes, and the program runs."""
    before = jax.config.jax_persistent_cache_min_compile_time_secs
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    try:
        args = _args()

        def program(x, key):
            return jnp.cos(_program(x, key)) + 2.5

        reference = jax.jit(program).lower(*args).compile()(*args)  # JAX's cache has it now
        jax.clear_caches()
        lowered = jax.jit(program).lower(*args)
        with compile_cache._hit_keys_logged():
            _, cache_key = compile_cache._Tracked(lowered).compile()
        assert cache_key, "JAX's persistent cache did not serve the program"
        jax.clear_caches()
        compiled, key, _ = _compile(store_here, "served", program)
    finally:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", before)
    loaded = compile_cache.load(store_here, key)
    assert loaded is not None
    np.testing.assert_array_equal(np.asarray(loaded(*args)), np.asarray(reference))


STORED_SWEEP = textwrap.dedent(
    """
    import json, sys
    import jax
    from amppi import compile_cache
    from amppi.study.sweep import SweepConfig, run_sweep

    jax.config.update("jax_compilation_cache_dir", sys.argv[1])
    seen = {"loaded": 0, "compiled": 0}
    load, compile_and_store = compile_cache.load, compile_cache.compile_and_store

    def counted_load(where, key):
        program = load(where, key)
        seen["loaded"] += program is not None
        return program

    def counted_compile(lowered, keys, where):
        seen["compiled"] += len(lowered)
        return compile_and_store(lowered, keys, where)

    compile_cache.load, compile_cache.compile_and_store = counted_load, counted_compile
    config = json.loads(sys.argv[2])
    run_sweep(SweepConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in config.items()}))
    print(json.dumps(seen))
    """
)


def test_reading_the_cache_s_keys_shows_no_handler_a_record_it_would_not_have_seen():
    seen = []

    class Keep(logging.Handler):
        def emit(self, record):
            seen.append(record)

    root = logging.getLogger()
    handler = Keep()  # level NOTSET: it prints what loggers pass it
    root.addHandler(handler)
    log = logging.getLogger("jax._src.compiler")
    try:
        with compile_cache._hit_keys_logged():
            log.debug(compile_cache._HIT + "%s with key %s", "jit(f)", "the-key")
            log.warning("a warning still reaches the handlers")
        assert compile_cache._served.cache_key == "the-key"
        assert [r.getMessage() for r in seen] == ["a warning still reaches the handlers"]
        assert log.level == logging.NOTSET and not log.filters
    finally:
        root.removeHandler(handler)


# Two sweep processes, the first compiled cold (about 15-30 s on the loaded 2 cores)
@pytest.mark.slow
def test_a_second_sweep_process_runs_the_stored_programs_and_gives_the_same_rows(tmp_path):
    def sweep_process(out: str, cache: str = "cache") -> dict:
        config = json.dumps(dict(TINY, chunk_iterations=2, out=str(tmp_path / out)))
        done = subprocess.run(
            [sys.executable, "-c", STORED_SWEEP, str(tmp_path / cache), config],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=600,
            env=os.environ | {"JAX_PLATFORMS": "cpu", "AMPPI_COMPILE_STORE": "1"},
        )
        assert done.returncode == 0, done.stderr
        return json.loads(done.stdout.strip().splitlines()[-1])

    assert sweep_process("cold") == {"loaded": 0, "compiled": 2}  # init and advance(2)
    assert sweep_process("warm") == {"loaded": 2, "compiled": 0}  # nothing traced
    assert _rows(tmp_path / "warm") == _rows(tmp_path / "cold")
    for entry in (tmp_path / "cache" / "amppi-executables").glob("*.pkl"):
        entry.write_bytes(b"stale")
    assert sweep_process("again") == {"loaded": 0, "compiled": 2}  # served by JAX's cache
    assert sweep_process("stored again") == {"loaded": 2, "compiled": 0}
    assert _rows(tmp_path / "again") == _rows(tmp_path / "stored again") == _rows(tmp_path / "cold")
