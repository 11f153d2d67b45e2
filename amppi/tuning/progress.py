"""How a run of Algorithm 3 reports itself: compiling first, then a bar of iterations.

One :class:`Progress` serves :func:`amppi.tune`, :func:`amppi.tune_host` and
``python -m experiments.sweep``. The run calls it with each finished iteration's index
and g (:func:`amppi.outer_loop.make_chunked_run`'s ``on_iteration``); it keeps the run time at
which every iteration finished (the sweep's ``elapsed_s`` column) and the best g seen.

The phases are shown apart: :meth:`Progress.compiling` writes one status line while XLA
compiles (no bar, so no ETA from a clock that includes compilation); :meth:`Progress.start`
opens the bar at the iterations already done (a resumed run's, the initial design's), so
its rate and ETA count only iterations run after it opened; :meth:`Progress.close` erases
the bar and writes one final line. The clock is injected (``clock``) so tests need no
real time.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from collections.abc import Callable, Iterator
from typing import IO, Any

import numpy as np

__all__ = ["Progress", "counted", "run_label"]


def counted(count: int, noun: str) -> str:
    """``"1 method"``, ``"2 methods"``: a count with its noun in the right number."""
    return f"{count} {noun}{'' if count == 1 else 's'}"


def run_label(system: str, methods: int, seeds: int, batch: int = 1) -> str:
    """The label of a run: ``"pendulum (2 methods x 1 seed)"``."""
    per = f", {batch} candidates per iteration" if batch > 1 else ""
    return f"{system} ({counted(methods, 'method')} x {counted(seeds, 'seed')}{per})"


class Progress:
    """The progress of one run of ``total`` iterations, reported on ``stream``.

    Attributes:
        finished: ``(total,)`` run seconds at which each iteration finished (NaN: not
            yet), summed over every process that worked on the run (compilation excluded).
        best_g: the largest finite g seen so far (``-inf``: none).
        evaluations, failed: the g values seen so far, and how many of them were not finite
            (shown on the bar and in the final line when any failed).
        compile_s: seconds spent in :meth:`compiling` blocks.
        guard: an object with ``beat()`` called on every finished iteration (a watchdog).
    """

    def __init__(
        self,
        total: int,
        label: str,
        enabled: bool = True,
        *,
        clock: Callable[[], float] = time.perf_counter,
        stream: IO[str] | None = None,
    ):
        self.total = total
        self.label = label
        self.enabled = enabled
        self.clock = clock
        self.stream = sys.stderr if stream is None else stream
        self.finished = np.full(total, np.nan)
        self.best_g = -math.inf
        self.evaluations = 0
        self.failed = 0
        self.compile_s = 0.0
        self.guard: Any = None
        self.bar: Any = None
        self.offset = 0.0
        self.start_time: float | None = None
        self.closed = False

    def _write(self, line: str) -> None:
        if self.enabled:
            print(line, file=self.stream, flush=True)

    @contextlib.contextmanager
    def compiling(self, what: str = "") -> Iterator[None]:
        """A block that compiles: a status line, its seconds added to :attr:`compile_s`
        and kept off the run clock."""
        self._write(f"{self.label}: compiling{f' {what}' if what else ''}")
        begun = self.clock()
        try:
            yield
        finally:
            spent = self.clock() - begun
            self.compile_s += spent
            if self.start_time is not None:
                self.start_time += spent

    def now(self) -> float:
        """Run seconds so far: the offset taken over, plus time since the clock started."""
        if self.start_time is None:
            return self.offset
        return self.offset + self.clock() - self.start_time

    def resume(self, finished: np.ndarray) -> None:
        """Take over the finish times of the iterations already done (a resumed run)."""
        done = len(finished)
        self.finished[:done] = finished
        self.offset = float(finished[-1]) if done else 0.0

    def run_clock(self) -> None:
        """Start (or go on with) the run clock, without a bar: the initial design runs."""
        if self.start_time is None:
            self.start_time = self.clock()

    def start(self) -> None:
        """Open the bar at the iterations done; its rate counts only those run from now."""
        self.run_clock()
        if self.enabled and self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(
                total=self.total,
                initial=self.done,
                desc=self.label,
                unit="it",
                leave=False,
                file=self.stream,
                mininterval=0,  # every finished iteration redrawn, however soon after the last
            )
            self._postfix()

    @property
    def done(self) -> int:
        """The iterations finished."""
        return int(np.sum(np.isfinite(self.finished)))

    def _failed_share(self) -> str:
        """``"N of M g failed (P %)"`` when any g was not finite, else ``""``."""
        if not self.failed:
            return ""
        share = 100 * self.failed / self.evaluations
        return f"{self.failed} of {self.evaluations} g failed ({share:.3g} %)"

    def _postfix(self) -> None:
        parts = [f"best g {self.best_g:.4g}"] if math.isfinite(self.best_g) else []
        parts += [self._failed_share()] if self.failed else []
        if self.bar is not None and parts:
            self.bar.set_postfix_str(", ".join(parts), refresh=False)

    def __call__(self, t: Any, g: Any = None) -> None:
        """Iterations ``t`` (any shape: batched over seeds) finished with values ``g``."""
        if self.guard is not None:
            self.guard.beat()
        if g is not None:
            values = np.asarray(g, dtype=float)
            finite = values[np.isfinite(values)]
            self.evaluations += values.size
            self.failed += values.size - finite.size
            if finite.size:
                self.best_g = max(self.best_g, float(finite.max()))
        now = self.now()
        new = 0
        for index in np.atleast_1d(np.asarray(t)).ravel().tolist():
            if np.isnan(self.finished[index]):
                self.finished[index] = now
                new += 1
        if self.bar is not None and new:
            self._postfix()
            self.bar.update(new)

    def close(self) -> str:
        """Erase the bar and write (and return) one final line; later calls write nothing."""
        if self.closed:
            return ""
        self.closed = True
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        best = f", best g {self.best_g:.6g}" if math.isfinite(self.best_g) else ""
        failed = f", {self._failed_share()}" if self.failed else ""
        line = (
            f"{self.label}: {self.done}/{self.total} iterations, run {self.now():.1f} s, "
            f"compile {self.compile_s:.1f} s{best}{failed}"
        )
        self._write(line)
        return line
