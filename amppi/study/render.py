"""``python -m experiments.render RUN_DIR``: a video of a tuned controller on the true system.

Reads a sweep's ``results.csv`` and ``manifest.json``, takes the best candidate (largest
finite ``g``) a method found on a system, runs one closed-loop episode of MPPI under it
against the true theta (:func:`amppi.outer_loop.make_trajectory`, the run's K, T, episode length
and system options) and writes it as a GIF (and an MP4 where ``imageio-ffmpeg`` is
installed), each written whole or not at all:

    python -m experiments.render results/paper/pendulum --method bore-mlp
    python -m experiments.render results/panda_reach --system panda_reach --method bore-mlp

Pictures: MuJoCo's offscreen renderer for the MJX systems and the Panda (its kinematic
model is drawn with MuJoCo's model of the arm, with the box of the true theta and the
target added to the scene); set ``MUJOCO_GL=egl`` (GPU machines, and Mesa's software EGL
on a CPU) or ``osmesa``. The pendulum, which MuJoCo does not model, is drawn by
matplotlib. Encoding: imageio (GIF through Pillow; MP4 through imageio-ffmpeg).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from amppi.workarounds import xla_flags

xla_flags.configure()
# MuJoCo chooses its OpenGL backend when first imported: a program that imports mujoco
# before this module must set MUJOCO_GL itself (tests/conftest.py does).
os.environ.setdefault("MUJOCO_GL", "egl")

import imageio.v3 as iio  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from amppi import envs  # noqa: E402
from amppi.envs import Task  # noqa: E402
from amppi.outer_loop import EvalConfig, Trajectory, make_trajectory  # noqa: E402
from amppi.records import rows as result_rows  # noqa: E402
from amppi.records.atomic import write_atomic_bytes  # noqa: E402
from amppi.study import cell_groups  # noqa: E402
from amppi.study.programs import program  # noqa: E402

__all__ = ["best_row", "cli", "frames", "main", "render_trajectory", "run_settings"]

Frames = np.ndarray  # (L, H, W, 3) uint8


def best_row(rows: Sequence[dict], system: str, method: str) -> dict:
    """The row with the largest finite ``g`` of ``method`` on ``system``.

    Raises:
        ValueError: no finite row of that method and system (naming what the file holds).
    """
    candidates = [
        r for r in rows if r["system"] == system and r["method"] == method and math.isfinite(r["g"])
    ]
    if not candidates:
        held = sorted({(r["system"], r["method"]) for r in rows})
        raise ValueError(f"no finite result of {method!r} on {system!r}; the file holds {held}")
    return max(candidates, key=lambda r: r["g"])


def run_settings(manifest: dict, system: str) -> tuple[Task, EvalConfig]:
    """The task (with the run's system options) and the episode sizes the run used, one
    episode (:func:`amppi.study.cell_groups.run_settings`)."""
    return cell_groups.run_settings(manifest["config"], system, num_episodes=1)


def _pendulum_frames(trajectory: Trajectory, size: int) -> Frames:
    """The pendulum drawn by matplotlib: angle 0 is upright (gym's convention)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    angles = np.asarray(trajectory.states)[:, 0]
    fig, ax = plt.subplots(figsize=(size / 100, size / 100), dpi=100)
    out = []
    for t, angle in enumerate(angles):
        ax.clear()
        ax.set_xlim(-1.3, 1.3)
        ax.set_ylim(-1.3, 1.3)
        ax.set_aspect("equal")
        ax.axis("off")
        ax.plot([0, math.sin(angle)], [0, math.cos(angle)], lw=6, color="tab:red")
        ax.plot(0, 0, "ko", ms=8)
        ax.set_title(f"step {t}", fontsize=8)
        fig.canvas.draw()
        out.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    return np.stack(out)


def _mujoco_frames(
    model, qpos: np.ndarray, size: int, set_state: Callable, decorate: Callable | None = None
) -> Frames:
    """Frames of ``model`` at each row of ``qpos`` (``set_state(data, row)`` applies one),
    seen by the model's ``track`` camera where it has one, else MuJoCo's free camera."""
    import mujoco

    data = mujoco.MjData(model)
    camera = mujoco.MjvCamera()
    mujoco.mjv_defaultFreeCamera(model, camera)
    tracking = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "track")
    if tracking >= 0:  # gymnasium's cheetah: a camera that follows the torso
        camera.type, camera.fixedcamid = mujoco.mjtCamera.mjCAMERA_FIXED, tracking
    out = []
    with mujoco.Renderer(model, size, size) as renderer:
        for row in qpos:
            set_state(data, row)
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=camera)
            if decorate is not None:
                decorate(renderer.scene)
            out.append(renderer.render().copy())
    return np.stack(out)


def _add_geom(scene, geom_type, size, pos, rgba) -> None:
    import mujoco

    if scene.ngeom >= scene.maxgeom:
        return
    mujoco.mjv_initGeom(
        scene.geoms[scene.ngeom],
        geom_type,
        np.asarray(size, float),
        np.asarray(pos, float),
        np.eye(3).ravel(),
        np.asarray(rgba, np.float32),
    )
    scene.ngeom += 1


def _panda_frames(task: Task, trajectory: Trajectory, size: int) -> Frames:
    """The arm at each step, the true box (translucent red) and the target (green)."""
    import mujoco

    from amppi.envs.panda import kinematics, reach

    model = kinematics.franka_model()
    chain = kinematics.chain_from_model(model)
    config = reach.PandaReachConfig()
    box = np.asarray(task.true_theta)

    def set_state(data, row):
        data.qpos[chain.qpos_index] = row

    def decorate(scene):
        _add_geom(
            scene, mujoco.mjtGeom.mjGEOM_BOX, box / 2, config.box_centre, (0.8, 0.2, 0.2, 0.5)
        )
        _add_geom(scene, mujoco.mjtGeom.mjGEOM_SPHERE, (0.03, 0, 0), config.target, (0, 0.8, 0, 1))

    qpos = np.asarray(trajectory.states.qpos)
    return _mujoco_frames(model, qpos, size, set_state, decorate)


def system_module(system: str):
    """The module that defines ``system`` (its ``load_model`` builds the C model)."""
    return envs.system_module(system)


def frames(task: Task, trajectory: Trajectory, size: int = 320) -> Frames:
    """``(L, size, size, 3)`` uint8 pictures of ``trajectory`` on ``task``'s system."""
    if task.name == "pendulum":
        return _pendulum_frames(trajectory, size)
    if task.name == "panda_reach":
        return _panda_frames(task, trajectory, size)
    from amppi.envs.c_mujoco import CState

    model = system_module(task.name).load_model()
    states = trajectory.states
    if isinstance(states, CState):  # C MuJoCo: qpos follows the time in mjSTATE_FULLPHYSICS
        qpos = np.asarray(states.physics)[:, 1 : 1 + model.nq]
    else:
        qpos = np.asarray(states.qpos)

    def set_state(data, row):
        data.qpos[:] = row

    return _mujoco_frames(model, qpos, size, set_state)


def render_trajectory(
    key: jax.Array, task: Task, sizes: EvalConfig, x: Sequence[float]
) -> Trajectory:
    """One recorded episode of MPPI under the unit-cube candidate ``x`` (host arrays)."""
    params, psi = task.decode(jnp.asarray(x, jnp.float32))
    trajectory = jax.jit(make_trajectory(task, sizes))(key, params, psi)
    return jax.device_get(trajectory)


def write_video(frames_: Frames, path: Path, fps: int) -> list[Path]:
    """Write ``frames_`` as ``path`` with suffix ``.gif``, and beside it an ``.mp4`` where
    imageio-ffmpeg is installed, each whole or not at all.

    Each video is encoded in memory (imageio's ``"<bytes>"`` target), then written by
    :func:`amppi.records.atomic.write_atomic_bytes`, so a full disk or a kill leaves the
    previous file (or none), never a truncated video.

    Args:
        frames_: ``(L, H, W, 3)`` uint8 pictures.
        path: the videos' path; its suffix is replaced.
        fps: frames per second.

    Returns:
        The files written, the GIF first.

    Raises:
        OSError: a video cannot be written (a file already there is kept).
    """
    gif = path.with_suffix(".gif")
    data = iio.imwrite("<bytes>", frames_, extension=".gif", duration=1000 / fps, loop=0)
    write_atomic_bytes(gif, data)
    written = [gif]
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return written
    mp4 = path.with_suffix(".mp4")
    write_atomic_bytes(mp4, iio.imwrite("<bytes>", frames_, extension=".mp4", fps=fps))
    return [*written, mp4]


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog=program("render"), description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path, help="a sweep's output folder")
    parser.add_argument("--system", help="the system to draw (default: the run's only system)")
    parser.add_argument(
        "--method",
        default="bore-mlp",
        help="whose best candidate (largest finite g) to draw (default: %(default)s)",
    )
    parser.add_argument("--steps", type=int, help="control steps (default: the run's episode)")
    parser.add_argument(
        "--size",
        type=int,
        default=320,
        help="frame width and height in pixels (default: %(default)s)",
    )
    parser.add_argument(
        "--fps", type=int, default=20, help="frames per second of the video (default: %(default)s)"
    )
    parser.add_argument(
        "--every",
        type=int,
        default=1,
        help="keep every N-th frame, for a smaller file (default: %(default)s)",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="the episode's PRNG key (default: %(default)s)"
    )
    parser.add_argument(
        "--out",
        type=Path,
        help="the video's path without suffix (default: RUN_DIR/videos/SYSTEM_METHOD)",
    )
    args = parser.parse_args(argv)
    for name in ("steps", "size", "fps", "every"):
        value = getattr(args, name)
        if value is not None and value < 1:
            parser.error(f"--{name} must be >= 1, got {value}")
    return args


def cli() -> None:
    """The ``amppi-render`` console script: :func:`main` on the command line's arguments."""
    main()


def main(argv: Sequence[str] | None = None) -> list[Path]:
    """The command line (``python -m experiments.render --help``); the files written."""
    args = parse_args(argv)
    try:
        rows = result_rows.read_results(args.run_dir / "results.csv")
        manifest = json.loads((args.run_dir / "manifest.json").read_text())
        systems = sorted({r["system"] for r in rows})
        system = args.system or (systems[0] if len(systems) == 1 else None)
        if system is None:
            raise ValueError(f"the run holds several systems {systems}: pass --system")
        row = best_row(rows, system, args.method)
    except (OSError, ValueError, result_rows.ResultsError) as error:
        sys.exit(f"render: {error}")
    task, sizes = run_settings(manifest, system)
    if args.steps is not None:
        sizes = EvalConfig(sizes.num_samples, sizes.horizon, 1, args.steps)
    print(
        f"{system} {args.method}: best g {row['g']:.2f} (seed {row['seed']}, iteration "
        f"{row['iteration']}), phi {row['phi']}, psi {row['psi']}",
        flush=True,
    )
    trajectory = render_trajectory(jax.random.key(args.seed), task, sizes, row["x"])
    print(f"episode return {float(np.sum(trajectory.rewards)):.2f}", flush=True)
    out = args.out or args.run_dir / "videos" / f"{system}_{args.method}"
    written = write_video(frames(task, trajectory, args.size)[:: args.every], out, args.fps)
    print("wrote " + ", ".join(str(p) for p in written))
    return written


if __name__ == "__main__":
    main()
