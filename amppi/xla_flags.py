"""XLA flags that must be set before JAX starts, chosen for the platform it will use.

MJX's deep kinematic chains run ~1000x slower on the CPU with XLA's fusion emitters
on (a Panda step 1.4 s instead of 3 ms), so CPU runs turn them off. The flag is
unknown to GPU builds of XLA, which abort on it, so it is only set where no CUDA
plugin for jaxlib is installed.

Long CPU runs hung inside jaxlib 0.10.2's runtime: a 50-iteration 7-method sweep
stopped at a random iteration in 4 of 7 runs, in ``block_until_ready`` with every XLA
thread idle on a futex (gdb; a lost wake-up). Synchronous dispatch and single-threaded
Eigen did not avoid it; turning XNNPACK off (:data:`JAXLIB_0_10_CPU_FLAGS`, set for
jaxlib 0.10 only, where it was measured) did in 4 of 4 runs. ``experiments.watchdog``
restarts a sweep that stalls all the same, and it resumes.
"""

from __future__ import annotations

import os
from importlib import metadata

__all__ = ["CPU_FLAGS", "JAXLIB_0_10_CPU_FLAGS", "configure", "cpu_flags"]

#: Set on every CPU run: XLA's fusion emitters off (the module docstring).
CPU_FLAGS = "--xla_cpu_use_fusion_emitters=false"
#: Added on CPU runs under jaxlib 0.10: XNNPACK off (the hang of the module docstring).
JAXLIB_0_10_CPU_FLAGS = (
    "--xla_cpu_use_xnnpack=false --xla_cpu_experimental_xnn_fusion_type= "
    "--xla_cpu_experimental_ynn_fusion_type="
)


def has_cuda_plugin() -> bool:
    return any(
        (dist.metadata["Name"] or "").lower().replace("_", "-").startswith("jax-cuda")
        for dist in metadata.distributions()
    )


def cpu_flags() -> str:
    """The CPU flags for the installed jaxlib."""
    try:
        jaxlib = metadata.version("jaxlib")
    except metadata.PackageNotFoundError:
        jaxlib = ""
    return f"{CPU_FLAGS} {JAXLIB_0_10_CPU_FLAGS}" if jaxlib.startswith("0.10.") else CPU_FLAGS


def configure() -> None:
    """Add the CPU flags to ``XLA_FLAGS`` unless a CUDA plugin is installed (call before jax)."""
    flags = cpu_flags()
    if has_cuda_plugin() or flags in os.environ.get("XLA_FLAGS", ""):
        return
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {flags}".strip()
