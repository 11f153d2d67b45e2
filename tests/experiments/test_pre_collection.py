"""The sweep's pre-collection (the paper's GP-BO fits on pre-collected points) is
checkpointed chunk by chunk: a sweep killed during it resumes to the rows of an
uninterrupted one, and a pre-collection of other settings is refused."""

import io
import json

import numpy as np
import pytest

from amppi.outer_loop.checkpoint import CheckpointError
from amppi.records import rows as result_rows
from amppi.study import pre_collection
from amppi.study.sweep import SweepConfig, run_sweep

FAST_GP = dict(pretrain_points=4, fit_restarts=1, fit_steps=3, acq_samples=16)
FAST_GP |= dict(acq_restarts=1, acq_steps=2)
TINY = dict(
    systems=("pendulum",),
    methods=("gp-homo",),
    seeds=2,
    iterations=3,
    chunk_iterations=1,
    num_initial=1,
    num_episodes=1,
    episode_length=10,
    num_samples=8,
    horizon=4,
    progress=False,
    options=tuple(("gp-homo", k, v) for k, v in FAST_GP.items()),
)


class Killed(BaseException):
    """Stands for the process dying after the pre-collection's second chunk."""


def _rows(folder):
    rows = result_rows.read_rows(folder / "results.csv")
    return [{k: r[k] for k in ("method", "seed", "iteration", "g", "x")} for r in rows]


# Three GP-BO sweeps compiled: about a minute quiet on 2 cores, three under load; CI keeps
# the refusal below and tests/test_outer_loop.py's chunked pre-collection: pytest -m slow
@pytest.mark.slow
def test_a_sweep_killed_during_the_pre_collection_resumes_to_the_same_rows(
    tmp_path, monkeypatch, capsys
):
    reference = tmp_path / "reference"
    run_sweep(SweepConfig(**TINY, out=str(reference)))
    assert not list((reference / "checkpoints").glob("*.pretrain.npz"))  # removed once fitted

    resumed = tmp_path / "resumed"
    writes = []
    real_write = pre_collection.write_atomic_bytes

    def write_then_die(path, data):
        real_write(path, data)
        writes.append(path)
        if len(writes) == 2:
            raise Killed

    monkeypatch.setattr(pre_collection, "write_atomic_bytes", write_then_die)
    with pytest.raises(Killed):
        run_sweep(SweepConfig(**TINY, out=str(resumed)))
    monkeypatch.undo()
    (path,) = list((resumed / "checkpoints").glob("*.pretrain.npz"))
    with np.load(path) as archive:
        assert archive["g"].shape == (2, 2)  # 1 row per seed per chunk (1 method, 1 iteration)
    capsys.readouterr()
    run_sweep(SweepConfig(**TINY, out=str(resumed)))
    assert "pre-collection resumed at 2/4 evaluations per seed" in capsys.readouterr().err
    assert _rows(resumed) == _rows(reference)


def test_a_pre_collection_of_other_settings_is_refused(tmp_path):
    folder = tmp_path / "run"
    path = folder / "checkpoints" / "pendulum.pretrain.npz"
    path.parent.mkdir(parents=True)
    record = {"settings": {"other": 1}, "methods": ["gp-homo"], "seeds": [0, 1], "code": {}}
    np.savez(path, g=np.zeros((2, 1), np.float32), record=np.asarray(json.dumps(record)))
    with pytest.raises(CheckpointError, match="a pre-collection of another run .*settings"):
        run_sweep(SweepConfig(**TINY, out=str(folder)))
    path.write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="not a valid checkpoint .*redo the pre-coll"):
        run_sweep(SweepConfig(**TINY, out=str(folder)))


RECORD = {"settings": {"K": 8}, "methods": ["gp-homo"], "seeds": [0, 1], "code": {}}


def _archive(**members):
    buffer = io.BytesIO()
    np.savez(buffer, **members)
    return buffer.getvalue()


def _refusal(path):
    """The one line :func:`pre_collection.collect` refuses ``path`` with (nothing run)."""

    def never(*args):
        raise AssertionError("nothing is evaluated before the file is read")

    with pytest.raises(CheckpointError) as caught:
        pre_collection.collect(never, 4, None, None, 2, path, RECORD, 1, never, "pendulum")
    return str(caught.value)


@pytest.mark.parametrize(
    ("content", "why"),
    [
        (b"", "(it is empty)"),
        (b"garbage", "(it is not an .npz archive)"),
        (b"\x93NUMPY" + bytes(64), "(it is not an .npz archive)"),  # a .npy, not an .npz
        (_archive(g=np.zeros((2, 1)), record=np.asarray("{}"))[:40], "truncated or corrupt"),
        (_archive(g=np.zeros((2, 1))), "member 'record'"),
        (_archive(g=np.asarray(["a"]), record=np.asarray("{}")), "not a pre-collection"),
        (_archive(g=np.zeros((2, 1)), record=np.asarray("[1]")), "not a pre-collection"),
    ],
)
def test_a_damaged_pre_collection_file_is_one_line_naming_it_and_the_fix(tmp_path, content, why):
    path = tmp_path / "checkpoints" / "pendulum.pretrain.npz"
    path.parent.mkdir()
    path.write_bytes(content)
    message = _refusal(path)
    assert message.startswith(f"{path}: ") and "\n" not in message
    assert "not a valid checkpoint" in message and why in message
    assert message.endswith("; delete it to redo the pre-collection")
    assert "pickle" not in message and "restart from iteration 0" not in message


def test_a_pre_collection_file_of_this_run_is_read_back(tmp_path):
    path = tmp_path / "pendulum.pretrain.npz"
    values = np.arange(8, dtype=np.float32).reshape(2, 4)
    path.write_bytes(_archive(g=values, record=np.asarray(json.dumps(RECORD, sort_keys=True))))
    done = pre_collection.collect(None, 4, None, None, 2, path, RECORD, 1, None, "pendulum")
    assert np.array_equal(done, values)
    other = {**RECORD, "seeds": [0, 2]}
    path.write_bytes(_archive(g=values, record=np.asarray(json.dumps(other))))
    assert _refusal(path) == (
        f"{path}: a pre-collection of another run (differs in seeds); "
        "delete it to redo the pre-collection, or use the settings it was made with"
    )


def test_a_chunk_of_the_pre_collection_costs_a_chunk_of_iterations():
    assert pre_collection.chunk_rows(methods=2, batch=1, chunk_iterations=5) == 10
    assert pre_collection.chunk_rows(methods=1, batch=4, chunk_iterations=1) == 4
