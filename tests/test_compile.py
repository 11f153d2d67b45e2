"""amppi.compile: programs compiled side by side are the ones compiled alone."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from amppi.compile import compile_side_by_side


def _programs():
    x = jnp.arange(6.0)
    return x, {
        "sin": jax.jit(lambda v: jnp.sin(v).sum()).lower(x),
        "cumsum": jax.jit(jnp.cumsum).lower(x),
        "shapes": jax.jit(lambda v: v * 2).lower(jax.ShapeDtypeStruct((6,), jnp.float32)),
    }


def test_each_program_equals_its_own_compile():
    x, lowered = _programs()
    together = compile_side_by_side(lowered)
    assert together.keys() == lowered.keys()
    for name, program in lowered.items():
        np.testing.assert_array_equal(together[name](x), program.compile()(x))
        assert together[name].as_text() == program.compile().as_text()


def test_one_or_no_program_compiles_without_threads():
    x, lowered = _programs()
    assert compile_side_by_side({}) == {}
    (only,) = compile_side_by_side({"sin": lowered["sin"]}).values()
    assert float(only(x)) == pytest.approx(float(jnp.sin(x).sum()))


def test_an_error_in_one_compile_is_raised():
    class Broken:
        def compile(self):
            raise RuntimeError("no such program")

    _, lowered = _programs()
    with pytest.raises(RuntimeError, match="no such program"):
        compile_side_by_side({"sin": lowered["sin"], "broken": Broken()})
