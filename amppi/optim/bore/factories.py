"""The BORE methods of the registry: the paper's ``bore-mlp`` and ``bore-rf`` and our
``bore-mlp-local`` and ``bore-rf-cap``, each :func:`~amppi.optim.bore.optimiser.make_bore`
with its classifier and search."""

from __future__ import annotations

import math
from typing import Any

from amppi.optim.acquisition import (
    EvolutionConfig,
    GradientConfig,
    maximise_by_evolution,
    maximise_by_gradient,
)
from amppi.optim.base import (
    Optimiser,
    forwards_options,
)
from amppi.optim.bore.optimiser import Classifier, make_bore
from amppi.optim.classifiers.forest import ForestConfig, fit_forest, forest_probability
from amppi.optim.classifiers.mlp import MLPConfig, fit_mlp, mlp_logit

__all__ = ["make_bore_mlp", "make_bore_mlp_local", "make_bore_rf", "make_bore_rf_cap"]


def _mlp_classifier(net: MLPConfig, search: GradientConfig) -> Classifier:
    """The MLP trained by :func:`fit_mlp`, its logit maximised by gradient ascent."""
    return Classifier(
        fit=lambda key, x, z, mask: fit_mlp(key, net, x, z, mask),
        propose=lambda key, params, incumbents: maximise_by_gradient(
            key, search, lambda x: mlp_logit(net, params, x), incumbents
        ),
        score=lambda params, x: mlp_logit(net, params, x),
    )


def _forest_classifier(forest: ForestConfig, search: EvolutionConfig) -> Classifier:
    """The forest grown by :func:`fit_forest`, its ``pi`` maximised by evolution."""
    return Classifier(
        fit=lambda key, x, z, mask: fit_forest(key, forest, x, z, mask),
        propose=lambda key, params, incumbents: maximise_by_evolution(
            key, search, lambda x: forest_probability(params, x), incumbents
        ),
        score=forest_probability,
    )


@forwards_options(make_bore)
def make_bore_mlp(
    dim: int,
    budget: int,
    *,
    hidden: tuple[int, ...] = (32, 32),
    epochs: int = 1000,
    batch_size: int = 32,
    learning_rate: float = 1e-3,
    num_candidates: int = 2048,
    num_starts: int = 8,
    ascent_steps: int = 50,
    ascent_learning_rate: float = 0.05,
    saturation: float = math.inf,
    num_local: int = 0,
    local_scale: float = 0.1,
    **bore_options: Any,
) -> Optimiser:
    """BORE-MLP as the paper describes it (Algorithm 3, Sec. 5.2).

    The classifier: 2 hidden layers of 32 ReLU units, a sigmoid output, binary
    cross-entropy, Adam, batch size 32, 1000 epochs (Sec. 5.2); Adam's step
    ``learning_rate = 1e-3``, which the paper does not give, is Adam's and Keras's
    default. ``argmax pi(x)`` is searched as the argmax of the logit (the same point:
    the sigmoid is increasing, and the logit's gradient does not vanish where ``pi``
    saturates) by multi-start projected Adam ascent: ``num_candidates = 2048`` uniform
    points are screened and the ascent (``ascent_steps = 50`` steps of
    ``ascent_learning_rate = 0.05``) starts from the best ``num_starts = 8`` of them
    and from the ``num_incumbents`` best observed points; the best end point is asked.
    The paper asks for the argmax by a global search and gives no search settings;
    these are ours (a screen and restarts like the reference implementation's
    multi-start), not tuned on the paper's tasks. A ReLU network's logit grows without
    bound away from the data, so this argmax often lies on the cube's boundary; the
    capped variant is :func:`make_bore_mlp_local`.

    Args:
        dim, budget: as in :func:`make_bore`.
        hidden, epochs, batch_size, learning_rate: the MLP and its Adam training
            (:class:`~amppi.optim.classifiers.mlp.MLPConfig`).
        num_candidates, num_starts, ascent_steps, ascent_learning_rate, saturation,
            num_local, local_scale: the screen and the multi-start ascent
            (:class:`~amppi.optim.acquisition.GradientConfig`); ``saturation = inf``
            and ``num_local = 0`` (no cap, no local screen) are the paper's plain argmax.
        **bore_options: the keyword options of :func:`make_bore`, with its defaults.
    """
    net = MLPConfig(tuple(hidden), epochs, batch_size, learning_rate)
    search = GradientConfig(
        num_candidates,
        num_starts,
        ascent_steps,
        ascent_learning_rate,
        saturation,
        num_local,
        local_scale,
    )
    return make_bore(dim, budget, _mlp_classifier(net, search), **bore_options)


@forwards_options(make_bore_mlp)
def make_bore_mlp_local(
    dim: int,
    budget: int,
    *,
    num_incumbents: int = 1,
    saturation: float = 5.0,
    num_local: int = 256,
    local_scale: float = 0.1,
    **options: Any,
) -> Optimiser:
    """BORE-MLP with a capped logit and a local screen (ours, beside the paper's).

    What it adds to :func:`make_bore_mlp`, whose other defaults it keeps:

    - the score maximised is ``min(logit(x), saturation)`` with ``saturation = 5``
      (``pi >= 0.993``): every near-certain positive is a maximiser and the first
      screened one is asked, instead of the extreme of an extrapolating logit on the
      cube's faces; with far fewer epochs than 1000 the logits stay below the cap and
      the argmax returns to the boundary;
    - ``num_local = 256`` Gaussian perturbations (std ``local_scale = 0.1``) of the
      ``num_incumbents = 1`` best observed point are screened ahead of the uniform
      points, so that when one reaches the cap the ask refines the best point inside
      the positive region rather than a uniform point of a region that is mostly
      extrapolation.

    The defaults were chosen on the synthetic benchmarks (``docs/provenance.md``).

    Args:
        dim, budget: as in :func:`make_bore`.
        num_incumbents, saturation, num_local, local_scale: as in :func:`make_bore_mlp`.
        **options: the other options of :func:`make_bore_mlp` and :func:`make_bore`.
    """
    return make_bore_mlp(
        dim,
        budget,
        num_incumbents=num_incumbents,
        saturation=saturation,
        num_local=num_local,
        local_scale=local_scale,
        **options,
    )


@forwards_options(make_bore)
def make_bore_rf(
    dim: int,
    budget: int,
    *,
    num_trees: int = 50,
    depth: int = 8,
    num_split_candidates: int = 16,
    num_candidates: int = 1024,
    num_elites: int = 16,
    num_children: int = 8,
    num_rounds: int = 4,
    scale: float = 0.1,
    saturation: float = math.inf,
    **bore_options: Any,
) -> Optimiser:
    """BORE-RF as the paper describes it (Algorithm 3, Sec. 5.2: 50 trees).

    The classifier is a random forest of ``num_trees = 50`` (the paper's); the paper
    gives no tree settings, and ``depth = 8`` with ``num_split_candidates = 16``
    random splits per node (extremely randomised trees) are ours, not tuned.
    ``argmax pi(x)`` is searched by random search over ``num_candidates = 1024``
    uniform points, then ``num_rounds = 4`` rounds of Gaussian perturbation (std
    ``scale = 0.1``, halving each round) of the ``num_elites = 16`` best points and of
    the ``num_incumbents`` best observed points, ``num_children = 8`` each; these
    search settings are ours, not tuned. The forest's exact maximum is the small box
    where most trees vote positive, next to the best observations; the capped variant
    is :func:`make_bore_rf_cap`.

    Args:
        dim, budget: as in :func:`make_bore`.
        num_trees, depth, num_split_candidates: the forest
            (:class:`~amppi.optim.classifiers.forest.ForestConfig`).
        num_candidates, num_elites, num_children, num_rounds, scale, saturation: the
            random and evolutionary search
            (:class:`~amppi.optim.acquisition.EvolutionConfig`); ``saturation = inf``
            is the paper's plain argmax.
        **bore_options: the keyword options of :func:`make_bore`, with its defaults.
    """
    forest = ForestConfig(num_trees, depth, num_split_candidates)
    search = EvolutionConfig(
        num_candidates, num_elites, num_children, num_rounds, scale, saturation
    )
    return make_bore(dim, budget, _forest_classifier(forest, search), **bore_options)


@forwards_options(make_bore_rf)
def make_bore_rf_cap(
    dim: int,
    budget: int,
    *,
    saturation: float = 0.8,
    min_distance: float = 0.02,
    **options: Any,
) -> Optimiser:
    """BORE-RF with a capped ``pi`` and a near-duplicate filter (ours, beside the paper's).

    What it adds to :func:`make_bore_rf`, whose other defaults it keeps:

    - the score maximised is ``min(pi(x), saturation)`` with ``saturation = 0.8``:
      every point that 80 % of the trees call positive is a maximiser and a random one
      is asked, where the plain argmax makes BORE-RF a slow local search that crawls
      from the first good point;
    - ``min_distance = 0.02``: an argmax within 0.02 of a told point is replaced by a
      uniform point (the reference implementation's duplicate check), which mends the
      runs in which the positives and the asks collapse into one cluster.

    The defaults were chosen on the synthetic benchmarks (``docs/provenance.md``).

    Args:
        dim, budget: as in :func:`make_bore`.
        saturation: as in :func:`make_bore_rf`.
        min_distance: as in :func:`make_bore`.
        **options: the other options of :func:`make_bore_rf` and :func:`make_bore`.
    """
    return make_bore_rf(dim, budget, saturation=saturation, min_distance=min_distance, **options)
