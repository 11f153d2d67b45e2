"""How a sweep stops between chunks: ``--time-budget``, SIGINT and SIGTERM.

A stop is taken only at a safe point (before a group, before each chunk after the last
one's checkpoint, before the outputs), so every file on disk is whole and a rerun of the
same command resumes.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import time

__all__ = ["Budget", "Interrupted", "StopRequest", "TimeBudgetReached", "stop_on_signals"]


class TimeBudgetReached(Exception):
    """The sweep stopped between chunks: the next one would have crossed ``--time-budget``."""


class Interrupted(Exception):
    """A SIGINT or SIGTERM stopped the sweep at a safe point (every checkpoint and cell
    on disk whole); ``signum`` is the signal, the message where it stopped."""

    def __init__(self, signum: int, where: str):
        self.signum = signum
        super().__init__(where)


class StopRequest:
    """A request to stop at the sweep's next safe point: before a group starts, before
    each chunk (after the last one's checkpoint), and before the outputs are written.

    ``signum`` is ``None`` until :func:`stop_on_signals` (or the caller) sets it.
    """

    def __init__(self) -> None:
        self.signum: int | None = None

    def check(self, where: str) -> None:
        """Raise :class:`Interrupted` (``where`` its message) if a stop was requested."""
        if self.signum is not None:
            raise Interrupted(self.signum, where)


@contextlib.contextmanager
def stop_on_signals(stop: StopRequest, signals=(signal.SIGINT, signal.SIGTERM)):
    """Within the block, the first of ``signals`` sets ``stop.signum`` (and says so on
    stderr) instead of acting; the handlers before the block are back for a second one
    (SIGINT's ``KeyboardInterrupt``, SIGTERM's termination), and after the block.

    Call it from the main thread (``signal.signal``'s rule).
    """
    previous = {number: signal.getsignal(number) for number in signals}

    def note(signum, frame) -> None:
        stop.signum = signum
        for number, handler in previous.items():
            signal.signal(number, handler)
        os.write(
            sys.stderr.fileno(),
            f"\n{signal.Signals(signum).name} received: stopping at the next checkpoint "
            "(send it again to stop at once)\n".encode(),
        )

    for number in signals:
        signal.signal(number, note)
    try:
        yield stop
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)


class Budget:
    """``--time-budget``: whether the next chunk may start, from the chunk times so far.

    Every process runs at least one chunk (so that rerunning always makes progress);
    after that, a chunk starts only if the seconds since the sweep started plus its
    estimate (its iterations at the slowest rate per iteration measured so far in this
    group) stay within the budget. Without an estimate (a new group), it starts while
    the budget is not spent.
    """

    def __init__(self, seconds: float | None, stop: StopRequest | None = None):
        self.seconds = seconds
        self.stop = StopRequest() if stop is None else stop
        self.start = time.perf_counter()
        self.ran_a_chunk = False

    def elapsed(self) -> float:
        """Seconds since the sweep started."""
        return time.perf_counter() - self.start

    def allows(self, estimate_s: float | None) -> bool:
        """Whether a chunk estimated at ``estimate_s`` seconds (``None``: unknown) may start."""
        if self.seconds is None or not self.ran_a_chunk:
            return True
        if estimate_s is None:
            return self.elapsed() < self.seconds
        return self.elapsed() + estimate_s <= self.seconds
