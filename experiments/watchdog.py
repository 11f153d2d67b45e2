"""Restart a sweep whose compiled run stops making progress.

jaxlib 0.10.2's CPU runtime sometimes never returns from a long scan of while loops:
in about half of the 50-iteration, 7-method pendulum sweeps on the 2-core VM, at a
random iteration, with every XLA thread idle on a futex (gdb; a lost wake-up inside
``CpuPjRtRawLoadedExecutable::Execute``). Neither synchronous dispatch nor
single-threaded Eigen avoided it. A hung XLA call cannot be cancelled, but a sweep
resumes from its finished cells and a group's rows depend only on its seeds, so the
remedy is to start the process again: :class:`StallWatchdog` notices that no
iteration has finished for too long while the process sat idle, and
:func:`restart_sweep` replaces the process
with a fresh ``python -m experiments.sweep`` on the same arguments.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Callable, Sequence

__all__ = ["RESTARTS_ENV", "MAX_RESTARTS", "StallWatchdog", "restart_sweep"]

RESTARTS_ENV = "AMPPI_SWEEP_RESTARTS"
MAX_RESTARTS = 3


class StallWatchdog:
    """Calls ``on_stall(seconds)`` once if no :meth:`beat` comes for too long, idly.

    Too long is ``max(timeout_s, 10 x the longest gap between beats so far)``, so a
    system whose iterations take minutes is not mistaken for a hung one. Idly: the
    process used less than a tenth of that wall time in CPU time (the hang leaves every
    thread asleep), so a slow CPU run that is computing is never restarted. A GPU run
    waits with little CPU time, so there the wall-time limit alone decides.
    """

    def __init__(
        self,
        timeout_s: float,
        on_stall: Callable[[float], None],
        clock: Callable[[], float] = time.monotonic,
        cpu_clock: Callable[[], float] = time.process_time,
    ):
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be > 0, got {timeout_s!r}")
        self.timeout_s = timeout_s
        self.on_stall = on_stall
        self.clock = clock
        self.cpu_clock = cpu_clock
        self.longest_gap = 0.0
        self.last = clock()
        self.last_cpu = cpu_clock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="stall-watchdog", daemon=True)

    def limit(self) -> float:
        return max(self.timeout_s, 10.0 * self.longest_gap)

    def beat(self) -> None:
        now = self.clock()
        self.longest_gap = max(self.longest_gap, now - self.last)
        self.last, self.last_cpu = now, self.cpu_clock()

    def stalled(self) -> float | None:
        """The idle wall seconds if the run counts as stuck now, else ``None``."""
        idle = self.clock() - self.last
        busy = self.cpu_clock() - self.last_cpu
        return idle if idle > self.limit() and busy < 0.1 * idle else None

    def start(self) -> StallWatchdog:
        self.last, self.last_cpu = self.clock(), self.cpu_clock()
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()

    def _watch(self) -> None:
        while not self._stop.wait(min(1.0, self.timeout_s / 10)):
            idle = self.stalled()
            if idle is not None:
                self.on_stall(idle)
                return


def restart_sweep(argv: Sequence[str], idle_s: float) -> None:
    """Replace this process by ``python -m experiments.sweep *argv`` (at most 3 times)."""
    restarts = int(os.environ.get(RESTARTS_ENV, "0"))
    print(
        f"\nno iteration finished in {idle_s:.0f} s: the compiled run is stuck "
        f"(see experiments/watchdog.py; if its iterations are only slow, pass a larger "
        f"--stall-timeout, or 0); ",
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
    os.execv(sys.executable, [sys.executable, "-m", "experiments.sweep", *argv])
