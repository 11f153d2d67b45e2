import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from amppi.workarounds import linalg


def _spd(key, batch, n):
    x = jax.random.normal(key, (*batch, n, n))
    return x @ jnp.swapaxes(x, -1, -2) + n * jnp.eye(n)


def _vmap2(fn):
    return jax.jit(jax.vmap(jax.vmap(fn)))


@pytest.fixture(params=[False, True], ids=["library", "one-matrix-per-call"])
def per_call(request, monkeypatch):
    monkeypatch.setattr(linalg, "one_matrix_per_call", lambda: request.param)
    return request.param


def test_values_equal_jax_under_nested_vmap(per_call):
    a = _spd(jax.random.key(0), (3, 2), 5)
    b = jax.random.normal(jax.random.key(1), (3, 2, 5, 4))
    factor = _vmap2(linalg.cholesky)(a)
    np.testing.assert_array_equal(factor, _vmap2(jnp.linalg.cholesky)(a))
    for transpose in (False, True):
        np.testing.assert_array_equal(
            _vmap2(lambda f, b, t=transpose: linalg.solve_triangular(f, b, t))(factor, b),
            _vmap2(
                lambda f, b, t=transpose: jax.scipy.linalg.solve_triangular(
                    f, b, lower=True, trans=int(t)
                )
            )(factor, b),
        )
    np.testing.assert_array_equal(
        _vmap2(linalg.cho_solve)(factor, b[..., 0]),
        _vmap2(lambda f, b: jax.scipy.linalg.cho_solve((f, True), b))(factor, b[..., 0]),
    )
    for mine, ref in zip(_vmap2(linalg.eigh)(a), _vmap2(jnp.linalg.eigh)(a), strict=True):
        np.testing.assert_array_equal(mine, ref)
    np.testing.assert_array_equal(_vmap2(linalg.inv)(a), _vmap2(jnp.linalg.inv)(a))


def _objective(cholesky, solve, cho_solve):
    def objective(a, b):
        factor = cholesky(a)
        return (
            jnp.sum(solve(factor, b) ** 2)
            + jnp.sum(solve(factor, b, True) * b)
            + jnp.sum(cho_solve(factor, b) * b)
            + jnp.sum(jnp.log(jnp.diag(factor)))
        )

    return objective


def test_gradients_are_jax_s_to_float32_rounding(per_call):
    a = _spd(jax.random.key(2), (4,), 6)
    b = jax.random.normal(jax.random.key(3), (4, 6))
    mine = _objective(linalg.cholesky, linalg.solve_triangular, linalg.cho_solve)
    ref = _objective(
        jnp.linalg.cholesky,
        lambda f, b, t=False: jax.scipy.linalg.solve_triangular(f, b, lower=True, trans=int(t)),
        lambda f, b: jax.scipy.linalg.cho_solve((f, True), b),
    )
    grads = jax.jit(jax.vmap(jax.grad(mine, argnums=(0, 1))))(a, b)
    expected = jax.jit(jax.vmap(jax.grad(ref, argnums=(0, 1))))(a, b)
    for got, want in zip(grads, expected, strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-5 * float(jnp.max(jnp.abs(want))))


def _lapack_batch_dims(fn, *args) -> list[int]:
    text = jax.jit(fn).lower(*args).as_text()
    calls = [line for line in text.splitlines() if "@lapack_" in line]
    return [int(re.search(r'num_batch_dims = "(\d+)"', line).group(1)) for line in calls]


def test_one_matrix_per_call_leaves_no_batched_lapack_call(per_call):
    """What avoids jaxlib 0.10's CPU deadlock: every LAPACK call sees one matrix."""
    a = _spd(jax.random.key(4), (3, 2), 4)
    b = jnp.ones((3, 2, 4))

    def everything(a, b):
        factor = linalg.cholesky(a)
        return (
            linalg.cho_solve(factor, b),
            linalg.solve_triangular(factor, b, True),
            linalg.eigh(a),
            linalg.inv(a),
            jax.grad(lambda a: jnp.sum(linalg.cho_solve(linalg.cholesky(a), b)))(a),
        )

    dims = _lapack_batch_dims(jax.vmap(jax.vmap(everything)), a, b)
    assert len(dims) >= 5
    assert (max(dims) == 0) == per_call


def test_one_matrix_per_call_is_for_the_cpu_under_jaxlib_0_10(monkeypatch):
    monkeypatch.setattr(linalg, "_jaxlib_batches_on_the_pool", lambda: True)
    assert linalg.one_matrix_per_call() == (jax.default_backend() == "cpu")
    monkeypatch.setattr(linalg, "_jaxlib_batches_on_the_pool", lambda: False)
    assert not linalg.one_matrix_per_call()
