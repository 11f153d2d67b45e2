"""Latency of one batched MJX physics step: the number that sets an MJX sweep's wall time.

An MPPI episode runs ``episode_length x (T + 1) x substeps`` physics steps one after the
other, so a sweep iteration costs that depth times the latency of one batched step,
whatever the batch (on a GPU a step is hundreds of small kernels). This prints the
milliseconds of one physics step of ``vmap(mjx.step)`` for each system and batch
(``depth`` steps in one ``fori_loop``, median of ``--repeats`` calls after a warm-up).

Run it once per ``XLA_FLAGS`` setting to compare, e.g. CUDA-graph command buffers for
while loops (``--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL``):

    python -m benchmarks.mjx_latency --systems half_cheetah,fetch_reach --batches 1,2100
"""

from __future__ import annotations

import argparse
import os
import time

from amppi.workarounds import xla_flags

xla_flags.configure()

import jax  # noqa: E402

from amppi import envs  # noqa: E402
from amppi.envs import mjx_common  # noqa: E402
from benchmarks.mjx_systems import moving_states, physics, start_state, time_calls  # noqa: E402


def step_ms(system: str, batches, depth: int, repeats: int):
    """Yield (batch, ms per physics step, compile s) of ``vmap(mjx.step)``, ``depth`` deep."""
    task = envs.make(system, impl="jax")  # MJX-JAX, whatever the backend
    mj_model, _ = physics(system)
    model = mjx_common.put_model(mj_model)
    state, _ = start_state(task)
    for batch in batches:
        yield (batch, *_time_batch(model, moving_states(task, state, batch), depth, repeats))


def _time_batch(model, states, depth: int, repeats: int) -> tuple[float, float]:

    @jax.jit
    def run(states):
        return jax.vmap(lambda d: mjx_common.substeps(model, d, depth))(states)

    start = time.perf_counter()
    compiled = run.lower(states).compile()
    compile_s = time.perf_counter() - start
    return 1e3 * time_calls(compiled, (states,), repeats) / depth, compile_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--systems", default="half_cheetah,fetch_reach")
    parser.add_argument("--batches", default="1,2100")
    parser.add_argument("--depth", type=int, default=100, help="physics steps per timed call")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    flags = os.environ.get("XLA_FLAGS", "")
    print(f"device {jax.devices()}; jax {jax.__version__}; XLA_FLAGS={flags!r}")
    print("| system | batch | ms per physics step | compile s |\n|---|---|---|---|")
    batches = [int(b) for b in args.batches.split(",")]
    for system in args.systems.split(","):
        for batch, ms, compile_s in step_ms(system, batches, args.depth, args.repeats):
            print(f"| {system} | {batch} | {ms:.3f} | {compile_s:.1f} |", flush=True)


if __name__ == "__main__":
    main()
