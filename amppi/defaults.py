"""Defaults that more than one part of amppi uses, each set once here.

The optimisers' own initial design, the initial design a run's methods share
(:class:`amppi.outer_loop.builder.RunPlan`, ``amppi.tune``) and the sweep's
``--num-initial`` all start from :data:`NUM_INITIAL`.
"""

__all__ = ["NUM_INITIAL"]

#: Uniform points before a model is used: an optimiser's own initial design, and the
#: design every method of a run shares unless told otherwise.
NUM_INITIAL = 5
