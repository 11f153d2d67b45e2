"""amppi/study/render.py: the best candidate of a run, replayed and drawn."""

from __future__ import annotations

import errno
import json
import sys
import types

import imageio.v3 as iio
import numpy as np
import pytest

from amppi import envs
from amppi.outer_loop import Trajectory
from amppi.records import atomic
from amppi.study import render

HEADER = (
    "system,method,seed,iteration,g,g_std,x,phi,psi,nonfinite_rollouts,kept_plan_steps,elapsed_s"
)


def write_run(folder, rows):
    lines = [HEADER]
    for method, seed, iteration, g, x in rows:
        lines.append(
            f'pendulum,{method},{seed},{iteration},{g},1.0,"{json.dumps(x)}",'
            '"{""temperature"": 1.0, ""noise_std"": 1.0}",'
            '"{""length_mean"": 1.0, ""length_std"": 0.01}",0,0,0.1'
        )
    (folder / "results.csv").write_text("\n".join(lines) + "\n")
    config = {"system_options": [], "num_samples": 8, "horizon": 4, "episode_length": None}
    (folder / "manifest.json").write_text(json.dumps({"config": config}))


def test_best_row_is_the_largest_finite_g_of_the_method():
    rows = [
        {"system": "pendulum", "method": "random", "g": -5.0},
        {"system": "pendulum", "method": "random", "g": float("nan")},
        {"system": "pendulum", "method": "random", "g": -3.0},
        {"system": "pendulum", "method": "tpe", "g": 0.0},
    ]
    assert render.best_row(rows, "pendulum", "random")["g"] == -3.0
    with pytest.raises(ValueError, match="no finite result of 'cmaes'"):
        render.best_row(rows, "pendulum", "cmaes")


def test_a_run_s_best_pendulum_candidate_becomes_a_gif(tmp_path):
    x = [0.1, 0.5, 0.5, 0.5]
    write_run(tmp_path, [("random", 0, 0, -900.0, [0.9] * 4), ("random", 0, 1, -100.0, x)])
    gif, *mp4 = render.main([str(tmp_path), "--method", "random", "--steps", "3", "--size", "48"])
    assert gif == tmp_path / "videos" / "pendulum_random.gif"
    assert mp4 in ([], [gif.with_suffix(".mp4")])  # the MP4 where imageio-ffmpeg is installed
    video = iio.imread(gif)
    assert video.shape == (3, 48, 48, 3)
    assert video.std() > 0  # something is drawn


def test_unknown_method_is_a_one_line_error(tmp_path):
    write_run(tmp_path, [("random", 0, 0, -1.0, [0.5] * 4)])
    with pytest.raises(SystemExit, match="no finite result of 'tpe'"):
        render.main([str(tmp_path), "--method", "tpe"])


def _frames(count=3, size=8):
    return np.random.default_rng(0).integers(0, 256, (count, size, size, 3), dtype=np.uint8)


def test_a_video_is_written_whole_or_not_at_all(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # the GIF only
    path = tmp_path / "videos" / "pendulum_random"
    (gif,) = render.write_video(_frames(), path, fps=10)
    assert gif == path.with_suffix(".gif")  # the folder made
    before = gif.read_bytes()
    assert iio.imread(gif).shape == (3, 8, 8, 3)

    def full_disk(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(atomic.os, "fsync", full_disk)
    with pytest.raises(OSError, match="No space left"):
        render.write_video(_frames(5), path, fps=10)
    assert gif.read_bytes() == before  # the previous video kept, not a truncated one
    assert [p.name for p in gif.parent.iterdir()] == [gif.name]  # no .tmp-* left


def test_the_mp4_is_encoded_in_memory_and_written_atomically(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", types.ModuleType("imageio_ffmpeg"))
    encoded, written = [], []
    real_imwrite, real_write = render.iio.imwrite, render.write_atomic_bytes

    def imwrite(uri, frames, *, extension, **options):
        encoded.append((uri, extension, options))
        if extension == ".mp4":  # no ffmpeg here: stands for its bytes
            return b"mp4 bytes"
        return real_imwrite(uri, frames, extension=extension, **options)

    def write_atomic_bytes(target, data):
        written.append(target)
        real_write(target, data)

    monkeypatch.setattr(render.iio, "imwrite", imwrite)
    monkeypatch.setattr(render, "write_atomic_bytes", write_atomic_bytes)
    path = tmp_path / "cheetah_random"
    gif, mp4 = render.write_video(_frames(), path, fps=20)
    assert (gif, mp4) == (path.with_suffix(".gif"), path.with_suffix(".mp4"))
    assert encoded == [
        ("<bytes>", ".gif", {"duration": 50.0, "loop": 0}),
        ("<bytes>", ".mp4", {"fps": 20}),
    ]
    assert written == [gif, mp4]
    assert mp4.read_bytes() == b"mp4 bytes" and gif.read_bytes()[:6] == b"GIF89a"


def test_mujoco_systems_are_drawn_by_the_offscreen_renderer():
    task = envs.make("half_cheetah")
    model = render.system_module("half_cheetah").load_model()
    qpos = np.stack([model.qpos0, model.qpos0 + 0.3])
    frames = render.frames(task, Trajectory(_QposOnly(qpos), None, None), size=32)
    assert frames.shape == (2, 32, 32, 3) and frames.dtype == np.uint8
    assert not np.array_equal(frames[0], frames[1])  # the pose moved


class _QposOnly:
    def __init__(self, qpos):
        self.qpos = qpos
