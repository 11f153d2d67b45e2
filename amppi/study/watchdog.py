"""Restart a sweep whose compiled run stops making progress.

jaxlib 0.10's CPU runtime can hang in a long scan: batched LAPACK kernels wait on XLA's
thread pool for chunks that no free thread runs (``docs/provenance.md``).
:mod:`amppi.workarounds.linalg` keeps amppi's own calls out of it; LAPACK calls made by
other code (MJX's, a user's) can still hang. A hung XLA call cannot be cancelled, but a
sweep resumes from its finished work, so the remedy is to start the process again:
:class:`StallWatchdog` notices that no chunk of iterations has finished for too long
while the computation sat idle, and :func:`restart_sweep` replaces the process with a
fresh ``python -m amppi.study.sweep`` on the same arguments.

What beats it: the sweep, after each compiled chunk (``--chunk-iterations``, one
iteration by default) returns: the chunk program holds no host callback, so that JAX's
persistent cache can keep it, and the time between beats is a chunk's (and its
checkpoint's).

What "idle" measures: the CPU time of the threads that run the computation, read per
thread from ``/proc/self/task`` (:class:`ComputeCPUTime`): the thread that calls the
compiled run and XLA's thread pools (TSL names their threads ``tf_<pool>``, e.g.
``tf_XLAEigen``). The process's other threads (progress bars, Ray, the persistent
cache's writers, a user's own threads) do not count, so a hung run is restarted even
while they keep spending CPU. Where ``/proc`` cannot be read (macOS), the whole
process's CPU time stands in.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

__all__ = ["MAX_RESTARTS", "RESTARTS_ENV", "ComputeCPUTime", "StallWatchdog", "restart_sweep"]

#: The environment variable counting a sweep's restarts.
RESTARTS_ENV = "AMPPI_SWEEP_RESTARTS"
#: How often a stalled sweep restarts itself before it gives up.
MAX_RESTARTS = 3
XLA_THREAD_PREFIX = "tf_"  # TSL thread pools name their threads tf_<pool name>


class ComputeCPUTime:
    """CPU seconds spent so far by the computing threads of this process.

    Those are the thread ``caller`` (a native thread id; the one that will block in
    the compiled call) and every thread whose name starts with ``tf_`` (XLA's pools).

    Args:
        caller: native id of the calling thread (default: the thread that builds this).
        tasks: the per-thread folder (``/proc/self/task``; a test passes its own).
    """

    def __init__(self, caller: int | None = None, tasks: Path = Path("/proc/self/task")):
        self.caller = threading.get_native_id() if caller is None else caller
        self.tasks = tasks
        self.ticks = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100

    def __call__(self) -> float:
        try:
            threads = list(self.tasks.iterdir())
        except OSError:
            return time.process_time()
        total = 0
        for thread in threads:
            try:
                if thread.name != str(self.caller):
                    if not (thread / "comm").read_text().startswith(XLA_THREAD_PREFIX):
                        continue
                fields = (thread / "stat").read_text().rsplit(")", 1)[1].split()
            except (OSError, IndexError):
                continue  # the thread ended while we read it
            total += int(fields[11]) + int(fields[12])  # utime, stime (proc(5) fields 14, 15)
        return total / self.ticks


class StallWatchdog:
    """Calls ``on_stall(seconds)`` once if no :meth:`beat` (a finished chunk) comes for
    too long, idly.

    Too long is ``max(timeout_s, 10 x the longest wait between beats so far)``, so a
    system whose chunks take minutes is not mistaken for a hung one. A wait is a
    gap's wall time less the CPU time computed in it: a GPU iteration is all wait, a
    CPU iteration or a compilation almost none. (Whole gaps counted, the compilation
    before the first beat lifted the limit to 10x the compile time: a restarted CPU
    sweep that hung after its first iterations waited over 10 minutes, not
    ``timeout_s``. Busy gaps need no allowance: they are never idle.) Idly: the
    computing threads used less than a tenth of that wall time in CPU time (the hang
    leaves every one asleep), so a slow CPU run that is computing is never restarted.
    A GPU run waits with little CPU time, so there the wall-time limit alone decides.

    The decision is :meth:`stalled` and :meth:`poll`, both pure in the two injected
    clocks; :meth:`start` only runs :meth:`poll` on a background thread once a second.

    Args:
        timeout_s: the least wall time without a beat that counts as a stall.
        on_stall: called with the idle wall seconds, at most once.
        clock: wall time in seconds (monotonic).
        cpu_clock: CPU seconds of the computation (default :class:`ComputeCPUTime`
            of the thread that builds the watchdog).
    """

    def __init__(
        self,
        timeout_s: float,
        on_stall: Callable[[float], None],
        clock: Callable[[], float] = time.monotonic,
        cpu_clock: Callable[[], float] | None = None,
    ):
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be > 0, got {timeout_s!r}")
        self.timeout_s = timeout_s
        self.on_stall = on_stall
        self.clock = clock
        self.cpu_clock = ComputeCPUTime() if cpu_clock is None else cpu_clock
        self.longest_wait = 0.0
        self.last = clock()
        self.last_cpu = self.cpu_clock()
        self.fired = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="stall-watchdog", daemon=True)

    def limit(self) -> float:
        """Seconds without a finished chunk after which the run counts as stalled."""
        return max(self.timeout_s, 10.0 * self.longest_wait)

    def beat(self) -> None:
        """A chunk of iterations finished: the stall clock starts again."""
        now, cpu = self.clock(), self.cpu_clock()
        wait = (now - self.last) - (cpu - self.last_cpu)
        self.longest_wait = max(self.longest_wait, wait)
        self.last, self.last_cpu = now, cpu

    def stalled(self) -> float | None:
        """The idle wall seconds if the run counts as stuck now, else ``None``."""
        idle = self.clock() - self.last
        busy = self.cpu_clock() - self.last_cpu
        return idle if idle > self.limit() and busy < 0.1 * idle else None

    def poll(self) -> bool:
        """Call ``on_stall`` if the run is stuck and it has not been called yet."""
        if self.fired:
            return False
        idle = self.stalled()
        if idle is None:
            return False
        self.fired = True
        self.on_stall(idle)
        return True

    def start(self) -> StallWatchdog:
        """Watch from now on, on a background thread; returns the watchdog."""
        self.last, self.last_cpu = self.clock(), self.cpu_clock()
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop watching."""
        self._stop.set()

    def _watch(self) -> None:
        while not self._stop.wait(min(1.0, self.timeout_s / 10)) and not self.poll():
            pass


def restart_sweep(argv: Sequence[str], idle_s: float) -> None:
    """Replace this process by ``python -m amppi.study.sweep *argv`` (at most 3 times)."""
    restarts = int(os.environ.get(RESTARTS_ENV, "0"))
    print(
        f"\nno chunk of iterations finished in {idle_s:.0f} s: the compiled run is stuck "
        f"(see amppi/study/watchdog.py; if its chunks are only slow, pass a larger "
        f"--stall-timeout, a smaller --chunk-iterations, or --stall-timeout 0); ",
        end="",
        file=sys.stderr,
    )
    if restarts >= MAX_RESTARTS:
        print(f"giving up after {restarts} restarts; rerun to resume", file=sys.stderr)
        sys.stderr.flush()
        os._exit(75)
    print(f"restarting the sweep ({restarts + 1} of {MAX_RESTARTS})", file=sys.stderr)
    sys.stdout.flush()
    sys.stderr.flush()
    os.environ[RESTARTS_ENV] = str(restarts + 1)
    os.execv(sys.executable, [sys.executable, "-m", "amppi.study.sweep", *argv])
