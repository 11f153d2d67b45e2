"""XLA flags that must be set before JAX starts, chosen for the platform it will use.

MJX's deep kinematic chains run ~1000x slower on the CPU with XLA's fusion emitters
on (a Panda step 1.4 s instead of 3 ms), so CPU runs turn them off. The flag is
unknown to GPU builds of XLA, which abort on it, so it is only set where no CUDA
plugin for jaxlib is installed.

CPU computations also run without asynchronous dispatch
(``JAX_CPU_ENABLE_ASYNC_DISPATCH=false``): with it, a 50-iteration sweep (a
``lax.scan`` whose body runs ``while_loop``s and a ``jax.debug.callback`` for the
progress bar) hung at iteration 20 on the 2-core VM, every XLA thread parked on a
futex (gdb), as in jax-ml/jax#25861; the same run without it finished. Each of
our compiled calls runs for seconds, so dispatching them synchronously costs nothing.
"""

from __future__ import annotations

import os
from importlib import metadata

__all__ = ["configure"]

CPU_FLAGS = "--xla_cpu_use_fusion_emitters=false"


def has_cuda_plugin() -> bool:
    return any(
        (dist.metadata["Name"] or "").lower().replace("_", "-").startswith("jax-cuda")
        for dist in metadata.distributions()
    )


def configure() -> None:
    """Add the CPU flags to ``XLA_FLAGS`` unless a CUDA plugin is installed (call before jax)."""
    os.environ.setdefault("JAX_CPU_ENABLE_ASYNC_DISPATCH", "false")
    if has_cuda_plugin() or CPU_FLAGS in os.environ.get("XLA_FLAGS", ""):
        return
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {CPU_FLAGS}".strip()
