"""Shared helpers of the optimiser tests: registry look-up, fast settings, filled buffers."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax.numpy as jnp
import numpy as np
import pytest

from amppi.optim import registry
from amppi.optim.base import Observations, Optimiser

# Small model settings so that every ask compiles and runs fast; others use defaults.
_FAST_MLP = dict(epochs=50, num_candidates=64, ascent_steps=5)
_FAST_RF = dict(num_trees=8, depth=4, num_candidates=64, num_rounds=2)
FAST_OPTIONS: dict[str, dict[str, Any]] = {
    "bore-mlp": _FAST_MLP,
    "bore-mlp-local": _FAST_MLP,
    "bore-rf": _FAST_RF,
    "bore-rf-cap": _FAST_RF,
}


def factory(name: str) -> Callable[..., Optimiser]:
    """The registry factory of ``name``, or skip the test while its module is missing."""
    try:
        return registry.get(name)
    except ModuleNotFoundError as error:  # Until gp, tpe and cmaes land: then drop this skip.
        pytest.skip(f"{name}: {error}")


def observations(x, g, capacity: int) -> Observations:
    """A buffer holding ``(x, g)`` in its first rows, as ``record`` would leave it."""
    x, g = np.asarray(x, np.float32), np.asarray(g, np.float32)
    pad = capacity - len(g)
    return Observations(
        x=jnp.asarray(np.pad(x, ((0, pad), (0, 0)))),
        g=jnp.asarray(np.pad(g, (0, pad), constant_values=-np.inf)),
        count=jnp.asarray(len(g), jnp.int32),
    )
