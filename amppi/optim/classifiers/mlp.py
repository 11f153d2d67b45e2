"""A multi-layer perceptron classifier trained under jit on a masked, fixed-capacity data set.

BORE-MLP's classifier (paper Section 5.2): 2 hidden layers of 32 ReLU units, a
sigmoid output, binary cross-entropy, Adam, batch size 32, 1000 epochs. The network
returns the logit; ``sigmoid(logit)`` is the class posterior ``pi(x) = p(z = 1 | x)``.

The data set has a static capacity ``n`` (the optimiser's budget) and a mask of the
rows that count. Each epoch shuffles the valid rows to the front and steps through
``ceil(m / batch_size)`` minibatches, where ``m`` is the number of valid rows, so the
cost per epoch follows the data actually observed rather than the capacity (the inner
loop has a traced trip count; under ``vmap`` it runs to the largest ``m`` of the batch
with the finished members' updates masked out).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from jaxtyping import Array, Bool, Float

from amppi.optim.base import check_int, check_positive

__all__ = ["MLP", "MLPConfig", "fit_mlp", "mlp_logit"]

Params = Any


@dataclass(frozen=True)
class MLPConfig:
    """Static settings of the network and its training (defaults: paper Section 5.2).

    Attributes:
        hidden: widths of the ReLU hidden layers.
        epochs: passes over the valid data.
        batch_size: minibatch size; the last minibatch of an epoch may be smaller.
        learning_rate: Adam step size.
    """

    hidden: tuple[int, ...] = (32, 32)
    epochs: int = 1000
    batch_size: int = 32
    learning_rate: float = 1e-3

    def __post_init__(self) -> None:
        if not self.hidden:
            raise ValueError(f"hidden must list positive layer widths, got {self.hidden!r}")
        for width in self.hidden:
            check_int("hidden", width, 1)
        check_int("epochs", self.epochs, 1)
        check_int("batch_size", self.batch_size, 1)
        check_positive("learning_rate", self.learning_rate)


class MLP(nn.Module):
    """ReLU network from the unit cube to a logit; inputs are centred to ``[-1, 1]``."""

    hidden: Sequence[int]

    @nn.compact
    def __call__(self, x: Float[Array, "*batch d"]) -> Float[Array, "*batch"]:
        h = 2.0 * x - 1.0
        for width in self.hidden:
            h = nn.relu(nn.Dense(width)(h))
        return nn.Dense(1)(h)[..., 0]


def mlp_logit(
    config: MLPConfig, params: Params, x: Float[Array, "*batch d"]
) -> Float[Array, "*batch"]:
    """The classifier's logit ``log(pi / (1 - pi))`` at points ``x``."""
    return MLP(config.hidden).apply(params, x)


def fit_mlp(
    key: Array,
    config: MLPConfig,
    x: Float[Array, "n d"],
    z: Float[Array, " n"],
    mask: Bool[Array, " n"],
) -> Params:
    """Train a freshly initialised MLP on the rows of ``(x, z)`` where ``mask`` holds.

    Minimises the binary cross-entropy of ``sigmoid(logit(x))`` against the labels
    ``z`` (Eq. (separation) of the paper gives ``z = [g >= tau]``) with Adam over
    shuffled minibatches; each minibatch loss is the mean over its valid rows.

    Args:
        key: PRNG key for the initial weights and the shuffles.
        config: static network and training settings.
        x: ``(n, d)`` inputs in the unit cube.
        z: ``(n,)`` labels in ``{0, 1}``.
        mask: ``(n,)`` rows that take part; with none, the initial weights come back.

    Returns:
        The trained Flax parameters.
    """
    n, dim = x.shape
    batch = config.batch_size
    max_batches = -(-n // batch)
    module = MLP(config.hidden)
    init_key, shuffle_key = jax.random.split(key)
    params = module.init(init_key, jnp.zeros((1, dim), x.dtype))
    tx = optax.adam(config.learning_rate)
    count = jnp.sum(mask)
    num_batches = (count + batch - 1) // batch
    positions = jnp.arange(batch)

    def loss(params: Params, xb: Array, zb: Array, wb: Array) -> Array:
        bce = optax.sigmoid_binary_cross_entropy(module.apply(params, xb), zb)
        return jnp.sum(wb * bce) / jnp.maximum(jnp.sum(wb), 1.0)

    def epoch(e: Array, carry: tuple[Params, Any]) -> tuple[Params, Any]:
        # Valid rows first, in a fresh random order; padded to whole minibatches.
        keys = jax.random.uniform(jax.random.fold_in(shuffle_key, e), (n,))
        order = jnp.argsort(jnp.where(mask, keys, 2.0))
        order = jnp.pad(order, (0, max_batches * batch - n))

        def step(b: Array, carry: tuple[Params, Any]) -> tuple[Params, Any]:
            params, opt_state = carry
            rows = jax.lax.dynamic_slice(order, (b * batch,), (batch,))
            weight = (b * batch + positions < count).astype(x.dtype)
            grads = jax.grad(loss)(params, x[rows], z[rows], weight)
            updates, opt_state = tx.update(grads, opt_state, params)
            return optax.apply_updates(params, updates), opt_state

        return jax.lax.fori_loop(0, num_batches, step, carry)

    params, _ = jax.lax.fori_loop(0, config.epochs, epoch, (params, tx.init(params)))
    return params
