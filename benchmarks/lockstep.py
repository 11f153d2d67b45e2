"""Does running optimisers in lock-step pay? One batched call of M methods vs M calls.

For one system, times (compilation excluded, median of repeats) the adaptive loop with
all methods in lock-step (their candidates evaluated in one vmapped call per
iteration) against the same methods run one after another, seeds vmapped in both.

    python -m benchmarks.lockstep --system pendulum --methods random,bore-mlp,tpe,cmaes
"""

from __future__ import annotations

import argparse
import time

from amppi.workarounds import xla_flags  # noqa: E402

xla_flags.configure()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from amppi import envs  # noqa: E402
from amppi.optim import registry  # noqa: E402
from amppi.outer_loop import EvalConfig, make_run  # noqa: E402
from benchmarks.common import emit_table, machine, median_seconds  # noqa: E402


def timed(fn, keys, repeats: int) -> tuple[float, float]:
    start = time.perf_counter()
    compiled = jax.jit(jax.vmap(fn)).lower(keys).compile()
    compile_s = time.perf_counter() - start
    return compile_s, median_seconds(compiled, (keys,), repeats, warm_up=False)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--system", default="pendulum")
    parser.add_argument("--methods", default="random,bore-mlp,tpe,cmaes")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--iterations", type=int, default=10)
    parser.add_argument("--num-episodes", type=int, default=10)
    parser.add_argument("--episode-length", type=int, default=None)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default=None, help="also write the markdown table here")
    args = parser.parse_args()
    print(machine(), flush=True)

    task = envs.make(args.system)
    methods = [m.strip() for m in args.methods.split(",")]
    config = EvalConfig(num_episodes=args.num_episodes, episode_length=args.episode_length)
    optimisers = [registry.make(m, task.space.ndim, args.iterations) for m in methods]
    ids = [registry.NAMES.index(m) for m in methods]
    keys = jnp.stack([jax.random.key(s) for s in range(args.seeds)])

    lock_compile, lock_run = timed(
        make_run(task, optimisers, ids, args.iterations, config), keys, args.repeats
    )
    separate = [
        timed(make_run(task, [opt], [i], args.iterations, config), keys, args.repeats)
        for opt, i in zip(optimisers, ids, strict=True)
    ]
    sep_compile = sum(c for c, _ in separate)
    sep_run = sum(r for _, r in separate)
    lines = [
        "| system | methods | seeds x iterations | lock-step run s | separate run s | "
        "speed-up | lock-step compile s | separate compile s |",
        "|---|---|---|---|---|---|---|---|",
        f"| {args.system} | {','.join(methods)} | {args.seeds} x {args.iterations} | "
        f"{lock_run:.2f} | {sep_run:.2f} | {sep_run / lock_run:.2f} | {lock_compile:.1f} | "
        f"{sep_compile:.1f} |",
    ]
    emit_table(lines, args.out)


if __name__ == "__main__":
    main()
