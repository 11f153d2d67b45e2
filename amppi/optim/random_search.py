"""Random search: every point is drawn uniformly from the unit cube."""

from __future__ import annotations

from jaxtyping import Array, Float

from amppi.optim.base import Observations, Optimiser, check_sizes, observing, uniform

__all__ = ["make_random"]


def make_random(dim: int, budget: int, *, num_initial: int = 0) -> Optimiser:
    """Uniform random search over ``[0, 1]^dim``: our control (the paper has none).

    It has no tuned setting: every ask is a uniform point, whatever was told before.

    Args:
        dim: search-space dimension ``d``.
        budget: number of evaluations, the capacity of the observation buffer.
        num_initial: accepted so that every factory takes the same arguments; the
            initial design (asked or told) is recorded like every other point, and
            every ask is uniform, so it changes nothing.

    Returns:
        An :class:`~amppi.optim.base.Optimiser` whose state is the
        :class:`~amppi.optim.base.Observations` buffer.
    """
    check_sizes(dim, budget, num_initial)

    def ask(key: Array, state: Observations) -> tuple[Float[Array, " d"], Observations]:
        return uniform(key, dim), state

    return observing(dim, budget, ask)
