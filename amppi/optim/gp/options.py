"""The options of the GP-BO baselines, one frozen dataclass per factory, validated when built.

:class:`GPOptions` holds what ``gp-homo`` and ``gp-hetero`` share; :class:`GPHomoOptions`
and :class:`GPHeteroOptions` add their own. The factories
(:func:`~amppi.optim.gp.factories.make_gp_homo`,
:func:`~amppi.optim.gp.factories.make_gp_hetero`) take these fields as keyword options.
Defaults are the paper's model (squared exponential, maximum marginal likelihood on 400
pre-collected points, UCB with ``delta = 3``) and search budgets checked on the synthetic
benchmarks (``benchmarks/optimisers.py``), never on the sweep's Figure 3;
``docs/provenance.md`` says how each alternative was chosen.
"""

from __future__ import annotations

from dataclasses import dataclass

from amppi.checks import (
    check_choice,
    check_int,
    check_non_negative,
    check_positive,
)
from amppi.defaults import NUM_INITIAL
from amppi.optim.gp.hyperparameters import HYPER_PRIORS, INPUT_WARPS, PRIOR_MEANS
from amppi.optim.gp.kernels import KERNELS

__all__ = [
    "ACQUISITIONS",
    "ACQ_SAMPLERS",
    "ACQ_STARTS",
    "HYPERPARAMETERS",
    "MAP_OPTIONS",
    "PAPER_PRETRAIN_POINTS",
    "REFITS",
    "GPHeteroOptions",
    "GPHomoOptions",
    "GPOptions",
]

#: ``hyperparameters`` options: fitted once on pre-collected points (the paper's), or on the
#: run's own data while it runs (``refit`` then says how often).
HYPERPARAMETERS = ("pretrained", "online")
#: The paper's number of pre-collected points (Sec. 5.2, "BO methods").
PAPER_PRETRAIN_POINTS = 400
#: ``refit`` options (``hyperparameters="online"``): at every ask, or once on the first data.
REFITS = ("always", "once")
#: ``acquisition`` options: the paper's UCB (delta = 3) or log expected improvement.
ACQUISITIONS = ("ucb", "logei")
#: ``acq_sampler`` options: the points scored before L-BFGS, uniform or scrambled Sobol.
ACQ_SAMPLERS = ("uniform", "sobol")
#: ``acq_starts`` options: L-BFGS from the best-scored points, or a roulette draw.
ACQ_STARTS = ("top", "roulette")


@dataclass(frozen=True, kw_only=True)
class GPOptions:
    """What the GP-BO baselines share.

    Attributes:
        num_initial: uniform random points before the GP is used.
        delta: the UCB balance factor (the paper's 3).
        acquisition: ``"ucb"`` (the paper's) or ``"logei"``
            (:func:`~amppi.optim.gp.acquisition.log_expected_improvement`; ``delta`` unused).
        kernel: ``"se"`` (the paper's squared exponential) or ``"matern52"``.
        hyper_prior: ``"flat"`` (bounded maximum marginal likelihood) or
            ``"informative"`` (MAP, :func:`~amppi.optim.gp.hyperparameters.log_prior`).
        hyperparameters: ``"pretrained"`` (the paper's: fitted once on
            ``pretrain_points`` pre-collected evaluations given through
            ``Optimiser.pretrain`` (:func:`amppi.optim.pretraining.pretrain_states`), then
            held fixed, the run's targets standardised with those points' mean and std, the
            model used from the first valid point) or ``"online"`` (fitted on the run's own
            data, as ``refit`` says). An optimiser never given its points fits as
            ``"online"`` with ``refit="always"``; its state's ``pretrained`` says which.
        pretrain_points: the number of pre-collected points (the paper's 400).
        refit: with ``"online"``: ``"always"`` (every ask) or ``"once"`` (the first model
            ask, then kept).
        fit_restarts: starts of the (homoscedastic) hyper-parameter fit.
        fit_steps: L-BFGS iterations per fit start.
        acq_sampler: ``"uniform"`` or ``"sobol"`` (shifted scrambled Sobol): the points
            scored to choose the acquisition's starts.
        acq_samples: the number of those points.
        acq_starts: ``"top"`` (the best scored points) or ``"roulette"`` (the best, then a
            draw by ``exp(acq - max acq)``, as Optuna's GP sampler).
        acq_restarts: L-BFGS starts of the acquisition maximisation, the best observed
            point included (``<= acq_samples + 1``).
        acq_steps: L-BFGS iterations per acquisition start.
        prior_mean: ``"zero"`` (the paper's) or ``"quadratic"``: ``m0 - c |x - 1/2|^2``,
            ``c > 0`` and ``m0`` fitted with the kernel
            (:func:`~amppi.optim.gp.hyperparameters.prior_mean_at`).

    Raises:
        ValueError: naming the field, for a value out of range or not among its choices.
    """

    num_initial: int = NUM_INITIAL
    delta: float = 3.0
    acquisition: str = "ucb"
    kernel: str = "se"
    hyper_prior: str = "flat"
    hyperparameters: str = "pretrained"
    pretrain_points: int = PAPER_PRETRAIN_POINTS
    refit: str = "always"
    fit_restarts: int = 5
    fit_steps: int = 50
    acq_sampler: str = "uniform"
    acq_samples: int = 1024
    acq_starts: str = "top"
    acq_restarts: int = 10
    acq_steps: int = 30
    prior_mean: str = "zero"

    def __post_init__(self) -> None:
        check_choice("kernel", self.kernel, tuple(KERNELS))
        check_choice("hyper_prior", self.hyper_prior, HYPER_PRIORS)
        check_int("fit_restarts", self.fit_restarts, 1)
        check_int("fit_steps", self.fit_steps, 1)
        check_choice("prior_mean", self.prior_mean, PRIOR_MEANS)
        check_non_negative("delta", self.delta)
        check_choice("acquisition", self.acquisition, ACQUISITIONS)
        check_choice("hyperparameters", self.hyperparameters, HYPERPARAMETERS)
        check_int("pretrain_points", self.pretrain_points, 2)
        check_choice("refit", self.refit, REFITS)
        check_choice("acq_sampler", self.acq_sampler, ACQ_SAMPLERS)
        check_choice("acq_starts", self.acq_starts, ACQ_STARTS)
        for name in ("acq_samples", "acq_restarts", "acq_steps"):
            check_int(name, getattr(self, name), 1)
        if self.acq_restarts > self.acq_samples + 1:
            raise ValueError(
                f"acq_restarts must be <= acq_samples + 1 ({self.acq_samples + 1}), "
                f"got {self.acq_restarts!r}"
            )


@dataclass(frozen=True, kw_only=True)
class GPHomoOptions(GPOptions):
    """``gp-homo``'s options: :class:`GPOptions` and these.

    Attributes:
        input_warp: ``"none"`` (the paper's) or ``"kumaraswamy"``: each input through a
            Kumaraswamy CDF fitted with the kernel
            (:func:`~amppi.optim.gp.hyperparameters.kumaraswamy_warp`, Snoek et al. 2014).
        acq_margin: the acquisition is maximised over ``[m, 1 - m]^d`` only (0: the whole
            cube), so no ask lies on a face; ``0 <= m < 0.5``.
    """

    input_warp: str = "none"
    acq_margin: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        check_choice("input_warp", self.input_warp, INPUT_WARPS)
        check_non_negative("acq_margin", self.acq_margin)
        if self.acq_margin >= 0.5:
            raise ValueError(f"acq_margin must be < 0.5, got {self.acq_margin!r}")


@dataclass(frozen=True, kw_only=True)
class GPHeteroOptions(GPOptions):
    """``gp-hetero``'s options: :class:`GPOptions` and the noise model's MAP fit.

    Attributes:
        svi_steps: Adam steps of the MAP fit (numpyro SVI).
        svi_learning_rate: Adam's learning rate.
    """

    svi_steps: int = 300
    svi_learning_rate: float = 0.05

    def __post_init__(self) -> None:
        super().__post_init__()
        check_int("svi_steps", self.svi_steps, 1)
        check_positive("svi_learning_rate", self.svi_learning_rate)


#: The options the ``-map`` variants change (:func:`~amppi.optim.gp.factories.map_variant`),
#: chosen on the synthetic benchmarks (``docs/provenance.md``), never on the sweep's Figure 3.
MAP_OPTIONS = {
    "hyperparameters": "online",
    "hyper_prior": "informative",
    "acq_sampler": "sobol",
    "acq_samples": 2048,
    "acq_starts": "roulette",
    "prior_mean": "quadratic",
}
