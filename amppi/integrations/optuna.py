"""Any optimiser of :mod:`amppi.optim` as an Optuna sampler: :class:`AmppiSampler`.

    import optuna
    from amppi.integrations.optuna import AmppiSampler

    sampler = AmppiSampler("bore-mlp", budget=50, seed=0)
    study = optuna.create_study(sampler=sampler, direction="minimize")
    study.optimize(objective, n_trials=50)

Needs the ``optuna`` extra (``pip install -e ".[optuna]"``). The sampler follows Optuna's
own model-based samplers (``GPSampler``, ``TPESampler``):

- **Relative search space**: the intersection of the distributions of the completed
  trials (:class:`optuna.search_space.IntersectionSearchSpace`), without single-valued
  ones. The first trial, the ``n_startup_trials`` that follow, and every parameter outside
  that space (a dynamic or conditional one) are sampled by ``independent_sampler``
  (``RandomSampler(seed)`` by default), with a warning after the start-up trials unless
  ``warn_independent_sampling=False``.
- **Encoding** into the optimiser's unit cube, one coordinate per parameter (a
  categorical one gets one per choice), in the order of the parameter names: a float is
  linear in ``[low, high]``, or linear in ``[log low, log high]`` with ``log=True``; an
  int or a float with ``step`` is its grid index, ``[0, 1]`` cut into one bin per grid
  value (a uniform point picks each value with equal probability, as ``RandomSampler``
  does); a log-scaled int is linear in ``[log(low - 1/2), log(high + 1/2)]`` and rounded
  (Optuna's own transform). A categorical is one-hot: a told trial is the corner of its
  choice, and an asked point picks the choice of its largest coordinate; so every choice
  is equally likely under a uniform point, and the model sees no order between choices.
  ``categorical="independent"`` leaves categoricals to ``independent_sampler`` instead.
  A told value outside its range (an enqueued trial) is clipped to the cube.
- **Direction**: our optimisers maximise ``g``; a minimised study's values are negated.
  Multi-objective studies are refused.
- **What the model learns from**: the completed trials (``TrialState.COMPLETE``) with a
  finite value that hold every parameter of the relative space, in trial-number order.
  Failed and pruned trials never enter it (DESIGN's non-finite rule), nor do running ones
  (no constant liar: parallel workers' asks differ only by their keys).
- **State**: nothing is kept between trials. Each relative sample rebuilds the
  optimiser's state from ``seed`` and those trials (``init``, then one ``tell`` per
  trial, inside one jitted ``lax.scan``) and asks with a key folded from ``seed`` and the
  trial number. So a study continued later, by a new sampler with the same seed and
  options, or with trials the user enqueued or added, gets the suggestions an unbroken
  run would have made. What an optimiser keeps from its own asks is therefore not kept:
  a GP's previous hyper-parameter fit as one start of the next fit (``refit="once"``
  refits at every ask here), CMA-ES's pending unmirrored step (a told point enters as
  ``(x - m) / sigma``).
- **Budget**: the state has fixed-capacity buffers, so the sampler is built with a
  ``budget``: the number of trials the study will run (BORE's gamma schedule spans it).
  A relative sample with ``budget`` or more completed trials to learn from raises
  ``ValueError``. The jitted rebuild-and-ask compiles once per (method, options, budget,
  encoded dimension), shared by every sampler in the process: a study compiles once, and
  again only if its relative search space changes.
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optuna
from jaxtyping import Array, Float, Int
from optuna.distributions import (
    BaseDistribution,
    CategoricalDistribution,
    FloatDistribution,
    IntDistribution,
)
from optuna.samplers import BaseSampler, RandomSampler
from optuna.study import Study, StudyDirection
from optuna.trial import FrozenTrial, TrialState

from amppi.optim import registry
from amppi.optim.base import Optimiser, check_int

__all__ = ["CATEGORICAL_ENCODINGS", "AmppiSampler", "decode", "encode", "width"]

_logger = logging.getLogger(__name__)

#: How a categorical parameter is handled: one-hot coordinates, or the independent sampler.
CATEGORICAL_ENCODINGS = ("onehot", "independent")


def width(distribution: BaseDistribution) -> int:
    """The number of unit-cube coordinates of ``distribution``: its choices for a
    categorical, else 1."""
    if isinstance(distribution, CategoricalDistribution):
        return len(distribution.choices)
    return 1


def _grid_size(distribution: FloatDistribution | IntDistribution) -> int:
    """The number of values of a stepped float or a linear int."""
    return int(round((distribution.high - distribution.low) / distribution.step)) + 1


def _log_int_range(distribution: IntDistribution) -> tuple[float, float]:
    return math.log(distribution.low - 0.5), math.log(distribution.high + 0.5)


def encode(distribution: BaseDistribution, value: Any) -> np.ndarray:
    """``value`` (Optuna's external representation) as ``(width,)`` coordinates in ``[0, 1]``.

    See the module docstring for each distribution's map; a value outside the range is
    clipped to the cube.
    """
    if isinstance(distribution, CategoricalDistribution):
        unit = np.zeros(len(distribution.choices))
        unit[int(distribution.to_internal_repr(value))] = 1.0
        return unit
    v = float(distribution.to_internal_repr(value))
    low, high = float(distribution.low), float(distribution.high)
    if isinstance(distribution, IntDistribution) and distribution.log:
        lo, hi = _log_int_range(distribution)
        u = (math.log(max(v, low)) - lo) / (hi - lo)
    elif distribution.step is not None:
        n = _grid_size(distribution)
        u = (round((v - low) / distribution.step) + 0.5) / n
    elif distribution.log:
        u = (math.log(max(v, low)) - math.log(low)) / (math.log(high) - math.log(low))
    else:
        u = (v - low) / (high - low)
    return np.array([min(max(u, 0.0), 1.0)])


def decode(distribution: BaseDistribution, unit: np.ndarray) -> Any:
    """The value of ``distribution`` at ``(width,)`` coordinates ``unit`` in ``[0, 1]``:
    a float, an int, or one of a categorical's choices, always inside the distribution."""
    unit = np.clip(np.asarray(unit, dtype=float), 0.0, 1.0)
    if isinstance(distribution, CategoricalDistribution):
        return distribution.choices[int(np.argmax(unit))]
    u = float(unit[0])
    low, high = distribution.low, distribution.high
    if isinstance(distribution, IntDistribution) and distribution.log:
        lo, hi = _log_int_range(distribution)
        return int(min(max(round(math.exp(lo + u * (hi - lo))), low), high))
    if distribution.step is not None:
        n = _grid_size(distribution)
        value = low + min(math.floor(u * n), n - 1) * distribution.step
        return int(value) if isinstance(distribution, IntDistribution) else min(value, high)
    if distribution.log:
        value = math.exp(math.log(low) + u * (math.log(high) - math.log(low)))
    else:
        value = low + u * (high - low)
    return min(max(value, low), high)


def _replay(
    opt: Optimiser,
    key: Array,
    xs: Float[Array, "capacity d"],
    gs: Float[Array, " capacity"],
    count: Int[Array, ""],
) -> Any:
    """``opt.init(key)``, then ``opt.tell`` of the first ``count`` rows, in order."""

    def tell_row(state: Any, row: tuple[Array, Array, Array]) -> tuple[Any, None]:
        index, x, g = row
        state = jax.lax.cond(index < count, lambda s: opt.tell(s, x, g), lambda s: s, state)
        return state, None

    rows = (jnp.arange(xs.shape[0]), xs, gs)
    return jax.lax.scan(tell_row, opt.init(key), rows)[0]


@functools.lru_cache(maxsize=32)
def _compiled_ask(
    method: str, dim: int, budget: int, options: tuple[tuple[str, Any], ...]
) -> Callable[[Array, Array, Array, Array, Array], Array]:
    """The jitted ``ask(init_key, ask_key, xs, gs, count) -> (dim,) x`` of a rebuilt state,
    cached so that every sampler and trial of one size reuses the compilation."""
    opt = registry.make(method, dim, budget, **dict(options))

    def ask(init_key: Array, ask_key: Array, xs: Array, gs: Array, count: Array) -> Array:
        return opt.ask(ask_key, _replay(opt, init_key, xs, gs, count))[0]

    return jax.jit(ask)


class AmppiSampler(BaseSampler):
    """An :mod:`amppi.optim` optimiser (by registry name) as an Optuna sampler.

    Relative sampling encodes the intersection search space into the unit cube and asks
    the optimiser, its state rebuilt from the study's completed trials; the module
    docstring says how each distribution is encoded and what the model learns from.

    Args:
        method: a name of :data:`amppi.optim.registry.NAMES`: the paper's ``"bore-mlp"``,
            ``"bore-rf"``, ``"gp-homo"``, ``"gp-hetero"``, ``"tpe"``, ``"cmaes"``, or a
            variant; the default, ``"bore-mlp-local"``, is :func:`amppi.optim.minimize`'s.
        budget: the number of trials the study will run: the capacity of the optimiser's
            buffers and the length of BORE's gamma schedule. A relative sample with
            ``budget`` or more completed trials to learn from raises ``ValueError``.
        seed: seed of the optimiser's keys and of the default independent sampler
            (``None``: a random one, as Optuna's samplers do).
        n_startup_trials: completed trials sampled by ``independent_sampler`` before the
            optimiser is asked (Optuna's name; its samplers' default, 10); also the
            optimiser's ``num_initial``, so those trials are its initial design.
        independent_sampler: the sampler for the start-up trials and for parameters
            outside the relative search space (``RandomSampler(seed)`` by default).
        categorical: ``"onehot"`` (one coordinate per choice) or ``"independent"``
            (categoricals go to ``independent_sampler``, without a warning).
        warn_independent_sampling: log a warning when a parameter is sampled
            independently after the start-up trials (a categorical under
            ``categorical="independent"`` excepted).
        **options: the optimiser factory's keyword options
            (:func:`amppi.optim.registry.option_names`), hashable values; ``num_initial``
            is ``n_startup_trials``.

    Raises:
        ValueError: an unknown method or option, ``num_initial`` among the options, an
            invalid ``budget``, ``n_startup_trials`` or ``categorical``.

    Example::

        import math

        import optuna
        from amppi.integrations.optuna import AmppiSampler

        def objective(trial):
            x = trial.suggest_float("x", -5.0, 5.0)
            lr = trial.suggest_float("lr", 1e-4, 1e-1, log=True)
            return (x - 1.0) ** 2 + (math.log10(lr) + 2.0) ** 2

        study = optuna.create_study(sampler=AmppiSampler("bore-mlp", budget=40, seed=0))
        study.optimize(objective, n_trials=40)
    """

    def __init__(
        self,
        method: str = "bore-mlp-local",
        *,
        budget: int,
        seed: int | None = None,
        n_startup_trials: int = 10,
        independent_sampler: BaseSampler | None = None,
        categorical: str = "onehot",
        warn_independent_sampling: bool = True,
        **options: Any,
    ) -> None:
        check_int("budget", budget, 1)
        check_int("n_startup_trials", n_startup_trials, 0)
        if n_startup_trials > budget:
            raise ValueError(
                f"n_startup_trials must be <= budget ({budget}), got {n_startup_trials!r}"
            )
        if categorical not in CATEGORICAL_ENCODINGS:
            raise ValueError(
                f"categorical must be one of {', '.join(CATEGORICAL_ENCODINGS)}, "
                f"got {categorical!r}"
            )
        if "num_initial" in options:
            raise ValueError(
                "num_initial is set by n_startup_trials in AmppiSampler; pass n_startup_trials"
            )
        options = {"num_initial": n_startup_trials, **options}
        registry.make(method, 1, budget, **options)  # unknown names and options fail here
        try:
            hash(tuple(options.items()))
        except TypeError as error:
            raise ValueError(
                f"options must be hashable (tuples, not lists), got {options!r}"
            ) from error
        self._method = method
        self._budget = budget
        self._options = tuple(sorted(options.items()))
        self._n_startup_trials = n_startup_trials
        self._categorical = categorical
        self._warn_independent_sampling = warn_independent_sampling
        self._independent_sampler = independent_sampler or RandomSampler(seed=seed)
        self._search_space = optuna.search_space.IntersectionSearchSpace()
        self._seed = self._random_seed() if seed is None else int(seed)

    def __str__(self) -> str:
        return f"AmppiSampler({self._method!r})"

    @staticmethod
    def _random_seed() -> int:
        return int(np.random.default_rng().integers(2**32))

    def reseed_rng(self) -> None:
        """A fresh random seed for the optimiser's keys, and the independent sampler's."""
        self._seed = self._random_seed()
        self._independent_sampler.reseed_rng()

    def infer_relative_search_space(
        self, study: Study, trial: FrozenTrial
    ) -> dict[str, BaseDistribution]:
        """The completed trials' intersection search space, without single-valued
        distributions (and without categoricals under ``categorical="independent"``)."""
        if len(study.directions) != 1:
            raise ValueError("AmppiSampler cannot be used for multi-objective optimisation")
        return {
            name: distribution
            for name, distribution in self._search_space.calculate(study).items()
            if not distribution.single() and not self._is_left_to_independent(distribution)
        }

    def _is_left_to_independent(self, distribution: BaseDistribution) -> bool:
        independent = self._categorical == "independent"
        return independent and isinstance(distribution, CategoricalDistribution)

    def _observations(
        self, study: Study, search_space: dict[str, BaseDistribution]
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(n, d)`` encoded points and ``(n,)`` values to maximise of the completed trials
        with a finite value and every parameter of ``search_space``, in trial order."""
        sign = -1.0 if study.direction == StudyDirection.MINIMIZE else 1.0
        rows, values = [], []
        for told in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
            if not all(name in told.params for name in search_space):
                continue
            if told.value is None or not math.isfinite(told.value):
                continue
            rows.append(
                np.concatenate(
                    [encode(dist, told.params[name]) for name, dist in search_space.items()]
                )
            )
            values.append(sign * told.value)
        dim = sum(width(distribution) for distribution in search_space.values())
        return np.reshape(np.asarray(rows), (len(rows), dim)), np.asarray(values, dtype=float)

    def sample_relative(
        self, study: Study, trial: FrozenTrial, search_space: dict[str, BaseDistribution]
    ) -> dict[str, Any]:
        """The optimiser's ask, decoded; ``{}`` (independent sampling) during start-up.

        Raises:
            ValueError: ``budget`` or more completed trials to learn from.
        """
        if not search_space:
            return {}
        xs, gs = self._observations(study, search_space)
        count, dim = xs.shape
        if count < self._n_startup_trials:
            return {}
        if count >= self._budget:
            raise ValueError(
                f"{self} was built with budget={self._budget}, and trial {trial.number} "
                f"would be asked with {count} completed trials to learn from: a sampler "
                f"serves at most budget trials; build it with a larger budget (the number "
                f"of trials the study will run) to continue this study"
            )
        padded_x = np.zeros((self._budget, dim), np.float32)
        padded_g = np.full((self._budget,), -np.inf, np.float32)
        padded_x[:count], padded_g[:count] = xs, gs
        init_key, ask_root = jax.random.split(jax.random.key(self._seed))
        ask = _compiled_ask(self._method, dim, self._budget, self._options)
        unit = ask(
            init_key,
            jax.random.fold_in(ask_root, trial.number),
            jnp.asarray(padded_x),
            jnp.asarray(padded_g),
            jnp.asarray(count, jnp.int32),
        )
        unit = np.asarray(unit, dtype=float)
        params, start = {}, 0
        for name, distribution in search_space.items():
            stop = start + width(distribution)
            params[name] = decode(distribution, unit[start:stop])
            start = stop
        return params

    def sample_independent(
        self,
        study: Study,
        trial: FrozenTrial,
        param_name: str,
        param_distribution: BaseDistribution,
    ) -> Any:
        """``independent_sampler``'s value, with a warning past the start-up trials."""
        if self._warn_independent_sampling and not self._is_left_to_independent(param_distribution):
            completed = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
            if len(completed) >= max(self._n_startup_trials, 1):
                _logger.warning(
                    "The parameter %r in trial %d is sampled independently by %s instead of "
                    "%s: it is outside the relative search space (a dynamic or conditional "
                    "parameter, or a new one). Pass warn_independent_sampling=False to "
                    "%s if this is intended.",
                    param_name,
                    trial.number,
                    type(self._independent_sampler).__name__,
                    self,
                    type(self).__name__,
                )
        return self._independent_sampler.sample_independent(
            study, trial, param_name, param_distribution
        )

    def before_trial(self, study: Study, trial: FrozenTrial) -> None:
        """The independent sampler's own ``before_trial``."""
        self._independent_sampler.before_trial(study, trial)

    def after_trial(
        self,
        study: Study,
        trial: FrozenTrial,
        state: TrialState,
        values: Sequence[float] | None,
    ) -> None:
        """Nothing of ours to update (the next relative sample reads the study); the
        independent sampler's own ``after_trial``."""
        self._independent_sampler.after_trial(study, trial, state, values)
