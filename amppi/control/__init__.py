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

__all__ = [
    "Controller",
    "MPPIConfig",
    "MPPIInfo",
    "MPPIParams",
    "MPPIState",
    "mppi",
    "mppi_weights",
    "rollout_cost",
]
