import os

from amppi import xla_flags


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
