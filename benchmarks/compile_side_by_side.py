"""Seconds to compile a fresh sweep group's programs one after the other and side by side.

A fresh group of ``python -m experiments.sweep`` compiles two programs, ``init`` (the
shared initial design) and the chunk program (:func:`amppi.study.sweep.chunk_program`);
the sweep compiles them side by side in threads (:func:`amppi.compile.compile_side_by_side`).
This lowers both for one system at the sweep's defaults (or ``--methods``, ``--seeds``),
the persistent cache off, and times ``compile()`` of each pair both ways, alternating which
goes first, ``--rounds`` times (each round lowers afresh: a ``Lowered`` keeps its
executable). The ratio side by side / one after the other is the figure: below 1, the
threads saved time. Command: ``python -m benchmarks.compile_side_by_side --rounds 3``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import jax
import jax.numpy as jnp

from amppi import multi_device
from amppi.compile import compile_side_by_side
from amppi.study import sweep
from amppi.study.config import SweepConfig
from benchmarks.common import emit_table, machine


def lowered_pair(config: SweepConfig, system: str) -> dict:
    """``{"init": Lowered, "advance": Lowered}`` of a fresh group of ``system``."""
    chunks = sweep._chunked_run(config, system, config.methods)
    mesh = multi_device.local_mesh()
    seeds = jnp.stack([jax.random.key(s) for s in range(config.seeds)])
    keys = multi_device.shard_batch(seeds, mesh)
    init = jax.jit(multi_device.sharded_vmap(chunks.init, mesh)).lower(keys)
    advance = sweep.chunk_program(chunks, mesh, config.chunk_iterations).lower(init.out_info[0])
    return {"init": init, "advance": advance}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--system", default="pendulum")
    parser.add_argument("--methods", default="random,bore-mlp")
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--out", help="append the machine line and table to this file")
    args = parser.parse_args(argv)
    jax.config.update("jax_enable_compilation_cache", False)
    config = SweepConfig(
        out="unused", methods=tuple(args.methods.split(",")), seeds=args.seeds, progress=False
    )
    seconds: dict[str, list[float]] = {"one after the other": [], "side by side": []}
    for r in range(args.rounds):
        order = list(seconds) if r % 2 == 0 else list(reversed(seconds))
        for mode in order:
            programs = lowered_pair(config, args.system)
            start = time.perf_counter()
            if mode == "side by side":
                compile_side_by_side(programs)
            else:
                for program in programs.values():
                    program.compile()
            seconds[mode].append(time.perf_counter() - start)
            print(f"round {r}: {mode} {seconds[mode][-1]:.2f} s", flush=True)
    line = machine()
    print(line)
    apart, together = seconds["one after the other"], seconds["side by side"]
    ratios = [t / a for a, t in zip(apart, together, strict=True)]
    rows = [
        "| system | methods | seeds | one after the other s | side by side s | ratio per round |",
        "|---|---|---|---|---|---|",
        f"| {args.system} | {args.methods} | {args.seeds} | "
        f"{', '.join(f'{s:.1f}' for s in apart)} | {', '.join(f'{s:.1f}' for s in together)} | "
        f"{', '.join(f'{q:.2f}' for q in ratios)} (median {statistics.median(ratios):.2f}) |",
    ]
    if args.out:
        with open(args.out, "a") as f:
            f.write(line + "\n\n")
    emit_table(rows, args.out)


if __name__ == "__main__":
    main()
