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


def _python(code: str, **env: str) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter without XLA_FLAGS (plus ``env``)."""
    clean = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", xla_flags.OPT_OUT)}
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


def test_the_compilation_cache_goes_to_the_user_s_cache_folder(monkeypatch, tmp_path):
    monkeypatch.delenv("JAX_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert xla_flags.compilation_cache_dir() == str(tmp_path / "xdg" / "amppi" / "jax")
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert xla_flags.compilation_cache_dir() == str(tmp_path / "home" / ".cache" / "amppi" / "jax")
    monkeypatch.setenv("JAX_CACHE_DIR", str(tmp_path / "mine"))
    assert xla_flags.compilation_cache_dir() == str(tmp_path / "mine")
