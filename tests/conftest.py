"""Test configuration: CPU-friendly XLA flags and JAX's persistent compilation cache."""

import os

from amppi.workarounds import xla_flags

# The tests' programs are small and run in milliseconds: LLVM's level 1 instead of XLA's
# default compiles them about a third faster (benchmarks/RESULTS.md, "The CI suite's time").
# Set --xla_backend_optimization_level in XLA_FLAGS to test at another level.
OPTIMIZATION_LEVEL = "--xla_backend_optimization_level"
if OPTIMIZATION_LEVEL not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {OPTIMIZATION_LEVEL}=1".strip()
xla_flags.configure()  # before JAX starts: MJX on the CPU needs fusion emitters off
# MuJoCo picks its OpenGL backend when first imported: offscreen rendering
# (amppi/study/render.py) needs it chosen before any test imports mujoco.
os.environ.setdefault("MUJOCO_GL", "egl")
# Tests patch tasks and functions in-process, which the compiled-program store's key cannot
# see (amppi.compile_cache.folder): off, unless a test turns it on (also for the sweeps that
# tests start as subprocesses, which inherit this).
os.environ["AMPPI_COMPILE_STORE"] = "0"

import jax  # noqa: E402

# One cache for the tests and the sweeps they start as subprocesses (which read $JAX_CACHE_DIR).
os.environ["JAX_CACHE_DIR"] = os.path.abspath(os.environ.get("JAX_CACHE_DIR", ".jax_cache"))
jax.config.update("jax_compilation_cache_dir", os.environ["JAX_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
