"""XLA flags that must be set before JAX starts, chosen for the platform it will use.

MJX's deep kinematic chains run ~1000x slower on the CPU with XLA's fusion emitters
on (a Panda step 1.4 s instead of 3 ms), so CPU runs turn them off. The flag is
unknown to GPU builds of XLA, which abort on it, so it is only set where no CUDA
plugin for jaxlib is installed.

Long CPU runs hung inside jaxlib 0.10.2's runtime. The cause found in the GP-BO sweeps'
hangs on 2026-12-16 is a deadlock of its batched LAPACK kernels on XLA's thread pool,
which :mod:`amppi.linalg` avoids (earlier hangs were not re-examined). Before it was
found, turning XNNPACK off (:data:`JAXLIB_0_10_CPU_FLAGS`, set for jaxlib 0.10 only) had
let 4 of 4 long sweeps finish against 3 of 7; the flags stay so that CPU results keep
their values.
``experiments.watchdog`` still restarts a sweep that stalls, and it resumes.
"""

from __future__ import annotations

import os
from importlib import metadata

__all__ = ["CPU_FLAGS", "JAXLIB_0_10_CPU_FLAGS", "configure", "cpu_flags"]

#: Set on every CPU run: XLA's fusion emitters off (the module docstring).
CPU_FLAGS = "--xla_cpu_use_fusion_emitters=false"
#: Added on CPU runs under jaxlib 0.10: XNNPACK off (the module docstring says why).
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
