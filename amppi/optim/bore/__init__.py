"""BORE: Bayesian optimisation by density-ratio estimation with a probabilistic classifier.

Paper Sections 2.3 and 4.2, Algorithm 3. At every ask after ``num_initial`` initial
points (uniform points it asks for, or a design told before the first ask):

1. ``gamma_t = gamma_1 - (t - 1) / (n - 1) (gamma_1 - gamma_n)`` (linear decay), where
   ``t`` is the 1-based index of the point being asked *counting the initial points*
   (``t = count + 1``, so the schedule spans the whole budget ``n``), or a fixed
   ``gamma``;
2. ``tau`` is the ``gamma_t``-quantile of the valid observations, ``gamma_t = P(g >= tau)``,
   and ``z_k = [g_k >= tau]`` (Eq. (separation));
3. a classifier ``pi(x) ~ p(z = 1 | x)`` is trained from scratch (fresh weights from the
   key) on every valid observation, and ``x_t = argmax pi(x)`` over the unit cube
   (Eq. (max_acquisition)), found by a multi-start search; ``pi ~ gamma r_gamma`` is the
   gamma-relative density ratio (Eq. (relativeratio)).

The model-ranked final choice (``Optimiser.recommend``): the classifier fitted as the
next ask would fit it (the gamma of the point being asked, ``t = count + 1``), and the
told point with a finite ``g`` it scores highest (the MLP's logit, the forest's ``pi``;
ties to the larger ``g``); the best observed point until the ask would use the model
(past the initial design, with a positive and a negative label; ``random_rate``'s coin is
an exploration choice of the ask, not part of that rule).

Failed (non-finite) observations never enter the quantile or the labels. While the
valid observations do not hold both a positive and a negative label (for instance all
evaluations failed), ``ask`` falls back to a uniform random point.

The paper's methods, under the paper's names:

- ``bore-mlp`` (:func:`make_bore_mlp`): the MLP of Sec. 5.2, its logit (same argmax as
  ``pi``) maximised by multi-start projected gradient ascent from the best of a uniform
  screen and from the best observed points;
- ``bore-rf`` (:func:`make_bore_rf`): a random forest of 50 trees, ``pi`` maximised by
  random search then elitist perturbation.

Our variants beside them, each a registry name of its own:

- ``bore-mlp-local`` (:func:`make_bore_mlp_local`): the logit capped (a random
  near-certain positive is asked, not the extreme of an extrapolating score), and a
  local screen around the best observed point ahead of the uniform one;
- ``bore-rf-cap`` (:func:`make_bore_rf_cap`): the forest's ``pi`` capped, and a
  near-duplicate filter.

Two options of the BORE authors' reference implementation, off in the paper's methods:
an argmax within ``min_distance`` of a told point (a near-duplicate) is replaced by a
uniform random point, and with probability ``random_rate`` so is any ask
(epsilon-greedy). How the variants' defaults were chosen: ``docs/provenance.md``.

Modules: :mod:`~amppi.optim.bore.labels` (gamma, tau, z), :mod:`~amppi.optim.bore.optimiser`
(:func:`make_bore` over any classifier), :mod:`~amppi.optim.bore.factories` (the
registry's four BORE methods).
"""

from amppi.optim.bore.factories import (
    make_bore_mlp,
    make_bore_mlp_local,
    make_bore_rf,
    make_bore_rf_cap,
)
from amppi.optim.bore.labels import gamma_schedule, labels, upper_quantile
from amppi.optim.bore.optimiser import Classifier, make_bore

__all__ = [
    "Classifier",
    "gamma_schedule",
    "labels",
    "make_bore",
    "make_bore_mlp",
    "make_bore_mlp_local",
    "make_bore_rf",
    "make_bore_rf_cap",
    "upper_quantile",
]
