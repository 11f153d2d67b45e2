import json
import os
import subprocess
import sys

import pytest

from amppi.workarounds import xla_flags


def test_cpu_runs_get_the_cpu_flags_once(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    monkeypatch.setattr(xla_flags, "has_cuda_plugin", lambda: False)
    xla_flags.configure()
    xla_flags.configure()  # idempotent
    assert os.environ["XLA_FLAGS"] == (
        f"--xla_force_host_platform_device_count=2 {xla_flags.cpu_flags()}"
    )


def test_gpu_builds_get_no_cpu_flags(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_gpu_autotune_level=0")
    monkeypatch.setattr(xla_flags, "has_cuda_plugin", lambda: True)
    xla_flags.configure()
    assert os.environ["XLA_FLAGS"] == "--xla_gpu_autotune_level=0"


def test_the_xnnpack_flags_are_for_jaxlib_0_10_only(monkeypatch):
    monkeypatch.setattr(xla_flags.metadata, "version", lambda name: "0.10.2")
    assert xla_flags.cpu_flags().endswith(xla_flags.JAXLIB_0_10_CPU_FLAGS)
    monkeypatch.setattr(xla_flags.metadata, "version", lambda name: "0.11.2")
    assert xla_flags.cpu_flags() == xla_flags.CPU_FLAGS


def test_configure_sets_the_openblas_timeout_unless_set(monkeypatch):
    monkeypatch.delenv("OPENBLAS_THREAD_TIMEOUT", raising=False)
    monkeypatch.setattr(xla_flags, "has_cuda_plugin", lambda: True)  # on GPU builds too
    xla_flags.configure()
    assert os.environ["OPENBLAS_THREAD_TIMEOUT"] == xla_flags.OPENBLAS_THREAD_TIMEOUT == "4"
    monkeypatch.setenv("OPENBLAS_THREAD_TIMEOUT", "10")  # the user's own value stays
    xla_flags.configure()
    assert os.environ["OPENBLAS_THREAD_TIMEOUT"] == "10"


def _python(code: str, **env: str) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter without XLA_FLAGS and OPENBLAS_THREAD_TIMEOUT (plus
    ``env``)."""
    unset = ("XLA_FLAGS", "OPENBLAS_THREAD_TIMEOUT", xla_flags.OPT_OUT)
    clean = {k: v for k, v in os.environ.items() if k not in unset}
    return subprocess.run(
        [sys.executable, "-c", code],
        env={**clean, **env},
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )


REPORT = (
    "import os, warnings\n"
    "warnings.simplefilter('always')\n"
    "with warnings.catch_warnings(record=True) as caught:\n"
    "    {before}\n"
    "    import amppi\n"
    "    import amppi.workarounds.xla_flags\n"
    "print(repr(os.environ.get('XLA_FLAGS', '')))\n"
    "print(sum('XLA flags' in str(w.message) for w in caught))\n"
)


@pytest.mark.skipif(xla_flags.has_cuda_plugin(), reason="GPU builds take no CPU flags")
@pytest.mark.parametrize("before", ["pass", "import jax"])
def test_importing_amppi_sets_the_cpu_flags_before_jax_starts(before):
    flags, warned = _python(REPORT.format(before=before)).stdout.splitlines()
    assert flags == repr(xla_flags.cpu_flags()) and warned == "0"


@pytest.mark.skipif(xla_flags.has_cuda_plugin(), reason="GPU builds take no CPU flags")
def test_importing_amppi_after_jax_started_warns_once():
    before = "import jax; jax.devices()"
    flags, warned = _python(REPORT.format(before=before)).stdout.splitlines()
    assert flags == "''" and warned == "1"
    flags, warned = _python(REPORT.format(before=before), **{xla_flags.OPT_OUT: "0"}).stdout.split()
    assert flags == "''" and warned == "0"


def test_the_opt_out_leaves_xla_flags_alone():
    flags, warned = _python(REPORT.format(before="pass"), **{xla_flags.OPT_OUT: "0"}).stdout.split()
    assert flags == "''" and warned == "0"


# The timeout each OpenBLAS mapped into the process read when it loaded (its exported
# openblas_thread_timeout(); 0: the variable was unset), after a LAPACK call of JAX's.
TIMEOUTS = (
    "import ctypes, json, os, sys, warnings\n"
    "warnings.simplefilter('always')\n"
    "with warnings.catch_warnings(record=True) as caught:\n"
    "    {before}\n"
    "    import amppi\n"
    "import jax.numpy as jnp\n"
    "jnp.linalg.cholesky(jnp.eye(4)).block_until_ready()  # SciPy's OpenBLAS loads here\n"
    "paths = sorted({{line.split()[-1] for line in open('/proc/self/maps')\n"
    "                 if 'openblas' in line.rsplit('/', 1)[-1].lower()}})\n"
    "libraries = [ctypes.CDLL(p) for p in paths]\n"
    "read = [lib.openblas_thread_timeout() for lib in libraries\n"
    "        if hasattr(lib, 'openblas_thread_timeout')]\n"
    "warned = sum('OPENBLAS_THREAD_TIMEOUT' in str(w.message) for w in caught)\n"
    "print(json.dumps({{'scipy': any('scipy' in p for p in paths), 'read': read,\n"
    "                  'warned': warned, 'env': os.environ.get('OPENBLAS_THREAD_TIMEOUT')}}))\n"
)


def _timeouts(before: str = "pass", **env: str) -> dict:
    found = json.loads(_python(TIMEOUTS.format(before=before), **env).stdout.splitlines()[-1])
    if not (found["scipy"] and found["read"]):
        pytest.skip("no OpenBLAS that exports openblas_thread_timeout behind SciPy here")
    return found


@pytest.mark.skipif(not os.path.exists("/proc/self/maps"), reason="reads /proc/self/maps")
def test_importing_amppi_sets_the_openblas_timeout_that_jaxlib_s_lapack_reads():
    # jaxlib's CPU LAPACK kernels call SciPy's OpenBLAS: every OpenBLAS loaded after
    # import amppi read the timeout (benchmarks/gp_load.py: without it, GP fits spin)
    found = _timeouts()
    assert found["read"] and set(found["read"]) == {int(xla_flags.OPENBLAS_THREAD_TIMEOUT)}
    assert found["env"] == xla_flags.OPENBLAS_THREAD_TIMEOUT and found["warned"] == 0
    assert set(_timeouts(OPENBLAS_THREAD_TIMEOUT="12")["read"]) == {12}  # the user's value


@pytest.mark.skipif(not os.path.exists("/proc/self/maps"), reason="reads /proc/self/maps")
def test_importing_amppi_after_scipy_linalg_warns_once_that_the_timeout_is_late():
    found = _timeouts("import scipy.linalg")
    assert found["warned"] == 1 and int(xla_flags.OPENBLAS_THREAD_TIMEOUT) not in found["read"]
    assert found["env"] == xla_flags.OPENBLAS_THREAD_TIMEOUT  # for the processes it starts
    assert _timeouts("import scipy.linalg", OPENBLAS_THREAD_TIMEOUT="4")["warned"] == 0
    opted_out = _timeouts("import scipy.linalg", **{xla_flags.OPT_OUT: "0"})
    assert opted_out["warned"] == 0 and opted_out["env"] is None and set(opted_out["read"]) == {0}


def test_the_compilation_cache_goes_to_the_user_s_cache_folder(monkeypatch, tmp_path):
    monkeypatch.delenv("JAX_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert xla_flags.compilation_cache_dir() == str(tmp_path / "xdg" / "amppi" / "jax")
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert xla_flags.compilation_cache_dir() == str(tmp_path / "home" / ".cache" / "amppi" / "jax")
    monkeypatch.setenv("JAX_CACHE_DIR", str(tmp_path / "mine"))
    assert xla_flags.compilation_cache_dir() == str(tmp_path / "mine")


def test_fast_compile_adds_llvm_s_level_1_to_the_cpu_flags_once(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    monkeypatch.setenv(xla_flags.FAST_COMPILE, "0")  # restored after the test, unlike delenv
    monkeypatch.setattr(xla_flags, "has_cuda_plugin", lambda: False)
    xla_flags.configure()
    default = os.environ["XLA_FLAGS"]
    assert xla_flags.FAST_COMPILE_FLAGS not in default  # off unless asked for
    monkeypatch.setenv(xla_flags.FAST_COMPILE, "1")
    assert xla_flags.cpu_flags().endswith(f" {xla_flags.FAST_COMPILE_FLAGS}")
    xla_flags.configure()  # after import amppi: the one flag is added, nothing twice
    xla_flags.configure()
    assert os.environ["XLA_FLAGS"] == f"{default} {xla_flags.FAST_COMPILE_FLAGS}"


def test_fast_compile_is_for_cpu_runs_only_and_keeps_the_opt_out(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_gpu_autotune_level=0")
    monkeypatch.setenv(xla_flags.FAST_COMPILE, "1")
    monkeypatch.setattr(xla_flags, "has_cuda_plugin", lambda: True)
    xla_flags.configure()
    assert os.environ["XLA_FLAGS"] == "--xla_gpu_autotune_level=0"
    assert not xla_flags.fast_compile_applies() and not xla_flags.enable_fast_compile()
    monkeypatch.setattr(xla_flags, "has_cuda_plugin", lambda: False)
    monkeypatch.setenv(xla_flags.OPT_OUT, "0")
    assert not xla_flags.enable_fast_compile()
    assert os.environ["XLA_FLAGS"] == "--xla_gpu_autotune_level=0"


def test_fast_compile_asked_for_after_jax_started_is_refused_and_changes_nothing(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", xla_flags.cpu_flags())
    monkeypatch.setenv(xla_flags.FAST_COMPILE, "0")  # restored after the test, unlike delenv
    monkeypatch.setenv(xla_flags.OPT_OUT, "1")
    monkeypatch.setattr(xla_flags, "has_cuda_plugin", lambda: False)
    monkeypatch.setattr(xla_flags, "jax_started", lambda: True)
    with pytest.raises(RuntimeError, match="before JAX starts its backend"):
        xla_flags.enable_fast_compile()
    assert os.environ[xla_flags.FAST_COMPILE] == "0"
    assert xla_flags.FAST_COMPILE_FLAGS not in os.environ["XLA_FLAGS"]
    monkeypatch.setattr(xla_flags, "jax_started", lambda: False)
    assert xla_flags.enable_fast_compile() and xla_flags.fast_compile()
    assert os.environ["XLA_FLAGS"].endswith(xla_flags.FAST_COMPILE_FLAGS)


@pytest.mark.skipif(xla_flags.has_cuda_plugin(), reason="GPU builds take no CPU flags")
def test_importing_amppi_after_jax_started_warns_once_with_fast_compile_too():
    before = "import jax; jax.devices()"
    fast = {xla_flags.FAST_COMPILE: "1"}
    flags, warned = _python(REPORT.format(before=before), **fast).stdout.splitlines()
    assert flags == "''" and warned == "1"
    flags, warned = _python(REPORT.format(before="pass"), **fast).stdout.splitlines()
    assert flags == repr(xla_flags.cpu_flags() + f" {xla_flags.FAST_COMPILE_FLAGS}")
    assert warned == "0"
