"""Milliseconds per batched ``mjx.step`` of each MJX system under MJX-JAX and MuJoCo Warp.

For each system (``half_cheetah``, ``fetch_reach``) and implementation (``jax``, ``warp``;
:data:`amppi.envs.mjx_common.IMPLS`) this builds the same program: ``jit`` of ``vmap``
over ``--batch`` worlds, each with its own theta as a batched model field (the cheetah's
mass scale through :func:`amppi.envs.mjx_common.scale_mass`, spread over [0.5, 2]; Fetch's
``dof_damping`` scale, over [1, 20]), of a ``lax.fori_loop`` of ``--steps`` physics steps
(``mjx.step`` at the system's solver preset, ``--solver``, default ``fast``). The worlds
start apart (the cheetah from gymnasium's reset noise; Fetch from its fixed start with the
mocap 5 cm off the hand, so the weld pulls). Compile seconds (``jit(...).lower().compile()``)
and the first call (where Warp builds its kernels, or loads them from its on-disk cache:
about a minute for the cheetah's on the CPU when cold) are reported apart from the median
of ``--repeats`` timed calls; the table gives ms per batched step, and per system the
ratio jax / warp (above 1: Warp is faster).

Imports only amppi, jax, mujoco (+ mujoco-mjx, warp-lang) and the standard library, so
it runs where only those wheels are installed. On an H100 (the sweep's batches: cheetah
12,100 worlds, Fetch 3,600):

    python -m benchmarks.mjx_warp --batch 12100 --steps 100 --out mjx_warp_h100.md

On the CPU, keep it small: ``--batch 8 --steps 20 --repeats 2``. ``--out`` gets the
machine line and the markdown table (overwritten).
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import metadata

import jax
import jax.numpy as jnp
import numpy as np

from amppi.envs import fetch_reach, half_cheetah, mjx_common
from amppi.envs.mjx_common import mjx
from benchmarks.common import machine

SYSTEMS = ("half_cheetah", "fetch_reach")
VERSIONED = ("jaxlib", "mujoco", "mujoco-mjx", "warp-lang")  # jax: in the machine line


@dataclass(frozen=True)
class Row:
    """One (system, impl) measurement: ``batch`` worlds, ``steps`` physics steps a call."""

    system: str
    impl: str
    solver: str
    batch: int
    steps: int
    compile_s: float
    first_call_s: float
    call_s: float

    @property
    def step_ms(self) -> float:
        """Milliseconds per batched physics step."""
        return 1e3 * self.call_s / self.steps


def versions() -> str:
    """``name version`` of each of :data:`VERSIONED`, ``absent`` where not installed."""
    found = []
    for name in VERSIONED:
        try:
            found.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            found.append(f"{name} absent")
    return ", ".join(found)


def cheetah_program(impl: str, solver: str, batch: int, steps: int) -> tuple[Callable, tuple]:
    """``(fn, args)``: ``fn(scales, qpos, qvel) -> (B, nq)`` qpos after ``steps`` steps."""
    mj_model = half_cheetah.load_model(solver)
    model = mjx_common.put_model(mj_model, impl)
    basis = mjx_common.mass_basis(mj_model)
    blank = mjx_common.make_data(mj_model, impl, batch, half_cheetah.CONTACTS_PER_WORLD)
    rng = np.random.default_rng(0)
    noise = half_cheetah.HalfCheetahConfig().reset_noise_scale
    qpos = mj_model.qpos0 + rng.uniform(-noise, noise, (batch, mj_model.nq))
    qvel = noise * rng.standard_normal((batch, mj_model.nv))
    ctrl = rng.uniform(-1.0, 1.0, (batch, mj_model.nu))

    def world(scale, qpos, qvel, ctrl):
        scaled = mjx_common.scale_mass(model, basis, scale)
        data = mjx.forward(scaled, blank.replace(qpos=qpos, qvel=qvel, ctrl=ctrl))
        return jax.lax.fori_loop(0, steps, lambda _, d: mjx.step(scaled, d), data).qpos

    args = (jnp.linspace(0.5, 2.0, batch), qpos, qvel, ctrl)
    return jax.jit(jax.vmap(world)), tuple(jnp.asarray(a, jnp.float32) for a in args)


def fetch_program(impl: str, solver: str, batch: int, steps: int) -> tuple[Callable, tuple]:
    """``(fn, args)``: ``fn(scales, offsets) -> (B, nq)`` qpos after ``steps`` steps."""
    mj_model = fetch_reach.load_model(solver)
    start = mjx_common.put_data(mj_model, fetch_reach.initial_data(mj_model), impl, batch)
    model = mjx_common.put_model(mj_model, impl)
    gripper = mj_model.body("robot0:gripper_link").id
    rotation = jnp.asarray(fetch_reach.GRIPPER_ROTATION)
    rng = np.random.default_rng(0)
    offsets = fetch_reach.MAX_DISPLACEMENT * rng.uniform(-1.0, 1.0, (batch, 3))

    def world(scale, offset):
        scaled = model.replace(dof_damping=model.dof_damping * scale)
        data = start.replace(
            mocap_pos=(start.xpos[gripper] + offset)[None],
            mocap_quat=(start.xquat[gripper] + rotation)[None],
        )
        return jax.lax.fori_loop(0, steps, lambda _, d: mjx.step(scaled, d), data).qpos

    args = (jnp.linspace(1.0, 20.0, batch), jnp.asarray(offsets, jnp.float32))
    return jax.jit(jax.vmap(world)), args


PROGRAMS = {"half_cheetah": cheetah_program, "fetch_reach": fetch_program}


def measure(system: str, impl: str, solver: str, batch: int, steps: int, repeats: int) -> Row:
    """Compile the system's program once (timed), then the median of ``repeats`` calls."""
    fn, args = PROGRAMS[system](impl, solver, batch, steps)
    start = time.perf_counter()
    compiled = fn.lower(*args).compile()
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    jax.block_until_ready(compiled(*args))  # Warp builds (or loads from its cache) kernels
    first_call_s = time.perf_counter() - start
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - start)
    call_s = statistics.median(times)
    return Row(system, impl, solver, batch, steps, compile_s, first_call_s, call_s)


def table(rows: Sequence[Row]) -> list[str]:
    """Markdown lines: one row per measurement, and per system jax / warp where both ran."""
    lines = [
        "| system | impl | solver | batch | steps | compile s | first call s | ms / step "
        "| jax / warp |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    by_key = {(r.system, r.impl): r for r in rows}
    for r in rows:
        ratio = ""
        if r.impl == "warp" and (r.system, "jax") in by_key:
            ratio = f"{by_key[(r.system, 'jax')].step_ms / r.step_ms:.3g}"
        lines.append(
            f"| {r.system} | {r.impl} | {r.solver} | {r.batch} | {r.steps} | "
            f"{r.compile_s:.1f} | {r.first_call_s:.1f} | {r.step_ms:.4g} | {ratio} |"
        )
    return lines


def parse(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--systems", default=",".join(SYSTEMS), help="comma-separated")
    parser.add_argument("--impls", default="jax,warp", help="comma-separated MJX implementations")
    parser.add_argument("--solver", default="fast", help="the systems' solver preset")
    parser.add_argument("--batch", type=int, default=1024, help="worlds per batched step")
    parser.add_argument("--steps", type=int, default=100, help="physics steps per timed call")
    parser.add_argument("--repeats", type=int, default=5, help="timed calls (median)")
    parser.add_argument("--out", help="write the machine line and table to this file")
    args = parser.parse_args(argv)
    args.systems = tuple(args.systems.split(","))
    for system in args.systems:
        if system not in PROGRAMS:
            parser.error(f"unknown system {system!r}; valid: {', '.join(SYSTEMS)}")
    for name in ("batch", "steps", "repeats"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be >= 1")
    # Last: "warp" where warp-lang is absent is refused with the install hint.
    args.impls = tuple(mjx_common.check_impl(impl) for impl in args.impls.split(","))
    return args


def main(argv: Sequence[str] | None = None) -> list[Row]:
    args = parse(argv)
    header = machine(versions())
    print(header, flush=True)
    rows = []
    for system in args.systems:
        for impl in args.impls:
            row = measure(system, impl, args.solver, args.batch, args.steps, args.repeats)
            print(f"{system} {impl}: compile {row.compile_s:.1f} s, {row.step_ms:.4g} ms/step")
            rows.append(row)
    lines = table(rows)
    print("\n".join(lines))
    if args.out:
        with open(args.out, "w") as f:
            f.write(header + "\n\n" + "\n".join(lines) + "\n")
    return rows


if __name__ == "__main__":
    main()
