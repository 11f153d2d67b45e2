import os

from amppi import xla_flags


def test_cpu_runs_get_fusion_emitters_off_and_synchronous_dispatch(monkeypatch):
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    monkeypatch.delenv("JAX_CPU_ENABLE_ASYNC_DISPATCH", raising=False)
    monkeypatch.setattr(xla_flags, "has_cuda_plugin", lambda: False)
    xla_flags.configure()
    xla_flags.configure()  # idempotent
    assert os.environ["XLA_FLAGS"] == xla_flags.CPU_FLAGS
    assert os.environ["JAX_CPU_ENABLE_ASYNC_DISPATCH"] == "false"


def test_gpu_builds_get_no_cpu_flag_and_user_settings_are_kept(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_gpu_autotune_level=0")
    monkeypatch.setenv("JAX_CPU_ENABLE_ASYNC_DISPATCH", "true")
    monkeypatch.setattr(xla_flags, "has_cuda_plugin", lambda: True)
    xla_flags.configure()
    assert os.environ["XLA_FLAGS"] == "--xla_gpu_autotune_level=0"
    assert os.environ["JAX_CPU_ENABLE_ASYNC_DISPATCH"] == "true"
