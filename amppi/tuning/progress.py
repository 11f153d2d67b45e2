"""How a run of Algorithm 3 reports itself: compiling first, then a bar of iterations.

One :class:`Progress` serves :func:`amppi.tune`, :func:`amppi.tune_host` and
``python -m experiments.sweep``. The run calls it with each finished iteration's index
and g (:func:`amppi.outer_loop.make_chunked_run`'s ``on_iteration``), and with the
evaluations' non-finite rollout counts where they are on the host (after each chunk); it
keeps the run time at which every iteration finished (the sweep's ``elapsed_s`` column),
the best g seen and each method's failed evaluations (:func:`failures`, the count the
sweep's closing summary, :mod:`amppi.study.outcome`, makes too).

The phases are shown apart: :meth:`Progress.compiling` writes one status line while XLA
compiles (no bar, so no ETA from a clock that includes compilation); :meth:`Progress.start`
opens the bar at the iterations already done (a resumed run's, the initial design's), so
its rate and ETA count only iterations run after it opened; :meth:`Progress.close` erases
the bar and writes one final line. The clock is injected (``clock``) so tests need no
real time.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from typing import IO, Any

import numpy as np

__all__ = [
    "Failures",
    "Progress",
    "counted",
    "failure_text",
    "failures",
    "percent",
    "run_label",
]

#: The most methods the progress line names in each of its failure parts (the rest are
#: counted: ``"+2 more"``), so that the line stays short.
NAMED_METHODS = 3


def counted(count: int, noun: str) -> str:
    """``"1 method"``, ``"2 methods"``: a count with its noun in the right number."""
    return f"{count} {noun}{'' if count == 1 else 's'}"


def run_label(system: str, methods: int, seeds: int, batch: int = 1) -> str:
    """The label of a run: ``"pendulum (2 methods x 1 seed)"``."""
    per = f", {batch} candidates per iteration" if batch > 1 else ""
    return f"{system} ({counted(methods, 'method')} x {counted(seeds, 'seed')}{per})"


def percent(count: int, total: int) -> str:
    """``"7.5 %"``: ``count`` as a share of ``total`` (3 significant digits)."""
    return f"{100 * count / total:.3g} %"


@dataclasses.dataclass(frozen=True)
class Failures:
    """The failed evaluations among some evaluations of g (:func:`failures`).

    Attributes:
        evaluations: the values of g.
        failed: those not finite.
        counted: the evaluations whose non-finite rollouts were counted (a host-side g's,
            ``-1``, are not).
        rollouts: the non-finite rollouts of those, summed (each evaluation runs K x n_e
            x n_s rollouts).
    """

    evaluations: int = 0
    failed: int = 0
    counted: int = 0
    rollouts: int = 0

    def __add__(self, other: Failures) -> Failures:
        return Failures(*(a + b for a, b in zip(self.counts(), other.counts(), strict=True)))

    def counts(self) -> tuple[int, int, int, int]:
        """``(evaluations, failed, counted, rollouts)``."""
        return self.evaluations, self.failed, self.counted, self.rollouts


def failures(g: Any = None, nonfinite_rollouts: Any = None) -> Failures:
    """The failed evaluations among values ``g`` and rollout counts ``nonfinite_rollouts``.

    The one count of failed evaluations: the progress line's (:class:`Progress`) and the
    sweep's warnings and closing summary (:mod:`amppi.study.outcome`).

    Args:
        g: values of g, any shape (``None``: none); a non-finite one failed.
        nonfinite_rollouts: the non-finite rollouts of evaluations, any shape (``None``:
            none); a negative count (a host-side g's ``-1``) was not counted.
    """
    values = np.asarray([] if g is None else g, dtype=float)
    counts = np.asarray([] if nonfinite_rollouts is None else nonfinite_rollouts, dtype=np.int64)
    known = counts[counts >= 0]
    return Failures(
        evaluations=int(values.size),
        failed=int(values.size - np.count_nonzero(np.isfinite(values))),
        counted=int(known.size),
        rollouts=int(known.sum()),
    )


def _named(parts: list[str]) -> str:
    """``parts`` joined, at most :data:`NAMED_METHODS` of them, the rest ``"+N more"``."""
    shown, rest = parts[:NAMED_METHODS], len(parts) - NAMED_METHODS
    return ", ".join(shown + ([f"+{rest} more"] if rest > 0 else []))


def failure_text(per_method: dict[str, Failures], rollouts_per_evaluation: int | None) -> str:
    """The methods' failed evaluations in a few words, ``""`` where none failed.

    ``"failed g: bore-mlp 3/40 (7.5 %), tpe 1/40 (2.5 %); non-finite rollouts: bore-mlp
    0.469 %"``: each part names only the methods with a failure (at most
    :data:`NAMED_METHODS`, then ``"+N more"``): its non-finite g of its values of g, and
    its non-finite rollouts as a share of those behind its counted evaluations
    (``rollouts_per_evaluation``, K x n_e x n_s, each), or as a count where that is
    ``None``. A method named ``""`` (the run's methods unknown) is shown without a name:
    ``"failed g: 1/6 (16.7 %)"``.
    """

    def name(method: str) -> str:
        return f"{method} " if method else ""

    g = [
        f"{name(m)}{f.failed}/{f.evaluations} ({percent(f.failed, f.evaluations)})"
        for m, f in per_method.items()
        if f.failed
    ]
    rollouts = [
        f"{name(m)}{percent(f.rollouts, f.counted * rollouts_per_evaluation)}"
        if rollouts_per_evaluation
        else f"{name(m)}{f.rollouts}"
        for m, f in per_method.items()
        if f.rollouts
    ]
    parts = [f"failed g: {_named(g)}"] if g else []
    parts += [f"non-finite rollouts: {_named(rollouts)}"] if rollouts else []
    return "; ".join(parts)


class Progress:
    """The progress of one run of ``total`` iterations, reported on ``stream``.

    Attributes:
        finished: ``(total,)`` run seconds at which each iteration finished (NaN: not
            yet), summed over every process that worked on the run (compilation excluded).
        best_g: the largest finite g seen so far (``-inf``: none).
        methods: the run's methods, in the order of g's method axis (``()``: unknown).
        rollouts_per_evaluation: K x n_e x n_s, the rollouts behind one evaluation, for
            the share of non-finite ones (``None``: their count is shown).
        per_method: each method's :class:`Failures` so far (one entry ``""`` where the
            methods are unknown), shown on the bar and in the final line when any failed
            (:func:`failure_text`).
        compile_s: seconds spent in :meth:`compiling` blocks.
        guard: an object with ``beat()`` called on every finished iteration (a watchdog).
    """

    def __init__(
        self,
        total: int,
        label: str,
        enabled: bool = True,
        *,
        methods: Sequence[str] = (),
        rollouts_per_evaluation: int | None = None,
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
        self.methods = tuple(methods)
        self.rollouts_per_evaluation = rollouts_per_evaluation
        self.per_method = {m: Failures() for m in self.methods or ("",)}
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

    @property
    def evaluations(self) -> int:
        """The values of g counted so far, every method's."""
        return sum(f.evaluations for f in self.per_method.values())

    @property
    def failed(self) -> int:
        """Those of :attr:`evaluations` that were not finite."""
        return sum(f.failed for f in self.per_method.values())

    def failure_text(self) -> str:
        """The failed evaluations so far, per method (:func:`failure_text`); ``""``: none."""
        return failure_text(self.per_method, self.rollouts_per_evaluation)

    def _postfix(self, refresh: bool = False) -> None:
        parts = [f"best g {self.best_g:.4g}"] if math.isfinite(self.best_g) else []
        parts += [text] if (text := self.failure_text()) else []
        if self.bar is not None and parts:
            self.bar.set_postfix_str(", ".join(parts), refresh=refresh)

    def _count(self, g: Any, rollouts: Any, shared: bool) -> None:
        """Add the failures of ``g`` and ``rollouts`` to :attr:`per_method`."""
        if not self.methods or shared:  # every method's (or the unnamed one's) alike
            found = failures(g, rollouts)
            self.per_method = {m: f + found for m, f in self.per_method.items()}
            return
        arrays = [None if a is None else np.asarray(a) for a in (g, rollouts)]
        for a in arrays:
            if a is not None and (a.ndim < 2 or a.shape[-2] != len(self.methods)):
                raise ValueError(
                    f"expected values shaped (..., {len(self.methods)} methods, rows), got "
                    f"{a.shape}"
                )
        for m, method in enumerate(self.methods):
            found = failures(*(None if a is None else a[..., m, :] for a in arrays))
            self.per_method[method] += found

    def __call__(
        self, t: Any, g: Any = None, rollouts: Any = None, *, shared: bool = False
    ) -> None:
        """Iterations ``t`` (any shape: batched over seeds) finished with values ``g``.

        Args:
            t: the iterations that finished (none: ``np.zeros(0, int)``, values only).
            g: their values of g (``None``: none); with :attr:`methods`, shaped
                ``(..., methods, rows)``.
            rollouts: the non-finite rollouts of evaluations (``None``: not on the host
                here; a chunk's come with the chunk), shaped as ``g``; counted apart
                from ``g``, so they may come later than their values.
            shared: ``g`` and ``rollouts`` are every method's alike (the initial design),
                any shape: counted once for each method.
        """
        if self.guard is not None:
            self.guard.beat()
        self._count(g, rollouts, shared)
        if g is not None:
            values = np.asarray(g, dtype=float)
            finite = values[np.isfinite(values)]
            if finite.size:
                self.best_g = max(self.best_g, float(finite.max()))
        now = self.now()
        new = 0
        for index in np.atleast_1d(np.asarray(t)).ravel().tolist():
            if np.isnan(self.finished[index]):
                self.finished[index] = now
                new += 1
        if self.bar is not None and (new or g is not None or rollouts is not None):
            self._postfix(refresh=not new)  # values alone (a chunk's rollouts): redrawn now
            if new:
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
        failed = f", {text}" if (text := self.failure_text()) else ""
        line = (
            f"{self.label}: {self.done}/{self.total} iterations, run {self.now():.1f} s, "
            f"compile {self.compile_s:.1f} s{best}{failed}"
        )
        self._write(line)
        return line
