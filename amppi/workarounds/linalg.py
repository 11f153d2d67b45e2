"""Small dense linear algebra that cannot deadlock jaxlib 0.10's CPU runtime.

jaxlib 0.10's LAPACK kernels split a batched call (a ``vmap``ped Cholesky, triangular
solve, eigendecomposition or inverse) into chunks on XLA's intra-op thread pool and block
the pool thread they run on until the chunks finish. When every pool thread is such a
waiting kernel (two independent batched calls on a 2-core machine, as the lock-step loop
makes of two GP-BO methods), nobody runs the chunks and the program never returns: gdb
shows each ``tf_XLAEigen`` thread in ``jax::ParallelBatchMap`` under ``lapack_strsm_ffi``
and the main thread in ``BlockUntilReady`` (``benchmarks/RESULTS.md``, reliability).
jaxlib 0.11 runs these batches inline.

On the CPU under jaxlib 0.10 the functions here therefore give each LAPACK call one
matrix: a ``vmap`` over them becomes a ``lax.map`` (``jax.custom_batching.custom_vmap``),
which calls the same LAPACK routine on the same matrices, so the values equal the batched
call's. Their derivatives are the standard ones (:func:`cholesky`, :func:`solve_triangular`)
written with matrix products against an inverse computed on the primal side, so reverse
mode never transposes a batched solve; only first derivatives are right on this path
(the inverse is held constant), which is all the fits here take. Elsewhere (GPUs,
jaxlib >= 0.11) they are ``jnp.linalg`` / ``jax.scipy.linalg`` unchanged.
"""

from __future__ import annotations

import functools
from importlib import metadata

import jax
import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, Float

__all__ = ["cho_solve", "cholesky", "eigh", "inv", "one_matrix_per_call", "solve_triangular"]


@functools.cache
def _jaxlib_batches_on_the_pool() -> bool:
    try:
        return metadata.version("jaxlib").startswith("0.10.")
    except metadata.PackageNotFoundError:
        return False


def one_matrix_per_call() -> bool:
    """Whether LAPACK calls are made one matrix at a time (CPU backend, jaxlib 0.10)."""
    return _jaxlib_batches_on_the_pool() and jax.default_backend() == "cpu"


def _sequential(fn):
    """``fn`` (arrays -> array or tuple of arrays) whose ``vmap`` is a ``lax.map``."""
    mapped = jax.custom_batching.custom_vmap(fn)

    @mapped.def_vmap
    def _rule(axis_size, in_batched, *args):
        args = [
            a if batched else jnp.broadcast_to(a, (axis_size, *a.shape))
            for a, batched in zip(args, in_batched, strict=True)
        ]
        out = lax.map(lambda xs: mapped(*xs), tuple(args))
        return out, jax.tree.map(lambda _: True, out)

    return mapped


_potrf = _sequential(lambda a: jnp.linalg.cholesky(a))
_eigh = _sequential(lambda a: tuple(jnp.linalg.eigh(a)))
_inv = _sequential(lambda a: jnp.linalg.inv(a))


def _trsm(lower_factor: Array, b: Array, trans: int) -> Array:
    return jax.scipy.linalg.solve_triangular(lower_factor, b, lower=True, trans=trans)


_trsm_sequential = {t: _sequential(functools.partial(_trsm, trans=t)) for t in (0, 1)}


def _lower_inverse(lower_factor: Array) -> Array:
    eye = jnp.eye(lower_factor.shape[-1], dtype=lower_factor.dtype)
    return lax.stop_gradient(_trsm_sequential[0](lax.stop_gradient(lower_factor), eye))


@jax.custom_jvp
def _cholesky_safe(a: Array) -> Array:
    return _potrf(a)


@_cholesky_safe.defjvp
def _cholesky_jvp(primals, tangents):
    # L' = L phi(L^-1 sym(A') L^-T), phi: lower triangle with the diagonal halved
    # (Murray 2016, "Differentiation of the Cholesky decomposition", Eq. 9).
    (a,), (a_dot,) = primals, tangents
    factor = _cholesky_safe(a)
    inverse = _lower_inverse(factor)
    middle = inverse @ (0.5 * (a_dot + a_dot.T)) @ inverse.T
    phi = jnp.tril(middle) - 0.5 * jnp.diag(jnp.diag(middle))
    return factor, factor @ phi


@functools.partial(jax.custom_jvp, nondiff_argnums=(2,))
def _solve_lower_safe(lower_factor: Array, b: Array, trans: int) -> Array:
    return _trsm_sequential[trans](lower_factor, b)


@_solve_lower_safe.defjvp
def _solve_lower_jvp(trans, primals, tangents):
    # A X = B with A = L or L^T: X' = A^-1 (B' - A' X).
    (lower_factor, b), (factor_dot, b_dot) = primals, tangents
    x = _solve_lower_safe(lower_factor, b, trans)
    inverse = _lower_inverse(lower_factor)
    factor_dot = jnp.tril(factor_dot)  # only L's lower triangle is read
    if trans:
        inverse, factor_dot = inverse.T, factor_dot.T
    return x, inverse @ (b_dot - factor_dot @ x)


def cholesky(a: Float[Array, "n n"]) -> Float[Array, "n n"]:
    """``jnp.linalg.cholesky(a)``: the lower factor ``L`` of ``a = L L^T``, ``(n, n)``."""
    return _cholesky_safe(a) if one_matrix_per_call() else jnp.linalg.cholesky(a)


def solve_triangular(
    lower_factor: Float[Array, "n n"], b: Float[Array, "n ..."], transpose: bool = False
) -> Float[Array, "n ..."]:
    """``X`` with ``L X = b`` (``L^T X = b`` with ``transpose``), ``L`` lower triangular.

    ``b`` is ``(n,)`` or ``(n, k)``; ``X`` has its shape. Only ``L``'s lower triangle is read.
    """
    if one_matrix_per_call():
        return _solve_lower_safe(lower_factor, b, int(transpose))
    return jax.scipy.linalg.solve_triangular(lower_factor, b, lower=True, trans=int(transpose))


def cho_solve(lower_factor: Float[Array, "n n"], b: Float[Array, "n ..."]) -> Float[Array, "n ..."]:
    """``A^-1 b`` from ``A``'s lower Cholesky factor (``jax.scipy.linalg.cho_solve``)."""
    if one_matrix_per_call():
        return _solve_lower_safe(lower_factor, _solve_lower_safe(lower_factor, b, 0), 1)
    return jax.scipy.linalg.cho_solve((lower_factor, True), b)


def eigh(a: Float[Array, "n n"]) -> tuple[Float[Array, " n"], Float[Array, "n n"]]:
    """``jnp.linalg.eigh(a)``: ascending eigenvalues ``(n,)`` and eigenvectors ``(n, n)``.

    Not differentiable on the CPU under jaxlib 0.10 (no caller needs it).
    """
    return _eigh(a) if one_matrix_per_call() else jnp.linalg.eigh(a)


def inv(a: Float[Array, "n n"]) -> Float[Array, "n n"]:
    """``jnp.linalg.inv(a)``, ``(n, n)``; not differentiable on the CPU under jaxlib 0.10."""
    return _inv(a) if one_matrix_per_call() else jnp.linalg.inv(a)
