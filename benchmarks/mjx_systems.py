"""Throughput of the MJX systems: raw batched mjx.step against MPPI's rollouts at equal batch.

For each system and total batch B (``--batches``), median of ``--repeats`` timed calls
after a warm-up call, ``block_until_ready`` on every result:

- **raw**: ``vmap`` over B states of ``mjx.step`` on the nominal model, run for
  ``T x substeps`` physics steps in one ``fori_loop`` (the sequential depth of one
  rollout), from B states one random control step after the start (so in motion, with
  that action held). Counted in physics steps; "ctrl" divides by ``substeps``.
- **rollout**: ``vmap`` over B rollouts of the system's own ``env.step`` (per-rollout
  theta edits of the model, mocap, kinematics) under ``lax.scan`` for T control steps,
  each rollout with its own theta ~ Gamma and action sequence; returns the summed reward.
- **MPPI**: one ``ctrl.step`` of the MPPI controller with K = B samples and horizon T
  (noise and theta sampling, rollouts, Eq. (2) weights).

Rollout and MPPI count K x T control steps per call (times ``substeps`` physics steps);
``ratio`` is their physics-step rate over raw's (target >= 0.9). Compile time is that of
``jit(env.step)`` and of ``jit(ctrl.step)`` at the smallest batch, on the device the
script runs on (run with ``JAX_PLATFORMS=cpu`` for CPU compile times). The Panda's
control rate is ``ctrl.step`` calls per second at K = 500, T = 30 (target >= 125 Hz).

    python -m benchmarks.mjx_systems --systems half_cheetah,fetch_reach,panda_reach \\
        --batches 1,16,256,4096,65536 --out benchmarks/results/mjx_systems/mjx_systems.md
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import pathlib
import time
import traceback
from collections.abc import Callable, Sequence

from amppi.workarounds import xla_flags

xla_flags.configure()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
from mujoco import mjx  # noqa: E402

from amppi import envs  # noqa: E402
from amppi.control import MPPIParams  # noqa: E402
from amppi.distributions import GammaParams, sample_theta  # noqa: E402
from amppi.envs import mjx_common  # noqa: E402
from amppi.envs.base import Task  # noqa: E402
from amppi.outer_loop import make_controller  # noqa: E402
from benchmarks.common import machine, median_seconds  # noqa: E402

PANDA_SAMPLES, PANDA_HORIZON, PANDA_TARGET_HZ = 500, 30, 125.0
RATIO_TARGET = 0.9


@dataclasses.dataclass(frozen=True)
class Row:
    """One system at one batch; rates are physics steps per second (None where n/a)."""

    system: str
    batch: int
    horizon: int
    substeps: int
    raw: float | None
    rollout: float | None
    mppi: float | None
    error: str = ""


def time_calls(fn: Callable, args: Sequence, repeats: int) -> float:
    """Median seconds of ``repeats`` calls after a warm-up call (which compiles)."""
    return median_seconds(fn, args, repeats)


def mid_params(task: Task) -> tuple[MPPIParams, GammaParams]:
    """Mid-range phi (geometric mean of Table 1's ranges) and psi at the true theta."""
    temperature = math.sqrt(task.temperature_range[0] * task.temperature_range[1])
    if task.noise_std_range is None:
        noise = task.noise_std
    else:
        noise = math.sqrt(task.noise_std_range[0] * task.noise_std_range[1])
    std = [math.sqrt(lo * hi) for lo, hi in task.theta_std_ranges]
    return MPPIParams.create(temperature, noise), GammaParams.create(task.true_theta, std)


def start_state(task: Task) -> tuple[object, float]:
    """The true system one zero-action step after reset, and the compile seconds of env.step.

    The step moves Fetch's mocap from the origin (where ``reset`` leaves it) to the hand.
    """
    theta = jnp.asarray(task.true_theta)
    state = jax.jit(task.env.reset)(jax.random.key(0), theta)
    args = (state, jnp.zeros(len(task.action_low)), theta)
    start = time.perf_counter()
    step = jax.jit(task.env.step).lower(*args).compile()
    return step(*args), time.perf_counter() - start


def moving_states(task: Task, state, batch: int):
    """``batch`` states one random-action control step after ``state`` (not timed).

    Raw stepping then starts in motion, with the cheetah's ``ctrl`` and Fetch's mocap
    offset held at that action, rather than from ``batch`` copies of a resting state.
    """
    low, high = jnp.asarray(task.action_low), jnp.asarray(task.action_high)
    actions = jax.random.uniform(jax.random.key(3), (batch, low.shape[0]), minval=low, maxval=high)
    theta = jnp.asarray(task.true_theta)
    return jax.jit(jax.vmap(task.env.step, in_axes=(None, 0, None)))(state, actions, theta)


def raw_rate(model: mjx.Model, states: mjx.Data, depth: int, repeats: int) -> float:
    """Physics steps per second of ``vmap(mjx.step)`` over a batch of states, ``depth`` deep."""

    @jax.jit
    def run(states):
        return jax.vmap(lambda d: mjx_common.substeps(model, d, depth))(states)

    batch = jax.tree.leaves(states)[0].shape[0]
    return batch * depth / time_calls(run, (states,), repeats)


def rollout_rate(task: Task, state, batch: int, horizon: int, repeats: int) -> float:
    """Control steps per second of ``batch`` env rollouts of ``horizon`` steps under vmap+scan."""
    env = task.env
    _, psi = mid_params(task)
    action_key, theta_key = jax.random.split(jax.random.key(1))
    low, high = jnp.asarray(task.action_low), jnp.asarray(task.action_high)
    shape = (batch, horizon, low.shape[0])
    actions = jax.random.uniform(action_key, shape, minval=low, maxval=high)
    thetas = sample_theta(theta_key, psi, batch)

    @jax.jit
    def run(state, actions, thetas):
        def one(actions, theta):
            def body(s, a):
                return env.step(s, a, theta), env.reward(s, a, theta)

            return jnp.sum(jax.lax.scan(body, state, actions)[1])

        return jax.vmap(one)(actions, thetas)

    return batch * horizon / time_calls(run, (state, actions, thetas), repeats)


def mppi_rate(task: Task, state, samples: int, horizon: int, repeats: int) -> float:
    """Control steps per second (K x T per call) of one jitted MPPI ``ctrl.step``."""
    return samples * horizon / mppi_seconds(task, state, samples, horizon, repeats)


def mppi_seconds(task: Task, state, samples: int, horizon: int, repeats: int) -> float:
    """Median seconds of one jitted MPPI ``ctrl.step`` with K = ``samples``, T = ``horizon``."""
    ctrl = make_controller(task, samples, horizon)
    params, psi = mid_params(task)
    step = jax.jit(ctrl.step)
    args = (jax.random.key(2), ctrl.init(jax.random.key(0)), state, params, psi)
    return time_calls(step, args, repeats)


def physics(system: str) -> tuple[mujoco.MjModel | None, int]:
    """The module's C model and physics steps per control step; ``(None, 1)`` without MJX."""
    module = envs.system_module(system)
    load = getattr(module, "load_model", None)
    return (load() if load is not None else None), getattr(module, "SUBSTEPS", 1)


def bench_system(system: str, batches: Sequence[int], repeats: int, log: Callable) -> tuple:
    """Rows for every batch, and ``(env.step compile s, ctrl.step compile s)``."""
    options = {"impl": "jax"} if system in envs.MJX_SYSTEMS else {}  # MJX, whatever the backend
    task = envs.make(system, **options)
    mj_model, substeps = physics(system)
    state, step_compile_s = start_state(task)
    horizon = task.horizon
    ctrl = make_controller(task, min(batches), horizon)
    params, psi = mid_params(task)
    args = (jax.random.key(0), ctrl.init(jax.random.key(0)), state, params, psi)
    start = time.perf_counter()
    jax.jit(ctrl.step).lower(*args).compile()
    compiles = (step_compile_s, time.perf_counter() - start)
    log(f"{system}: compile env.step {compiles[0]:.1f} s, ctrl.step {compiles[1]:.1f} s")
    model = None if mj_model is None else mjx_common.put_model(mj_model)
    rows = []
    for batch in batches:
        try:
            raw = None
            if model is not None:
                states = moving_states(task, state, batch)
                raw = raw_rate(model, states, horizon * substeps, repeats)
            rollout = substeps * rollout_rate(task, state, batch, horizon, repeats)
            control = substeps * mppi_rate(task, state, batch, horizon, repeats)
            rows.append(Row(system, batch, horizon, substeps, raw, rollout, control))
        except Exception as error:  # an OOM at one batch must not end the run
            log(traceback.format_exc(limit=1))
            rows.append(Row(system, batch, horizon, substeps, None, None, None, repr(error)[:80]))
        log(format_row(rows[-1]))
    return rows, compiles


def fmt(rate: float | None) -> str:
    return "n/a" if rate is None else f"{rate:,.0f}"


def ratio(rate: float | None, raw: float | None) -> str:
    return "n/a" if rate is None or raw is None else f"{rate / raw:.2f}"


def format_row(row: Row) -> str:
    per_control = None if row.raw is None else row.raw / row.substeps
    cells = [
        row.system,
        str(row.batch),
        str(row.horizon),
        str(row.substeps),
        fmt(row.raw),
        fmt(per_control),
        fmt(row.rollout),
        fmt(None if row.rollout is None else row.rollout / row.substeps),
        ratio(row.rollout, row.raw),
        fmt(row.mppi),
        fmt(None if row.mppi is None else row.mppi / row.substeps),
        ratio(row.mppi, row.raw),
        row.error,
    ]
    return "| " + " | ".join(cells) + " |"


def markdown(rows, compiles, panda_hz, device: str, skipped: Sequence[str]) -> str:
    lines = [
        f"Device: {device}",
        "",
        *(f"Skipped {line}\n" for line in skipped),
        "Rates in steps per second: *phys* counts MJX physics steps, *ctrl* control steps "
        f"(phys / substeps). Ratio = rollout or MPPI phys rate / raw phys rate "
        f"(target >= {RATIO_TARGET}).",
        "",
        "| system | batch | T | substeps | raw phys | raw ctrl | rollout phys | rollout ctrl "
        "| rollout/raw | MPPI phys | MPPI ctrl | MPPI/raw | error |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        *(format_row(row) for row in rows),
        "",
        "| system | compile jit(env.step) s | compile jit(ctrl.step) s (smallest batch) |",
        "|---|---|---|",
        *(f"| {name} | {env_s:.1f} | {ctrl_s:.1f} |" for name, (env_s, ctrl_s) in compiles.items()),
    ]
    if panda_hz is not None:
        lines += [
            "",
            f"Panda control rate at K = {PANDA_SAMPLES}, T = {PANDA_HORIZON}: "
            f"{panda_hz:.1f} Hz (target >= {PANDA_TARGET_HZ:.0f} Hz).",
        ]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--systems", default="half_cheetah,fetch_reach,panda_reach")
    parser.add_argument("--batches", default="1,16,256,4096,65536")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", default="benchmarks/results/mjx_systems/mjx_systems.md")
    args = parser.parse_args(argv)
    device = machine(f"mujoco {mujoco.__version__}")
    print(device, flush=True)
    batches = [int(b) for b in args.batches.split(",")]

    def log(line: str) -> None:
        print(line, flush=True)

    rows, compiles, panda_hz, skipped = [], {}, None, []
    for system in args.systems.split(","):
        try:
            system_rows, compiles[system] = bench_system(system, batches, args.repeats, log)
        except Exception as error:  # a system that fails to import or build is skipped
            log(f"{system}: skipped\n{traceback.format_exc(limit=2)}")
            skipped.append(f"{system}: {error!r}"[:200])
            continue
        rows += system_rows
        if system == "panda_reach":
            task = envs.make(system)
            state, _ = start_state(task)
            panda_hz = 1.0 / mppi_seconds(task, state, PANDA_SAMPLES, PANDA_HORIZON, args.repeats)
            log(f"panda_reach: {panda_hz:.1f} Hz at K = {PANDA_SAMPLES}, T = {PANDA_HORIZON}")
    table = markdown(rows, compiles, panda_hz, device, skipped)
    print(table)
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(table)


if __name__ == "__main__":
    main()
