"""Scaling over one host's devices: K-sharded MPPI rollouts, and the sweep's wall time.

``python -m benchmarks.sharding`` (from the repository root) measures

1. **MPPI rollouts sharded along K** (:func:`amppi.multi_device.shard_rollouts`): one
   closed-loop episode of ``--steps`` control steps on a system from
   :func:`amppi.envs.make`, on 1, 2, 4, 8, ... devices (as many as exist), with the
   total K fixed (strong scaling, ``--strong-samples``) and with K per device fixed
   (weak scaling, ``--weak-samples``). It reports control steps/s, rollout model
   steps/s (K x T x control steps/s), the speed-up in model steps/s over one device,
   the efficiency (speed-up / devices) and, for strong scaling, the largest action
   difference from the one-device run (same key: float reduction order only).
2. **The sweep with the local executor** (a small config from the ``--sweep-*``
   flags), its seeds sharded over every local device: wall, compile and run time.

The device description is printed first; the markdown tables go to stdout and to
``--out``. ``--force-host-devices N`` splits the CPU into N XLA devices (it sets
``XLA_FLAGS`` before JAX starts) for a smoke check: N host devices share the
machine's cores, so their speed-ups say nothing about real accelerators.

Example (smoke check on a CPU)::

    python -m benchmarks.sharding --force-host-devices 4 --systems pendulum \
        --strong-samples 1024 --weak-samples 256 --steps 5 --out /tmp/sharding.md
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from amppi.workarounds import xla_flags


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.sharding", description=__doc__)
    parser.add_argument(
        "--systems",
        default=None,
        help="comma-separated systems (default: pendulum, and half_cheetah if it imports)",
    )
    parser.add_argument(
        "--devices",
        default="1,2,4,8",
        help="device counts to try; those above the local count are dropped (default: %(default)s)",
    )
    parser.add_argument("--strong-samples", type=int, default=16384, help="total K, strong scaling")
    parser.add_argument("--weak-samples", type=int, default=4096, help="K per device, weak scaling")
    parser.add_argument("--horizon", type=int, default=None, help="MPPI T (default: Table 1's)")
    parser.add_argument("--steps", type=int, default=20, help="control steps per timed episode")
    parser.add_argument("--repeats", type=int, default=3, help="timed episodes (median reported)")
    parser.add_argument("--sweep-systems", default="pendulum", help="the sweep's systems")
    parser.add_argument("--sweep-methods", default="random", help="the sweep's methods")
    parser.add_argument("--sweep-seeds", type=int, default=8, help="the sweep's seeds")
    parser.add_argument("--sweep-iterations", type=int, default=5, help="the sweep's iterations")
    parser.add_argument("--sweep-episodes", type=int, default=4, help="episodes per evaluation")
    parser.add_argument("--sweep-episode-length", type=int, default=100, help="control steps")
    parser.add_argument("--no-sweep", dest="sweep", action="store_false", help="skip the sweep")
    parser.add_argument(
        "--force-host-devices",
        type=int,
        default=None,
        help="split the CPU into N XLA devices (smoke checks only)",
    )
    parser.add_argument(
        "--out", default="benchmarks/results/sharding/sharding.md", help="markdown file"
    )
    return parser.parse_args(argv)


ARGS = parse_args() if __name__ == "__main__" else None
xla_flags.configure()
if ARGS is not None and ARGS.force_host_devices:  # before JAX starts, or it has no effect
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "")
        + f" --xla_force_host_platform_device_count={ARGS.force_host_devices}"
    )

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from amppi import envs, multi_device  # noqa: E402
from amppi.control import Controller  # noqa: E402
from amppi.envs.base import Task  # noqa: E402
from amppi.outer_loop import EvalConfig, make_controller  # noqa: E402
from benchmarks.common import machine  # noqa: E402


def closed_loop(task: Task, controller: Controller, steps: int):
    """``episode(key) -> (steps, A)`` actions of ``controller`` driving the true system.

    phi and psi are the centre of the task's search space (Table 1's ranges).
    """
    env = task.env
    true_theta = jnp.asarray(task.true_theta)
    params, psi = task.decode(jnp.full((task.space.ndim,), 0.5))

    def episode(key):
        def control_step(carry, step_key):
            state, cstate = carry
            action, cstate, _ = controller.step(step_key, cstate, state, params, psi)
            return (env.step(state, action, true_theta), cstate), action

        carry = (env.reset(key, true_theta), controller.init(key))
        return jax.lax.scan(control_step, carry, jax.random.split(key, steps))[1]

    return episode


def time_episode(episode, key, repeats: int) -> tuple[float, np.ndarray]:
    """Median seconds of one compiled episode (compile and a warm-up run excluded)."""
    compiled = jax.jit(episode).lower(key).compile()
    actions = np.asarray(jax.block_until_ready(compiled(key)))
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(compiled(key))
        times.append(time.perf_counter() - start)
    return statistics.median(times), actions


def rollout_rows(task: Task, counts: list[int], args: argparse.Namespace) -> list[dict]:
    horizon = EvalConfig(horizon=args.horizon).resolve(task).horizon
    key = jax.random.key(0)
    rows = []
    for scaling in ("strong", "weak"):
        base_throughput, base_actions = None, None
        for n in counts:
            samples = args.strong_samples if scaling == "strong" else args.weak_samples * n
            if samples % n:
                print(f"skip {task.name} {scaling} n={n}: K={samples} does not divide", flush=True)
                continue
            rollouts = multi_device.batch_sharding(multi_device.local_mesh(n))
            controller = make_controller(task, samples, horizon, rollout_sharding=rollouts)
            seconds, actions = time_episode(
                closed_loop(task, controller, args.steps), key, args.repeats
            )
            control_rate = args.steps / seconds
            throughput = control_rate * samples * horizon
            if base_throughput is None:
                base_throughput, base_actions = throughput, actions
            speedup = throughput / base_throughput
            difference = (
                float(np.max(np.abs(actions - base_actions))) if scaling == "strong" else None
            )
            row = {
                "system": task.name,
                "scaling": scaling,
                "devices": n,
                "K": samples,
                "K/device": samples // n,
                "T": horizon,
                "control steps/s": control_rate,
                "model steps/s": throughput,
                "speed-up": speedup,
                "efficiency": speedup / n,
                "max |Δa| vs 1 device": difference,
            }
            print(row, flush=True)
            rows.append(row)
    return rows


def sweep_row(args: argparse.Namespace) -> dict:
    from experiments.sweep import SweepConfig, run_sweep

    with tempfile.TemporaryDirectory() as out:
        config = SweepConfig(
            systems=tuple(args.sweep_systems.split(",")),
            methods=tuple(args.sweep_methods.split(",")),
            seeds=args.sweep_seeds,
            iterations=args.sweep_iterations,
            num_episodes=args.sweep_episodes,
            episode_length=args.sweep_episode_length,
            out=out,
            progress=False,
        )
        start = time.perf_counter()
        run_sweep(config)
        wall = time.perf_counter() - start
        timings = json.loads((Path(out) / "manifest.json").read_text())["timings"]
    groups = [t for system in timings.values() for t in system]
    n = len(jax.local_devices())
    return {
        "systems": args.sweep_systems,
        "methods": args.sweep_methods,
        "seeds": args.sweep_seeds,
        "devices": n,
        "seeds/device": -(-args.sweep_seeds // n),
        "iterations": args.sweep_iterations,
        "episodes x steps": f"{args.sweep_episodes} x {args.sweep_episode_length}",
        "wall s": wall,
        "compile s": sum(t["compile_s"] for t in groups),
        "run s": sum(t["run_s"] for t in groups),
    }


def _cell(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3g}" if abs(value) < 1e4 else f"{value:.3e}"
    return str(value)


def markdown_table(rows: list[dict]) -> str:
    if not rows:
        return "(none)\n"
    columns = list(rows[0])
    lines = [
        "| " + " | ".join(columns) + " |",
        "|" + "|".join("---" for _ in columns) + "|",
        *("| " + " | ".join(_cell(row[c]) for c in columns) + " |" for row in rows),
    ]
    return "\n".join(lines) + "\n"


def default_systems() -> list[str]:
    systems = ["pendulum"]
    try:
        envs.make("half_cheetah")
    except ImportError as error:
        print(f"half_cheetah skipped: {error}", file=sys.stderr)
    else:
        systems.append("half_cheetah")
    return systems


def main(args: argparse.Namespace) -> None:
    description = machine()
    print(description, flush=True)
    local = len(jax.local_devices())
    counts = [n for n in (int(c) for c in args.devices.split(",")) if 1 <= n <= local]
    systems = args.systems.split(",") if args.systems else default_systems()
    rows = [row for system in systems for row in rollout_rows(envs.make(system), counts, args)]
    report = [
        "# Sharding over one host's devices",
        "",
        description,
        "",
        f"## MPPI rollouts sharded along K ({args.steps} control steps per episode, "
        f"median of {args.repeats})",
        "",
        "Speed-up: model steps/s over one device's; efficiency: speed-up / devices. "
        "Strong: total K fixed; weak: K per device fixed.",
        "",
        markdown_table(rows),
    ]
    if args.sweep:
        report += [
            "## Sweep, local executor (seeds sharded over every device)",
            "",
            markdown_table([sweep_row(args)]),
        ]
    if args.force_host_devices:
        report += [
            f"Forced host devices ({args.force_host_devices}) share {os.cpu_count()} CPU "
            "cores: a smoke check, not a scaling measurement.",
            "",
        ]
    text = "\n".join(report)
    print(text)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f"written to {out}", file=sys.stderr)


if __name__ == "__main__":
    main(ARGS)
