"""Sampling-based model predictive control: :mod:`~amppi.control.mppi` (the pure
controller) and :mod:`~amppi.control.realtime` (one compiled step on host arrays)."""

from amppi.control import mppi as _mppi
from amppi.control import realtime as _realtime
from amppi.control.mppi import *  # noqa: F403
from amppi.control.realtime import *  # noqa: F403

__all__ = [*_mppi.__all__, *_realtime.__all__]
