"""Microseconds per world-step of the MuJoCo systems on C MuJoCo, against MJX-JAX, on a CPU.

For each system (``half_cheetah``, ``fetch_reach``) at ``--batch`` worlds (default: the
CPU sweep's batch, 5 methods x 3 seeds x 10 episodes x K rollouts: 1,500 and 450), each
world with its own theta (the cheetah's mass scale over [0.5, 2], Fetch's damping scale
over [1, 20]), one control step (the system's substeps) of every world is timed as:

- ``rollout``: the bare ``mujoco.rollout`` call on model copies that already hold theta;
- ``theta``: writing a new theta into every copy (what a control step pays once, when
  MPPI draws new theta_k; the horizon's other steps reuse them);
- ``host``: :meth:`amppi.envs.c_mujoco.HostRollout.step`, theta unchanged (the rollout
  plus the host's own work: Fetch's finger pinning and kinematics readout);
- ``jax``: ``jit(vmap(env.step))`` of the ``impl="c"`` Env, the callback included;
- ``mjx``: ``jit(vmap(env.step))`` of the MJX-JAX Env (``--mjx-batch`` worlds, default
  16: MJX-JAX on a CPU is slow, and its cost per world flattens by a few worlds).

Each figure is the median of ``--repeats`` calls divided by worlds x substeps, for
``--threads`` rollout threads (comma-separated, default 1 and the machine's cores). The
first line names the machine and its load average. ``--out`` appends the machine line and the table.

    python -m benchmarks.c_mujoco --out benchmarks/results/c_mujoco/cpu.md
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from amppi.envs import c_mujoco, fetch_reach, half_cheetah
from benchmarks.common import machine

SYSTEMS = {"half_cheetah": half_cheetah, "fetch_reach": fetch_reach}
BATCH = {"half_cheetah": 1500, "fetch_reach": 450}
THETA_RANGE = {"half_cheetah": (0.5, 2.0), "fetch_reach": (1.0, 20.0)}


def median_s(fn: Callable[[], object], repeats: int) -> float:
    """Median seconds of ``repeats`` calls of ``fn`` (after one untimed call)."""
    jax.block_until_ready(fn())
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def worlds(system: str, impl: str, batch: int, threads: int | None = None):
    """``(env, states, actions, thetas)`` for ``batch`` worlds started apart."""
    module = SYSTEMS[system]
    options = {"threads": threads} if impl == "c" else {}
    task = module.make_task(impl=impl, **options)
    env = task.env
    thetas = jnp.linspace(*THETA_RANGE[system], batch)[:, None]
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.key(0), batch), thetas)
    actions = jax.random.uniform(
        jax.random.key(1), (batch, len(task.action_low)), minval=-1.0, maxval=1.0
    )
    return env, states, actions, thetas


def measure_c(system: str, batch: int, threads: int, repeats: int) -> dict[str, float]:
    """Seconds per call of ``rollout``, ``theta``, ``host`` and ``jax`` (module docstring)."""
    env, states, actions, thetas = worlds(system, "c", batch, threads)
    module = SYSTEMS[system]
    host = module.make_host_rollout(module.load_model(), threads)
    physics = np.asarray(states.physics, np.float64)
    thetas_np = np.asarray(thetas, np.float64)
    controls = np.asarray(control_of(system, states, actions), np.float64)
    models = host._models(thetas_np)
    held = np.repeat(controls[:, None], host.substeps, 1)
    out = np.empty((batch, host.substeps, host.nstate))
    sensors = np.empty((batch, host.substeps, host.model.nsensordata))

    def bare():
        host._runner.rollout(
            models,
            host._data,
            physics,
            held,
            control_spec=host.control_spec,
            nstep=host.substeps,
            skip_checks=True,
            state=out,
            sensordata=sensors,
        )

    def retheta():
        for model, row in zip(models, thetas_np, strict=True):
            host.set_theta(model, row)

    step = jax.jit(jax.vmap(env.step))
    return {
        "rollout": median_s(bare, repeats),
        "theta": median_s(retheta, repeats),
        "host": median_s(lambda: host.step(physics, controls, thetas_np), repeats),
        "jax": median_s(lambda: step(states, actions, thetas), repeats),
    }


def control_of(system: str, states, actions):
    """``(batch, ncontrol)`` what the C step hands the host for ``actions``."""
    clipped = jnp.clip(actions, -1.0, 1.0)
    if system == "half_cheetah":
        return clipped
    rotation = jnp.asarray(fetch_reach.GRIPPER_ROTATION)
    position = states.readout[:, :3] + fetch_reach.MAX_DISPLACEMENT * clipped
    return jnp.concatenate([position, states.readout[:, 3:7] + rotation], axis=-1)


def measure_mjx(system: str, batch: int, repeats: int) -> float:
    """Seconds per call of the MJX-JAX Env's batched step."""
    env, states, actions, thetas = worlds(system, "jax", batch)
    step = jax.jit(jax.vmap(env.step))
    return median_s(lambda: step(states, actions, thetas), repeats)


def parse(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--systems", default=",".join(SYSTEMS), help="comma-separated")
    parser.add_argument("--batch", type=int, help="worlds (default: the CPU sweep's)")
    parser.add_argument("--mjx-batch", type=int, default=16, help="worlds for MJX-JAX; 0: skip")
    parser.add_argument("--threads", help="comma-separated rollout threads (default: 1,cores)")
    parser.add_argument("--repeats", type=int, default=5, help="timed calls (median)")
    parser.add_argument("--out", help="append the machine line and the table to this file")
    args = parser.parse_args(argv)
    args.systems = tuple(args.systems.split(","))
    for system in args.systems:
        if system not in SYSTEMS:
            parser.error(f"unknown system {system!r}; valid: {', '.join(SYSTEMS)}")
    cores = c_mujoco.default_threads()
    text = args.threads or ",".join(str(t) for t in sorted({1, cores}))
    try:
        args.threads = tuple(int(t) for t in text.split(","))
    except ValueError:
        parser.error(f"--threads must be comma-separated integers, got {text!r}")
    for name, low in (("batch", 1), ("mjx_batch", 0), ("repeats", 1)):
        value = getattr(args, name)
        if value is not None and value < low:
            parser.error(f"--{name.replace('_', '-')} must be >= {low}")
    if min(args.threads) < 1:
        parser.error("--threads must be >= 1")
    return args


def main(argv: Sequence[str] | None = None) -> list[str]:
    args = parse(argv)
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    lines = [
        f"{machine()}; load average {load} at start",
        "",
        "| system | physics | worlds | threads | µs / world-step | of which |",
        "|---|---|---:|---:|---:|---|",
    ]
    print(lines[0], flush=True)
    for system in args.systems:
        batch = args.batch or BATCH[system]
        per = batch * SYSTEMS[system].SUBSTEPS
        for threads in args.threads:
            s = measure_c(system, batch, threads, args.repeats)
            parts = (
                f"rollout {1e6 * s['rollout'] / per:.2f}, host {1e6 * s['host'] / per:.2f}, "
                f"new theta {1e3 * s['theta']:.1f} ms a call"
            )
            lines.append(
                f"| {system} | C MuJoCo (jax step) | {batch} | {threads} "
                f"| {1e6 * s['jax'] / per:.2f} | {parts} |"
            )
            print(lines[-1], flush=True)
        if args.mjx_batch:
            seconds = measure_mjx(system, args.mjx_batch, max(1, args.repeats // 2))
            per_mjx = args.mjx_batch * SYSTEMS[system].SUBSTEPS
            lines.append(
                f"| {system} | MJX-JAX | {args.mjx_batch} | XLA | {1e6 * seconds / per_mjx:.1f} | |"
            )
            print(lines[-1], flush=True)
    if args.out:
        with open(args.out, "a") as f:
            f.write("\n".join(lines) + "\n\n")
    return lines


if __name__ == "__main__":
    main()
