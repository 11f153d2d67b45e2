"""Cost of one evaluation batch of g per system: the unit of work of every sweep iteration.

Times ``vmap(evaluate)`` over ``--candidates`` points (the lock-step methods x seeds of a
sweep) at the task's Table 1 settings, compile and run separately, median of repeats.

    python -m benchmarks.evaluate_cost --systems pendulum,panda_reach --candidates 21
"""

from __future__ import annotations

import argparse
import time

from amppi.workarounds import xla_flags  # noqa: E402

xla_flags.configure()

import jax  # noqa: E402

from amppi import envs  # noqa: E402
from amppi.outer_loop import EvalConfig, make_evaluate  # noqa: E402
from benchmarks.common import emit_table, machine  # noqa: E402


def objective(task, evaluate):
    return lambda key, x: evaluate(key, *task.decode(x))[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--systems", default=",".join(envs.NAMES))
    parser.add_argument("--candidates", type=int, default=21)
    parser.add_argument("--num-episodes", type=int, default=None)
    parser.add_argument("--episode-length", type=int, default=None)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default=None, help="also append the markdown table here")
    args = parser.parse_args()
    print(machine(), flush=True)
    lines = [
        "| system | candidates | K | T | n_e | steps | compile s | run s per batch |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for system in args.systems.split(","):
        task = envs.make(system)
        config = EvalConfig(num_episodes=args.num_episodes, episode_length=args.episode_length)
        evaluate = make_evaluate(task, config)
        batch = jax.jit(jax.vmap(objective(task, evaluate), in_axes=(None, 0)))
        xs = jax.random.uniform(jax.random.key(0), (args.candidates, task.space.ndim))
        start = time.perf_counter()
        compiled = batch.lower(jax.random.key(1), xs).compile()
        compile_s = time.perf_counter() - start
        times = []
        for r in range(args.repeats):
            start = time.perf_counter()
            jax.block_until_ready(compiled(jax.random.key(r), xs))
            times.append(time.perf_counter() - start)
        run_s = sorted(times)[len(times) // 2]
        n_e = args.num_episodes or task.num_episodes
        steps = args.episode_length or task.episode_length
        lines.append(
            f"| {system} | {args.candidates} | {task.num_samples} | {task.horizon} | "
            f"{n_e} | {steps} | {compile_s:.1f} | {run_s:.3f} |"
        )
        print(lines[-1], flush=True)
    emit_table(lines, args.out)


if __name__ == "__main__":
    main()
