"""Every optimiser by name, built through one call: ``make(name, dim, budget, **options)``.

Factories are imported when first asked for (``module:function`` below), so a missing
optional module only fails the name that needs it. The paper's methods keep the paper's
names; our variants are appended after them (a method's position in :data:`NAMES` picks
its random stream in a sweep, so new names go at the end).
"""

from __future__ import annotations

import ast
import importlib
import inspect
from collections.abc import Callable
from typing import Any

from amppi.optim.base import Optimiser

__all__ = ["NAMES", "get", "make", "option_names", "option_value"]

_FACTORIES: dict[str, str] = {
    "random": "amppi.optim.random_search:make_random",
    "bore-mlp": "amppi.optim.bore:make_bore_mlp",
    "bore-rf": "amppi.optim.bore:make_bore_rf",
    "gp-homo": "amppi.optim.gp.factories:make_gp_homo",
    "gp-hetero": "amppi.optim.gp.factories:make_gp_hetero",
    "tpe": "amppi.optim.tpe:make_tpe",
    "cmaes": "amppi.optim.cmaes:make_cmaes",
    "bore-mlp-local": "amppi.optim.bore:make_bore_mlp_local",
    "bore-rf-cap": "amppi.optim.bore:make_bore_rf_cap",
    "gp-homo-map": "amppi.optim.gp.factories:make_gp_homo_map",
    "gp-hetero-map": "amppi.optim.gp.factories:make_gp_hetero_map",
}

#: Every optimiser name, the paper's seven first (``random`` included), then our variants.
NAMES: tuple[str, ...] = tuple(_FACTORIES)


def get(name: str) -> Callable[..., Optimiser]:
    """The factory ``make_<name>(dim, budget, *, num_initial=..., **options)`` of ``name``.

    Raises:
        ValueError: ``name`` is not one of :data:`NAMES`.
    """
    if name not in _FACTORIES:
        raise ValueError(f"unknown optimiser {name!r}; valid names: {', '.join(NAMES)}")
    module, function = _FACTORIES[name].split(":")
    return getattr(importlib.import_module(module), function)


def option_names(name: str) -> tuple[str, ...]:
    """The keyword options the factory of ``name`` accepts, read from its signature.

    A factory that passes ``**options`` on declares them with
    :func:`~amppi.optim.base.forwards_options`, so they are listed too.
    """
    parameters = list(inspect.signature(get(name)).parameters.values())[2:]
    return tuple(p.name for p in parameters if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY))


def make(name: str, dim: int, budget: int, **options: Any) -> Optimiser:
    """Build the optimiser ``name`` maximising over ``[0, 1]^dim`` with ``budget`` evaluations.

    Args:
        name: one of :data:`NAMES`.
        dim: search-space dimension.
        budget: number of evaluations (the state's capacity).
        **options: keyword options of that factory (:func:`option_names`).

    Returns:
        The :class:`~amppi.optim.base.Optimiser`: ``init(key)``, ``ask(key, state) ->
        ((dim,) point, state)``, ``tell(state, (dim,) point, () g)``, all jittable.

    Raises:
        ValueError: unknown ``name`` or option, or sizes/options the factory rejects. A
            factory with an undeclared ``**options`` reports unknown options itself.

    Example (maximise ``g(x) = -|x - 0.3|^2`` with three asks; jit ``ask`` and ``tell``
    in a real loop):
        >>> import jax, jax.numpy as jnp
        >>> opt = make("random", dim=2, budget=3)
        >>> state = opt.init(jax.random.key(0))
        >>> for t in range(3):
        ...     x, state = opt.ask(jax.random.key(t), state)  # x: (2,) in [0, 1]^2
        ...     state = opt.tell(state, x, -jnp.sum((x - 0.3) ** 2))
        >>> state.x.shape, int(state.count)  # random search keeps the Observations
        ((3, 2), 3)
    """
    factory = get(name)
    signature = inspect.signature(factory)
    open_ended = any(p.kind is p.VAR_KEYWORD for p in signature.parameters.values())
    accepted = option_names(name)
    unknown = [key for key in options if key not in accepted]
    if unknown and not open_ended:
        raise ValueError(
            f"unknown option {unknown[0]!r} for optimiser {name!r}; "
            f"valid options: {', '.join(accepted)}"
        )
    bound = signature.bind(dim, budget, **options)
    return factory(*bound.args, **bound.kwargs)


def option_value(text: str) -> object:
    """An option written on a command line: a Python literal (``0.02``, ``None``,
    ``(32, 32)``) when it reads as one, else the text itself (``"elu"``)."""
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text
