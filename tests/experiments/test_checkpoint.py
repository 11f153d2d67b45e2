"""Checkpointed sweeps: stop after every chunk and resume bit for bit; refuse what does not fit.

The sweeps here stop through ``time_budget``: every call runs at least one chunk (the
initial design counts as one), and with a budget of a nanosecond it stops before the
next one, so a 3-iteration sweep (a design of 1, then chunks of one iteration) needs
three calls whatever the machine's speed.
"""

import dataclasses

import jax
import numpy as np
import pytest

from amppi.records import rows as result_rows
from amppi.study import checkpoint
from amppi.study.sweep import SweepConfig, TimeBudgetReached, run_sweep, settings
from tests.experiments.test_sweep import TINY, without_time

STOPPING = dict(TINY, chunk_iterations=1, time_budget=1e-9)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    return without_time(run_sweep(SweepConfig(**TINY, out=str(tmp_path_factory.mktemp("whole")))))


def checkpoint_file(out):
    return out / "checkpoints" / "pendulum.npz"


def stop_after_one_chunk(out, **changes):
    with pytest.raises(TimeBudgetReached, match="stopped after iteration"):
        run_sweep(SweepConfig(**{**STOPPING, **changes}, out=str(out)))


def test_a_sweep_stopped_after_every_chunk_resumes_to_the_uninterrupted_rows(tmp_path, reference):
    config = SweepConfig(**STOPPING, out=str(tmp_path))
    stop_after_one_chunk(tmp_path)
    manifest = checkpoint.read_manifest(checkpoint_file(tmp_path))
    assert (manifest["iteration"], manifest["seeds"], manifest["methods"]) == (
        1,
        [0, 1],
        ["random"],
    )
    assert not (tmp_path / "cells").exists()
    stop_after_one_chunk(tmp_path)
    assert checkpoint.read_manifest(checkpoint_file(tmp_path))["iteration"] == 2
    rows = run_sweep(config)  # the last chunk: nothing left to stop before
    assert without_time(rows) == reference
    assert not (tmp_path / "checkpoints").exists()
    elapsed = [r["elapsed_s"] for r in rows if r["seed"] == 0]
    assert elapsed == sorted(elapsed)  # run time adds up over the three calls


def test_a_checkpoint_under_other_settings_or_methods_is_refused_naming_the_difference(tmp_path):
    stop_after_one_chunk(tmp_path)
    stored = checkpoint_file(tmp_path).read_bytes()
    refusals = [
        (dict(num_episodes=3), r"evaluation\.num_episodes: 2 there, 3 now"),
        (dict(episode_length=12), r"evaluation\.episode_length: 15 there, 12 now"),
        (dict(methods=("random", "cmaes")), r"\['random'\] x seeds \[0, 1\] there, \['random', "),
        (dict(seeds=3), r"x seeds \[0, 1\] there, \['random'\] x \[0, 1, 2\] now"),
        (dict(batch=2), r"batch: 1 there, 2 now"),
    ]
    for changes, message in refusals:
        with pytest.raises(checkpoint.CheckpointError, match=message):
            run_sweep(SweepConfig(**{**STOPPING, **changes}, out=str(tmp_path)))
        assert checkpoint_file(tmp_path).read_bytes() == stored  # left as it was


def test_a_batched_sweep_writes_a_row_per_evaluation(tmp_path):
    rows = run_sweep(SweepConfig(**TINY, batch=2, out=str(tmp_path)))
    assert len(rows) == 2 * (1 + 2 * 2)  # seeds x (the design's 1, then 2 per iteration)
    for seed in (0, 1):
        cell = [r for r in rows if r["seed"] == seed]
        assert [(r["iteration"], r["batch_index"]) for r in cell] == [
            (0, 0), (1, 0), (1, 1), (2, 0), (2, 1)
        ]  # fmt: skip
        assert cell[1]["elapsed_s"] == cell[2]["elapsed_s"] < cell[3]["elapsed_s"]
        assert cell[1]["x"] != cell[2]["x"]  # two candidates, not one twice
    assert result_rows.read_results(tmp_path / "results.csv") == rows
    assert "(q = 2)" in (tmp_path / "stats.md").read_text()


def test_a_truncated_checkpoint_is_reported_not_restarted(tmp_path):
    stop_after_one_chunk(tmp_path)
    path = checkpoint_file(tmp_path)
    path.write_bytes(path.read_bytes()[:-100])
    with pytest.raises(checkpoint.CheckpointError, match="pendulum.npz: truncated or corrupt"):
        run_sweep(SweepConfig(**STOPPING, out=str(tmp_path)))


def test_save_and_load_round_trip_typed_keys_exactly(tmp_path):
    keys = jax.random.split(jax.random.key(3), 4)
    carry = {"keys": keys, "x": np.arange(4.0, dtype=np.float32), "n": np.int32(2)}
    history = results_like(seeds=4, methods=1, iterations=2)
    path = tmp_path / "c.npz"
    checkpoint.save(path, carry, history, np.array([0.5, 1.0]), {"settings": {}})
    restored, back, elapsed, manifest = checkpoint.load(path, jax.eval_shape(lambda: carry))
    assert restored["keys"].dtype == keys.dtype
    np.testing.assert_array_equal(jax.random.key_data(restored["keys"]), jax.random.key_data(keys))
    np.testing.assert_array_equal(back.g, history.g)
    assert elapsed.tolist() == [0.5, 1.0] and manifest["leaves"][0]["path"] == "['keys']"
    other = dict(carry, x=np.arange(5.0, dtype=np.float32))
    with pytest.raises(checkpoint.CheckpointError, match=r"\['x'\] is float32\[4\]"):
        checkpoint.load(path, jax.eval_shape(lambda: other))


def results_like(seeds, methods, iterations):
    from amppi.outer_loop import RunResult

    shape = (seeds, methods, iterations)
    return RunResult(
        np.zeros((*shape, 4), np.float32),
        np.arange(np.prod(shape), dtype=np.float32).reshape(shape),
        np.zeros(shape, np.float32),
        np.zeros(shape, np.int32),
        np.zeros(shape, np.int32),
    )


def test_a_finished_cell_under_other_settings_is_refused_naming_the_field(tmp_path):
    run_sweep(SweepConfig(**TINY, out=str(tmp_path)))
    manifest = (tmp_path / "manifest.json").read_text()
    for changes, message in [
        (dict(num_episodes=3), r"seed0.csv: computed under other settings .*num_episodes: 2 there"),
        (dict(horizon=4), r"evaluation\.horizon: 10 there, 4 now"),
        (dict(batch=3), r"seed0.csv: computed under other settings .*batch: 1 there, 3 now"),
    ]:
        with pytest.raises(result_rows.ResultsError, match=message):
            run_sweep(SweepConfig(**{**TINY, **changes}, out=str(tmp_path)))
    assert (tmp_path / "manifest.json").read_text() == manifest  # not rewritten
    record = result_rows.cell_path(tmp_path, "pendulum", "random", 0).with_suffix(".json")
    record.unlink()
    with pytest.raises(result_rows.ResultsError, match="seed0.csv: no settings record"):
        run_sweep(SweepConfig(**TINY, out=str(tmp_path)))


def test_settings_name_each_method_s_options():
    base = SweepConfig(**dict(TINY, methods=("random", "cmaes")))
    tuned = dataclasses.replace(base, options=(("cmaes", "sigma0", 0.3),))
    recorded, current = (
        settings(base, "pendulum", base.methods),
        settings(tuned, "pendulum", base.methods),
    )
    from amppi.records.provenance import differences

    assert differences(recorded, current) == [
        "methods.cmaes.options.sigma0: (absent) there, 0.3 now"
    ]
    assert differences(recorded, settings(base, "pendulum", base.methods)) == []


@pytest.mark.parametrize(
    "content, what",
    [
        (b"not a checkpoint at all\n" * 8, "it is not an .npz archive"),
        (b"", "it is empty"),
        (b"\x93NUMPY\x01\x00v\x00{'descr': '<f8'}", "it is not an .npz archive"),
    ],
)
def test_a_garbage_or_empty_checkpoint_is_named_as_not_a_valid_checkpoint(tmp_path, content, what):
    path = tmp_path / "pendulum.npz"
    path.write_bytes(content)
    for read in (checkpoint.read_manifest, lambda p: checkpoint.load(p, {})):
        with pytest.raises(checkpoint.CheckpointError) as error:
            read(path)
        assert str(error.value) == (
            f"{path}: not a valid checkpoint ({what}); delete it to restart from iteration 0"
        )
