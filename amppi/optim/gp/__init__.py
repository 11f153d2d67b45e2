"""GP-BO, the paper's Gaussian-process baselines (Sec. 5.2), one concept per module.

- :mod:`~amppi.optim.gp.kernels`: the squared exponential and Matérn 5/2 kernels.
- :mod:`~amppi.optim.gp.hyperparameters`: bounds, packing, priors, input warp, prior mean.
- :mod:`~amppi.optim.gp.regression`: targets, posterior, prediction, the homoscedastic fit.
- :mod:`~amppi.optim.gp.heteroscedastic`: the log-quadratic noise model and its MAP fit.
- :mod:`~amppi.optim.gp.acquisition`: log expected improvement beside UCB.
- :mod:`~amppi.optim.gp.options`: the factories' options, one dataclass each.
- :mod:`~amppi.optim.gp.bo`: the optimiser (fit, acquisition, maximisation).
- :mod:`~amppi.optim.gp.factories`: ``gp-homo``, ``gp-hetero`` and the ``-map`` variants.
"""

from amppi.optim.gp.bo import GPState
from amppi.optim.gp.factories import (
    make_gp_hetero,
    make_gp_hetero_map,
    make_gp_homo,
    make_gp_homo_map,
)
from amppi.optim.gp.options import MAP_OPTIONS, GPHeteroOptions, GPHomoOptions, GPOptions

__all__ = [
    "MAP_OPTIONS",
    "GPHeteroOptions",
    "GPHomoOptions",
    "GPOptions",
    "GPState",
    "make_gp_hetero",
    "make_gp_hetero_map",
    "make_gp_homo",
    "make_gp_homo_map",
]
