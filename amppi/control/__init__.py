"""Sampling-based model predictive control."""

from amppi.control.mppi import (
    Controller,
    MPPIConfig,
    MPPIInfo,
    MPPIParams,
    MPPIState,
    mppi,
    mppi_weights,
    rollout_cost,
)
from amppi.control.realtime import RealtimeCarry, RealtimeController, realtime

__all__ = [
    "Controller",
    "MPPIConfig",
    "MPPIInfo",
    "MPPIParams",
    "MPPIState",
    "RealtimeCarry",
    "RealtimeController",
    "mppi",
    "mppi_weights",
    "realtime",
    "rollout_cost",
]
