"""Which tune runs :mod:`amppi.compile_cache` may keep (:mod:`amppi.tuning.stored`): a
system by name with registry methods, never a user's code."""

import dataclasses
import json

import pytest

from amppi import envs
from amppi.envs import Env, pendulum
from amppi.outer_loop import EvalConfig
from amppi.tuning import stored
from amppi.tuning.common import make_plan
from amppi.tuning.compiled import _RunSpec
from amppi.tuning.user_task import _static_part, as_task


def _description(system, methods="random", options=None, per_iteration=False, **fields):
    task = as_task(system, **fields)
    plan = make_plan(task, methods, options, 3, 1, "uniform", 1)
    config = EvalConfig(num_samples=4).resolve(task)
    spec = _RunSpec(_static_part(task), plan, config, per_iteration)
    return stored.description(system, fields, spec)


def test_a_system_by_name_is_described_in_json_by_code_and_every_static_setting():
    described = _description("pendulum", ["random", "bore-mlp"], {"bore-mlp": {"hidden": (8,)}})
    assert json.loads(json.dumps(described)) == described
    assert set(described) == {"code", "runner", "solver", "task", "evaluation", "plan"}
    assert described["evaluation"]["num_samples"] == 4 and "env" not in described["task"]
    assert described["plan"]["methods"] == [["random", 0, []], ["bore-mlp", 1, [["hidden", [8]]]]]
    # what is traced (ranges, true theta) is not in it; what is static is
    assert _description("pendulum", theta_mean_ranges=[(0.9, 1.1)]) == _description("pendulum")
    assert _description("pendulum", horizon=4) != _description("pendulum")
    assert _description("pendulum", action_low=(-1.0,)) != _description("pendulum")


def _user_env() -> Env:
    return Env(reset=pendulum.reset, step=pendulum.step, reward=pendulum.reward)


def _own_factory(dim, budget, **options):
    from amppi.optim import registry

    return registry.get("random")(dim, budget, **options)


def test_a_user_s_code_is_never_kept():
    own = {f.name: getattr(envs.make("pendulum"), f.name) for f in dataclasses.fields(envs.Task)}
    own = {k: v for k, v in own.items() if k not in ("env", "name", "theta_names")}
    assert _description(_user_env(), **own) is None  # a user's Env
    assert _description(envs.make("pendulum")) is None  # a Task object: not by name
    assert _description("pendulum", env=_user_env()) is None  # a name, its env replaced
    assert _description("pendulum", [("mine", _own_factory)]) is None  # a user's optimiser
    assert _description("pendulum", per_iteration=True) is None  # a host callback


def test_a_value_without_an_exact_json_form_is_refused():
    assert stored.exact_json({"a": (1, 2.5, None, True)}) == {"a": [1, 2.5, None, True]}
    for value in (len, object(), {1: 2}):
        with pytest.raises(TypeError):
            stored.exact_json(value)


def test_the_store_is_jax_s_cache_folder_else_amppi_s_only_where_switched_on(tmp_path, monkeypatch):
    import jax

    from amppi import compile_cache

    before = jax.config.jax_compilation_cache_dir, jax.config.jax_enable_compilation_cache
    try:
        jax.config.update("jax_compilation_cache_dir", str(tmp_path / "jax"))
        monkeypatch.setenv("JAX_CACHE_DIR", str(tmp_path / "amppi"))
        for value in ("0", ""):  # off unless asked: no key sees code patched in-process
            monkeypatch.setenv(compile_cache.SWITCH, value)
            assert stored.folder() is None
        monkeypatch.delenv(compile_cache.SWITCH)
        assert stored.folder() is None
        monkeypatch.setenv(compile_cache.SWITCH, "1")
        assert stored.folder() == compile_cache.folder() == tmp_path / "jax" / "amppi-executables"
        jax.config.update("jax_compilation_cache_dir", None)
        assert stored.folder() == tmp_path / "amppi" / "amppi-executables"
        jax.config.update("jax_enable_compilation_cache", False)
        assert stored.folder() is None
    finally:
        jax.config.update("jax_compilation_cache_dir", before[0])
        jax.config.update("jax_enable_compilation_cache", before[1])
