"""The sweep's chunk program holds no host callback, so JAX's persistent cache keeps it
(issue 40): chunks of one length, progress, the watchdog and ``elapsed_s`` fed from
Python after each chunk, and the same rows as the per-iteration callback gave."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from amppi import multi_device
from amppi.records import rows as result_rows
from amppi.study import cell_groups, sweep, watchdog
from amppi.study.sweep import SweepConfig, run_sweep

REPO = Path(__file__).resolve().parents[2]
TINY = dict(
    systems=("pendulum",),
    methods=("random",),
    seeds=2,
    iterations=5,
    num_initial=1,
    num_episodes=1,
    episode_length=5,
    num_samples=4,
    horizon=3,
    progress=False,
)


@pytest.mark.parametrize(
    ("remaining", "chunk", "sizes"),
    [
        (5, 1, [1] * 5),
        (5, 5, [5]),
        (10, 5, [5, 5]),
        (45, 5, [5] * 9),
        (12, 5, [4, 4, 4]),
        (47, 5, [1] * 47),
        (3, 10, [3]),
        (0, 5, []),
    ],
)
def test_chunks_are_of_one_length_at_most_the_chunk_and_cover_what_is_left(remaining, chunk, sizes):
    assert cell_groups.chunk_sizes(remaining, chunk) == sizes


def test_the_default_sweep_moves_its_progress_every_iteration():
    assert SweepConfig().chunk_iterations == 1


def _chunk_text(config: SweepConfig, on_iteration=None) -> str:
    """The lowered (not compiled) chunk program of ``config``'s run, as StableHLO text."""
    plan = sweep.run_plan(config, config.methods)
    if on_iteration is None:
        chunks = sweep._chunked_run(config, "pendulum", config.methods)
    else:
        chunks = plan.chunked_run(config.task("pendulum"), config.eval_config(), on_iteration)
    keys = jnp.stack([jax.random.key(s) for s in range(config.seeds)])
    carry, _ = jax.eval_shape(jax.vmap(chunks.init), keys)
    mesh = multi_device.local_mesh()
    return sweep.chunk_program(chunks, mesh, 2).lower(carry).as_text()


def test_the_chunk_program_holds_no_host_callback():
    config = SweepConfig(**TINY)
    assert "callback" not in _chunk_text(config)
    # the check can see one: the per-iteration progress callback the sweep no longer passes
    assert "python_cpu_callback" in _chunk_text(config, on_iteration=lambda t, g: None)


class Beats:
    """Stands for the stall watchdog: counts its beats, never fires."""

    made: list["Beats"] = []

    def __init__(self, timeout_s, on_stall):
        self.beats = 0
        Beats.made.append(self)

    def start(self):
        return self

    def beat(self):
        self.beats += 1

    def stop(self):
        pass


def _rows(folder: Path) -> list[dict]:
    rows = result_rows.read_rows(folder / "results.csv")
    return [{k: v for k, v in r.items() if k != "elapsed_s"} for r in rows]


# Two tiny sweeps compiled (about 10-20 s on the loaded 2 cores)
@pytest.mark.slow
def test_rows_equal_the_per_iteration_callback_runs_and_progress_follows_chunks(
    tmp_path, monkeypatch
):
    """The sweep as it was before issue 40 (the progress callback in the scan, full
    chunks then the rest: 3 + 1) and as it is (no callback, chunks of 2) give the same
    rows but ``elapsed_s``; the watchdog beats once a chunk, a chunk's iterations share
    its finish time."""
    before = tmp_path / "before"
    with monkeypatch.context() as patched:

        def with_callback(config, system, methods, progress):
            plan = sweep.run_plan(config, methods)
            return plan.chunked_run(config.task(system), config.eval_config(), progress)

        made = []
        real_progress = sweep.Progress

        def recorded_progress(*args, **kwargs):
            made.append(real_progress(*args, **kwargs))
            return made[-1]

        def old_chunks(remaining, chunk):
            return [chunk] * (remaining // chunk) + [remaining % chunk] * bool(remaining % chunk)

        patched.setattr(sweep, "Progress", recorded_progress)
        patched.setattr(sweep, "_chunked_run", lambda c, s, m: with_callback(c, s, m, made[-1]))
        patched.setattr(sweep, "chunk_sizes", old_chunks)
        patched.setattr(sweep.compile_cache, "folder", lambda: None)  # compile the callback's
        run_sweep(SweepConfig(**TINY, chunk_iterations=3, out=str(before)))

    after = tmp_path / "after"
    monkeypatch.setattr(watchdog, "StallWatchdog", Beats)
    Beats.made.clear()
    run_sweep(SweepConfig(**TINY, chunk_iterations=2, out=str(after)), on_stall=lambda s: None)
    assert _rows(after) == _rows(before)
    assert [dog.beats for dog in Beats.made] == [2]  # iterations 1-2 and 3-4
    rows = result_rows.read_rows(after / "results.csv")
    elapsed = {int(r["iteration"]): float(r["elapsed_s"]) for r in rows if r["seed"] == 0}
    assert elapsed[1] == elapsed[2] < elapsed[3] == elapsed[4]
    assert 0 <= elapsed[0] <= elapsed[1]


CACHED_SWEEP = textwrap.dedent(
    """
    import json, logging, sys
    import jax
    from amppi.study.sweep import SweepConfig, run_sweep

    jax.config.update("jax_compilation_cache_dir", sys.argv[1])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    seen = {"hit": [], "miss": []}

    class Record(logging.Handler):
        def emit(self, record):
            message = record.getMessage()
            for kind, text in (("hit", "cache hit for '"), ("miss", "CACHE MISS for '")):
                if text in message:
                    seen[kind].append(message.split(text)[1].split("'")[0])

    compiler = logging.getLogger("jax._src.compiler")
    compiler.setLevel(logging.DEBUG)
    compiler.addHandler(Record())
    config = json.loads(sys.argv[2])
    run_sweep(SweepConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in config.items()}))
    print(json.dumps(seen))
    """
)


# Two sweep processes compiled (about 20-40 s on the loaded 2 cores)
@pytest.mark.slow
def test_a_rerun_reads_the_chunk_program_from_the_persistent_cache(tmp_path):
    cache = tmp_path / "cache"

    def sweep_process(out: str) -> dict:
        config = json.dumps(dict(TINY, chunk_iterations=2, out=str(tmp_path / out)))
        done = subprocess.run(
            [sys.executable, "-c", CACHED_SWEEP, str(cache), config],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=600,
            env=os.environ | {"JAX_PLATFORMS": "cpu", "AMPPI_COMPILE_STORE": "0"},
        )
        assert done.returncode == 0, done.stderr
        return json.loads(done.stdout.strip().splitlines()[-1])

    cold = sweep_process("cold")
    assert any("advance" in name for name in cold["miss"]), cold
    warm = sweep_process("warm")  # JAX's persistent cache serves both (the store is off)
    assert not [name for name in warm["miss"] if "advance" in name or "init" in name], warm
    assert _rows(tmp_path / "warm") == _rows(tmp_path / "cold")
    assert np.isfinite([float(r["g"]) for r in _rows(tmp_path / "warm")]).all()
