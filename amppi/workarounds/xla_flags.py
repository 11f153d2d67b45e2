"""XLA flags that must be set before JAX starts, chosen for the platform it will use.

MJX's deep kinematic chains run ~1000x slower on the CPU with XLA's fusion emitters
on (a Panda step 1.4 s instead of 3 ms), so CPU runs turn them off. The flag is
unknown to GPU builds of XLA, which abort on it, so it is only set where no CUDA
plugin for jaxlib is installed.

Under jaxlib 0.10 CPU runs also turn XNNPACK off (:data:`JAXLIB_0_10_CPU_FLAGS`), so that
CPU results keep the values they were made with (``docs/provenance.md``); the hangs of
that runtime are :mod:`amppi.workarounds.linalg`'s and :mod:`amppi.study.watchdog`'s.

OpenBLAS's idle threads sleep at once (:data:`OPENBLAS_THREAD_TIMEOUT`, on every
platform). jaxlib's CPU LAPACK kernels (the GP fits' Cholesky factors and triangular
solves) call SciPy's OpenBLAS, which splits even a 50 x 50 solve over its threads (one a
core) and by default keeps each idle thread spinning for 2^28 cycles (about 0.1 s) before
it sleeps, while the caller spins until its share is done. The fits make such calls back
to back, so those threads never sleep: a process beside them takes a core that a spinner
then competes for, the thread with the work waits, and the GP methods slowed far more than
the CPU they lost (``gp-homo-map``'s ``minimize`` on Hartmann6 beside one busy process:
120-220 s a run instead of 5.7 s with the timeout; ``benchmarks/gp_load.py``,
``benchmarks/RESULTS.md``). At the least timeout (2^4 cycles) an idle thread sleeps at
once; the thread count, and with it every result, stays as it was (how OpenBLAS splits a
call over its threads sets its rounding: one thread gives other bits). OpenBLAS reads the
variable when it loads (SciPy's at JAX's first LAPACK call, or ``import scipy.linalg``),
so it is set in the environment, unless it is set already.

Fast compile, an opt-in (:data:`FAST_COMPILE`): with ``AMPPI_FAST_COMPILE=1`` in the
environment before JAX starts, CPU runs also compile at LLVM optimisation level 1
(:data:`FAST_COMPILE_FLAGS`, ``--xla_backend_optimization_level=1``; XLA's default is
higher). On the project's 2-core CPU that cut the compile of the README's default sweep
to 0.37-0.48 of the default's (its wall 15-18 s cold instead of 32-33 s) and kept its run
time (``benchmarks/fast_compile.py``, ``benchmarks/RESULTS.md``). But the numbers change:
the last bits of a float differ, MPPI's closed loop amplifies them, and g differed by up
to 2 % per evaluation (31 of the 40 rows), so it is not the default and a sweep records
it in its settings (``--fast-compile``, :mod:`amppi.study.arguments`). It applies to CPU
runs only: with a CUDA plugin installed nothing is added (GPU builds were not measured),
and ``AMPPI_XLA_FLAGS=0`` leaves ``XLA_FLAGS`` alone with it too.

``import amppi`` applies them (:func:`configure_on_import`): XLA reads ``XLA_FLAGS``
when JAX starts its backend (the first device query or computation), not when ``jax``
is imported, so importing amppi after ``import jax`` still works. Where JAX has already
started, the flags can no longer take effect and one warning says so; where SciPy's
OpenBLAS has already loaded, one warning says so for the timeout. Set
``AMPPI_XLA_FLAGS=0`` to leave ``XLA_FLAGS`` and ``OPENBLAS_THREAD_TIMEOUT`` alone.
"""

from __future__ import annotations

import functools
import os
import sys
import warnings
from importlib import metadata

__all__ = [
    "CPU_FLAGS",
    "FAST_COMPILE",
    "FAST_COMPILE_FLAGS",
    "JAXLIB_0_10_CPU_FLAGS",
    "OPENBLAS_THREAD_TIMEOUT",
    "OPT_OUT",
    "compilation_cache_dir",
    "configure",
    "configure_on_import",
    "configure_openblas",
    "cpu_flags",
    "enable_fast_compile",
    "fast_compile",
    "fast_compile_applies",
    "missing_flags",
    "openblas_loaded",
]

#: Set on every CPU run: XLA's fusion emitters off (the module docstring).
CPU_FLAGS = "--xla_cpu_use_fusion_emitters=false"
#: Added on CPU runs under jaxlib 0.10: XNNPACK off (the module docstring says why).
JAXLIB_0_10_CPU_FLAGS = (
    "--xla_cpu_use_xnnpack=false --xla_cpu_experimental_xnn_fusion_type= "
    "--xla_cpu_experimental_ynn_fusion_type="
)

#: Added on CPU runs where :data:`FAST_COMPILE` is ``1``: LLVM's optimisation level 1,
#: about half the compile, the same run time, other rounding (the module docstring).
FAST_COMPILE_FLAGS = "--xla_backend_optimization_level=1"
#: The environment variable that, set to ``1`` before JAX starts, turns fast compile on.
FAST_COMPILE = "AMPPI_FAST_COMPILE"

#: ``OPENBLAS_THREAD_TIMEOUT``: an idle OpenBLAS thread spins 2^N cycles before it sleeps;
#: 4 is OpenBLAS's least (its default: 28). The module docstring says why.
OPENBLAS_THREAD_TIMEOUT = "4"
_TIMEOUT_VARIABLE = "OPENBLAS_THREAD_TIMEOUT"

#: The environment variable that, set to ``0``, keeps ``import amppi`` off ``XLA_FLAGS``
#: and ``OPENBLAS_THREAD_TIMEOUT``.
OPT_OUT = "AMPPI_XLA_FLAGS"


@functools.cache
def has_cuda_plugin() -> bool:
    return any(
        (dist.metadata["Name"] or "").lower().replace("_", "-").startswith("jax-cuda")
        for dist in metadata.distributions()
    )


def fast_compile() -> bool:
    """Whether fast compile is asked for: :data:`FAST_COMPILE` is ``1`` in the environment."""
    return os.environ.get(FAST_COMPILE) == "1"


def cpu_flags() -> str:
    """The CPU flags for the installed jaxlib, and :data:`FAST_COMPILE_FLAGS` where
    :func:`fast_compile`."""
    try:
        jaxlib = metadata.version("jaxlib")
    except metadata.PackageNotFoundError:
        jaxlib = ""
    flags = f"{CPU_FLAGS} {JAXLIB_0_10_CPU_FLAGS}" if jaxlib.startswith("0.10.") else CPU_FLAGS
    return f"{flags} {FAST_COMPILE_FLAGS}" if fast_compile() else flags


def missing_flags() -> list[str]:
    """The flags of :func:`cpu_flags` that ``XLA_FLAGS`` does not hold yet, in order."""
    present = set(os.environ.get("XLA_FLAGS", "").split())
    return [flag for flag in cpu_flags().split() if flag not in present]


def configure_openblas() -> None:
    """Set ``OPENBLAS_THREAD_TIMEOUT`` to :data:`OPENBLAS_THREAD_TIMEOUT` unless it is set
    (call before SciPy's OpenBLAS loads: :func:`openblas_loaded`)."""
    os.environ.setdefault(_TIMEOUT_VARIABLE, OPENBLAS_THREAD_TIMEOUT)


def openblas_loaded() -> bool:
    """Whether SciPy's linear algebra, and with it the OpenBLAS that jaxlib's CPU LAPACK
    calls, has loaded in this process (it has read ``OPENBLAS_THREAD_TIMEOUT``)."""
    return "scipy.linalg" in sys.modules


def configure() -> None:
    """Set ``OPENBLAS_THREAD_TIMEOUT`` (:func:`configure_openblas`) and add the CPU flags to
    ``XLA_FLAGS`` unless a CUDA plugin is installed (call before jax and SciPy).

    Each flag ``XLA_FLAGS`` lacks is appended, so a second call after :data:`FAST_COMPILE`
    was set (before JAX starts) adds :data:`FAST_COMPILE_FLAGS` alone.
    """
    configure_openblas()
    missing = missing_flags()
    if has_cuda_plugin() or not missing:
        return
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {' '.join(missing)}".strip()


def fast_compile_applies() -> bool:
    """Whether fast compile can apply here: a CPU build (no CUDA plugin; GPU builds were not
    measured) whose ``XLA_FLAGS`` amppi sets (no ``AMPPI_XLA_FLAGS=0``)."""
    return not has_cuda_plugin() and os.environ.get(OPT_OUT) != "0"


def enable_fast_compile() -> bool:
    """Turn fast compile on for this process and the processes it starts: set
    :data:`FAST_COMPILE` to ``1`` and add :data:`FAST_COMPILE_FLAGS` to ``XLA_FLAGS``
    (:func:`configure`). Call it before JAX starts; ``import amppi`` may come first (it
    sets the other flags, and this adds the one).

    Returns:
        Whether it applies (:func:`fast_compile_applies`); where it does not (a GPU build,
        or ``AMPPI_XLA_FLAGS=0``) nothing is changed.

    Raises:
        RuntimeError: JAX has already started its backend here without the flag (XLA has
            read ``XLA_FLAGS``); nothing is changed.
    """
    if not fast_compile_applies():
        return False
    before = os.environ.get(FAST_COMPILE)
    os.environ[FAST_COMPILE] = "1"
    if jax_started() and missing_flags():
        if before is None:
            del os.environ[FAST_COMPILE]
        else:
            os.environ[FAST_COMPILE] = before
        raise RuntimeError(
            "fast compile must be turned on before JAX starts its backend (XLA reads "
            f"XLA_FLAGS then): set {FAST_COMPILE}=1 in the environment before the first "
            "JAX computation, or start a new process"
        )
    configure()
    return True


def jax_started() -> bool:
    """Whether JAX has started a backend in this process (it has read ``XLA_FLAGS``)."""
    bridge = sys.modules.get("jax._src.xla_bridge")
    return bool(getattr(bridge, "_backends", None))


def configure_on_import() -> None:
    """:func:`configure`, run by ``import amppi``; warns once where JAX has already
    started without the flags, and once where SciPy's OpenBLAS has already loaded without
    the timeout (either would apply to the next process only), and does nothing when
    ``AMPPI_XLA_FLAGS=0``."""
    if os.environ.get(OPT_OUT) == "0":
        return
    if _TIMEOUT_VARIABLE not in os.environ and openblas_loaded():
        warnings.warn(
            "amppi was imported after SciPy's linear algebra loaded, so its OpenBLAS thread "
            f"timeout ({_TIMEOUT_VARIABLE}={OPENBLAS_THREAD_TIMEOUT}) does not apply: GP fits "
            "on the CPU may run many times slower beside other processes, OpenBLAS's idle "
            "threads spinning. Import amppi before scipy.linalg, or set "
            f"{_TIMEOUT_VARIABLE}={OPENBLAS_THREAD_TIMEOUT} in the environment; "
            f"{OPT_OUT}=0 silences this.",
            RuntimeWarning,
            stacklevel=3,
        )
    configure_openblas()  # for the processes this one starts
    if not jax_started():
        configure()
        return
    if has_cuda_plugin() or not missing_flags():
        return
    warnings.warn(
        "amppi was imported after JAX started its CPU backend, so its XLA flags "
        f"({cpu_flags()}) do not apply: MJX systems may run far slower on the CPU. "
        "Import amppi before JAX's first computation, or set XLA_FLAGS yourself "
        f"(amppi.workarounds.xla_flags.cpu_flags()); {OPT_OUT}=0 silences this.",
        RuntimeWarning,
        stacklevel=3,
    )


def compilation_cache_dir() -> str:
    """Where JAX's persistent compilation cache goes: ``$JAX_CACHE_DIR`` if set, else
    ``$XDG_CACHE_HOME/amppi/jax``, else ``~/.cache/amppi/jax`` (the user's cache, not the
    current directory)."""
    if os.environ.get("JAX_CACHE_DIR"):
        return os.environ["JAX_CACHE_DIR"]
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "amppi", "jax")
