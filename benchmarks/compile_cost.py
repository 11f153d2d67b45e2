"""Every program a small tuning run compiles: its compile seconds cold and with the
persistent cache warm, and whether a second call of the same shapes compiles it again.

Run from the repository root::

    .venv/bin/python -m benchmarks.compile_cost \\
        --out benchmarks/results/compile_cost/compile_cost.md

The workloads (``--size``): ``amppi.tune`` on the pendulum (a few methods, 2 seeds, few
iterations, 2 episodes per g: a tiny sweep's run) and ``amppi.optim.minimize`` on a small
synthetic function with a GP method and BORE. Each is called twice in one process with
the same arguments; whatever the second call compiles is a recompile. The whole sequence
runs in two fresh processes sharing one persistent compilation cache in a new temporary
folder: *cold* (the cache empty) and *warm* (the cache as the cold process left it).

A program is named by JAX's module name (``jit(f)``) and identified by its persistent
cache key (a hash of its HLO and compile options), so two programs of one name but other
shapes or static arguments are two rows. Compilations are read from JAX's own records:
``jax_log_compiles`` and ``jax_explain_cache_misses`` (the ``logging`` records of
``jax._src``) and ``jax.monitoring``'s durations (lowering to MLIR, XLA's compile). The
cache writes what took at least ``--cache-min-seconds`` to compile (the sweep's 1 s by
default), so a program under that compiles again when warm.

Columns: *compiles*: XLA compilations of the program in the first call (more than 1:
the same program compiled again within one call); *trace s*, *lower s* and *XLA s*:
seconds to trace its function to a jaxpr, to lower that to MLIR and to compile it (summed
over its compilations; warm, XLA s is the cache read where the cache served it); *warm
cache*: whether the warm process read it from the persistent cache, and if not why the
cache did not keep it; *2nd call*: its compilations in the second call with the same
arguments (0 is right). The summary's *trace s* is every trace of the call (those of
``jax.eval_shape`` and of programs not compiled included) and its *compile s* lowering
and XLA; *call s* is the call's wall time. Programs under ``--min-seconds`` cold (trace,
lowering and XLA), compiled once, are summed in one row per workload. The machine is
printed first; the tables go to stdout and to ``--out``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: The workloads' sizes. ``smoke``: the smallest that runs every workload (CI).
SIZES: dict[str, dict] = {
    "smoke": dict(
        tune_methods=("random",),
        tune=dict(
            seeds=2,
            iterations=2,
            num_initial=1,
            num_episodes=2,
            num_samples=8,
            horizon=4,
            episode_length=4,
        ),
        minimize_methods=("random",),
        minimize=dict(budget=4),
    ),
    "tiny": dict(
        tune_methods=("random", "tpe", "bore-mlp"),
        tune=dict(seeds=2, iterations=8, num_episodes=2),
        minimize_methods=("gp-homo", "bore-mlp"),
        minimize=dict(budget=20),
    ),
}


def _quadratic(x):
    """The synthetic function ``minimize`` works on: a 3-d bowl, its minimum at 0.3."""
    import numpy as np

    return float(np.sum((np.asarray(x) - 0.3) ** 2))


def workloads(size: str) -> list[tuple[str, object]]:
    """``(label, call)`` per workload of ``size`` (:data:`SIZES`), in run order."""
    import amppi
    from amppi.optim import minimize

    spec = SIZES[size]
    methods = spec["tune_methods"]
    runs = [
        (
            f"tune pendulum {','.join(methods)}",
            lambda: amppi.tune("pendulum", methods, progress=False, **spec["tune"]),
        )
    ]
    for method in spec["minimize_methods"]:
        runs.append(
            (
                f"minimize {method}",
                lambda m=method: minimize(_quadratic, [(0.0, 1.0)] * 3, m, **spec["minimize"]),
            )
        )
    return runs


def _module_name(program: str) -> str:
    """The compiler's module name of JAX's program name: ``jit(_f)`` -> ``jit__f``."""
    return re.sub(r"[^0-9A-Za-z_.-]", "_", program).rstrip("_")


@dataclass
class Compile:
    """One compilation of one program, as JAX recorded it."""

    program: str
    key: str = ""  # the persistent cache key: one per distinct program
    trace_s: float = 0.0
    lower_s: float = 0.0
    xla_s: float = 0.0
    cache_hit: bool = False
    not_written: str = ""  # why the cache did not keep it: "host callback", "< N s"


@dataclass
class Phase:
    """What one call of one workload compiled, and its wall seconds."""

    workload: str
    call: int
    wall_s: float = 0.0
    trace_s: float = 0.0  # every trace of the call, the ones not lowered included
    compiles: list[Compile] = field(default_factory=list)
    retrace_reasons: list[str] = field(default_factory=list)


class Recorder(logging.Handler):
    """Collects the compilations JAX records into the current :class:`Phase`."""

    def __init__(self):
        super().__init__(logging.DEBUG)
        self.phase: Phase | None = None
        self.traced: dict[str, float] = {}  # function name -> trace seconds not yet lowered

    def _pending(self, program: str) -> Compile | None:
        """The latest compilation of ``program`` (JAX's name, ``jit(f)``, or the
        compiler's module name, ``jit_f``) not yet compiled by XLA; else the latest
        compilation not yet compiled."""
        if self.phase is None:
            return None
        pending = [entry for entry in self.phase.compiles if not entry.xla_s]
        for entry in reversed(pending):
            if program in (entry.program, _module_name(entry.program)):
                return entry
        return pending[-1] if pending else None

    def emit(self, record: logging.LogRecord) -> None:
        if self.phase is None:
            return
        args = record.args if isinstance(record.args, tuple) else ()
        message = str(record.msg)
        if message.startswith("Compiling %s with global shapes"):
            program = str(args[0])
            function = program.partition("(")[2].rpartition(")")[0]
            self.phase.compiles.append(
                Compile(program=program, trace_s=self.traced.pop(function, 0.0))
            )
        elif message.startswith(("Persistent compilation cache hit", "PERSISTENT COMP")):
            entry = self._pending(str(args[0]))
            if entry is not None:
                entry.key = str(args[1])
                entry.cache_hit = message.startswith("Persistent")
        elif message.startswith("Not writing persistent cache entry for"):
            entry = self._latest(str(args[0]))
            if entry is not None:
                entry.not_written = (
                    "host callback" if "host callbacks" in message else f"< {args[1]:g} s"
                )
        elif "TRACING CACHE MISS" in message:
            with contextlib.suppress(Exception):
                self.phase.retrace_reasons.append(record.getMessage()[:400])

    def _latest(self, module: str) -> Compile | None:
        """The latest compilation of ``module`` (written after XLA compiled it)."""
        for entry in reversed(self.phase.compiles if self.phase else []):
            if module in (entry.program, _module_name(entry.program)):
                return entry
        return None

    def on_duration(self, event: str, duration: float, **kwargs) -> None:
        if self.phase is None or "fun_name" not in kwargs:
            return
        if event == "/jax/core/compile/jaxpr_trace_duration":
            self.phase.trace_s += duration
            name = str(kwargs["fun_name"])
            self.traced[name] = self.traced.get(name, 0.0) + duration
            return
        entry = self._pending(str(kwargs["fun_name"]))
        if entry is None:
            return
        if event == "/jax/core/compile/jaxpr_to_mlir_module_duration":
            entry.lower_s += duration
        elif event == "/jax/core/compile/backend_compile_duration":
            entry.xla_s = max(duration, 1e-9)


def record_run(size: str, cache_dir: str, cache_min_seconds: float) -> list[Phase]:
    """Run the workloads of ``size`` twice each in this process, with JAX's persistent
    cache in ``cache_dir``, and return what each call compiled."""
    from amppi.workarounds import xla_flags

    xla_flags.configure()
    import jax
    from jax import monitoring

    jax.config.update("jax_compilation_cache_dir", cache_dir)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", cache_min_seconds)
    jax.config.update("jax_log_compiles", True)
    jax.config.update("jax_explain_cache_misses", True)
    recorder = Recorder()
    logger = logging.getLogger("jax")
    logger.addHandler(recorder)
    logger.setLevel(logging.DEBUG)
    logger.propagate = False  # the records are ours to read, not to print
    monitoring.register_event_duration_secs_listener(recorder.on_duration)
    phases = []
    for label, call in workloads(size):
        for attempt in (1, 2):
            recorder.phase = phase = Phase(label, attempt)
            recorder.traced.clear()
            start = time.perf_counter()
            with contextlib.redirect_stdout(sys.stderr):
                call()
            phase.wall_s = time.perf_counter() - start
            recorder.phase = None
            phases.append(phase)
    return phases


def _child(size: str, cache_dir: str, cache_min_seconds: float) -> list[dict]:
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "benchmarks.compile_cost",
            "--size",
            size,
            "--cache-min-seconds",
            str(cache_min_seconds),
            "--child",
            cache_dir,
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    if done.returncode != 0:
        raise RuntimeError(f"the measuring process failed:\n{done.stderr[-4000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def _by_program(compiles: list[dict]) -> dict[tuple[str, str], list[dict]]:
    out: dict[tuple[str, str], list[dict]] = {}
    for c in compiles:
        out.setdefault((c["program"], c["key"]), []).append(c)
    return out


def _seconds(compiles: list[dict], *parts: str) -> float:
    return sum(c[part] for c in compiles for part in parts)


def tables(cold: list[dict], warm: list[dict], min_seconds: float) -> list[str]:
    """The markdown lines: a summary row per workload, then one row per program."""
    summary = [
        "| workload | programs | trace s cold / warm | compile s cold / warm "
        "| 2nd call compiles | call s cold, 1st / 2nd | call s warm, 1st |",
        "|---|---|---|---|---|---|---|",
    ]
    lines = [
        "| workload | program | compiles | trace s | lower s | XLA s cold | warm cache "
        "| XLA s warm | 2nd call |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    recompiled: list[str] = []
    for i in range(0, len(cold), 2):
        first, second, warm_first = cold[i], cold[i + 1], warm[i]
        name = first["workload"]
        programs = _by_program(first["compiles"])
        warm_programs = _by_program(warm_first["compiles"])
        again = _by_program(second["compiles"])
        small = {"count": 0, "trace": 0.0, "lower": 0.0, "xla": 0.0, "warm": 0.0}
        rows = sorted(programs.items(), key=lambda kv: -_seconds(kv[1], "xla_s"))
        for (program, key), entries in rows:
            trace, lower, xla = (_seconds(entries, k) for k in ("trace_s", "lower_s", "xla_s"))
            warm_entries = warm_programs.get((program, key), [])
            warm_xla = _seconds(warm_entries, "xla_s")
            hit = bool(warm_entries) and all(c["cache_hit"] for c in warm_entries)
            why = next((c["not_written"] for c in entries if c["not_written"]), "")
            cache = "hit" if hit else f"miss ({why})" if why else "miss"
            second_count = len(again.get((program, key), []))
            large = trace + lower + xla >= min_seconds
            if second_count or (len(entries) > 1 and large):
                recompiled.append(
                    f"- {name}: `{program}` compiled {len(entries)}x in the first call, "
                    f"{second_count}x in the second"
                )
            if not large and not second_count and len(entries) == 1:
                small["count"] += 1
                for part, value in zip(
                    ("trace", "lower", "xla", "warm"), (trace, lower, xla, warm_xla), strict=True
                ):
                    small[part] += value
                continue
            lines.append(
                f"| {name} | `{program}` | {len(entries)} | {trace:.2f} | {lower:.2f} "
                f"| {xla:.2f} | {cache} | {warm_xla:.2f} | {second_count} |"
            )
        if small["count"]:
            lines.append(
                f"| {name} | {small['count']} programs under {min_seconds:g} s "
                f"| {small['count']} | {small['trace']:.2f} | {small['lower']:.2f} "
                f"| {small['xla']:.2f} | - | {small['warm']:.2f} | 0 |"
            )
        for program, key in again:
            if (program, key) not in programs:
                recompiled.append(f"- {name}: `{program}` compiled only in the second call")
        compile_cold = _seconds(first["compiles"], "lower_s", "xla_s")
        compile_warm = _seconds(warm_first["compiles"], "lower_s", "xla_s")
        summary.append(
            f"| {name} | {len(programs)} | {first['trace_s']:.2f} / {warm_first['trace_s']:.2f} "
            f"| {compile_cold:.2f} / {compile_warm:.2f} | {len(second['compiles'])} "
            f"| {first['wall_s']:.2f} / {second['wall_s']:.2f} | {warm_first['wall_s']:.2f} |"
        )
    out = [*summary, "", *lines]
    if recompiled:
        out += ["", "Compiled more than once for the same program:", *recompiled]
        reasons = [r for phase in cold[1::2] for r in phase["retrace_reasons"]]
        if reasons:
            out += ["", "JAX's reasons for retracing in the second calls:"]
            out += [f"- {r.splitlines()[0]}" for r in dict.fromkeys(reasons)][:20]
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", choices=sorted(SIZES), default="tiny")
    parser.add_argument(
        "--cache-min-seconds",
        type=float,
        default=1.0,
        help="jax_persistent_cache_min_compile_time_secs (the sweep's: %(default)s)",
    )
    parser.add_argument(
        "--min-seconds",
        type=float,
        default=0.1,
        help="programs that take less to lower and compile cold are summed in one row",
    )
    parser.add_argument("--out", help="also append the tables to this file")
    parser.add_argument("--child", metavar="CACHE_DIR", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        phases = record_run(args.size, args.child, args.cache_min_seconds)
        print(json.dumps([asdict(p) for p in phases]))
        return

    from benchmarks.common import emit_table, machine

    print(machine(f"compile_cost --size {args.size}"))
    with tempfile.TemporaryDirectory(prefix="amppi-compile-cache-") as cache:
        cold = _child(args.size, cache, args.cache_min_seconds)
        warm = _child(args.size, cache, args.cache_min_seconds)
    heading = (
        f"compile_cost --size {args.size}, persistent cache min "
        f"{args.cache_min_seconds:g} s; cold: empty cache, warm: a new process on the "
        "cache the cold one left"
    )
    emit_table([heading, "", *tables(cold, warm, args.min_seconds)], args.out)


if __name__ == "__main__":
    main()
