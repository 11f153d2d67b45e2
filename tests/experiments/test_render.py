"""amppi/study/render.py: the best candidate of a run, replayed and drawn."""

from __future__ import annotations

import json

import imageio.v3 as iio
import numpy as np
import pytest

from amppi import envs
from amppi.outer_loop import Trajectory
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
