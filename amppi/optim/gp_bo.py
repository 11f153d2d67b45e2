"""The GP-BO optimisers under their first module name; they live in :mod:`amppi.optim.gp`
(:mod:`~amppi.optim.gp.factories`, :mod:`~amppi.optim.gp.bo`,
:mod:`~amppi.optim.gp.options`), and every name stays importable from here."""

from amppi.optim.gp.acquisition import log_expected_improvement
from amppi.optim.gp.bo import GPModel, GPState, make_gp, model_keys
from amppi.optim.gp.factories import (
    make_gp_hetero,
    make_gp_hetero_map,
    make_gp_homo,
    make_gp_homo_map,
    map_variant,
)
from amppi.optim.gp.options import (
    ACQ_SAMPLERS,
    ACQ_STARTS,
    ACQUISITIONS,
    HYPERPARAMETERS,
    MAP_OPTIONS,
    PAPER_PRETRAIN_POINTS,
    REFITS,
    GPHeteroOptions,
    GPHomoOptions,
    GPOptions,
)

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
    "GPModel",
    "GPOptions",
    "GPState",
    "log_expected_improvement",
    "make_gp",
    "make_gp_hetero",
    "make_gp_hetero_map",
    "make_gp_homo",
    "make_gp_homo_map",
    "map_variant",
    "model_keys",
]
