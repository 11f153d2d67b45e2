"""Every optimiser beats random search on Branin at 50 evaluations (mean over seeds)."""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from amppi.optim import NAMES
from benchmarks.synthetic import BRANIN, make_scan_run, objective, simple_regret
from tests.optim.conftest import factory

BUDGET, SEEDS = 50, 8
# Lighter model fits than the paper's defaults, to fit CI's budget; the GP settings give the
# same mean regret as the defaults here (0.194 and 0.193 over these 8 seeds).
GP_FAST = dict(fit_restarts=2, fit_steps=30, acq_samples=256, acq_restarts=4, acq_steps=20)
# The BORE variants keep their defaults. The paper's BORE-MLP (Algorithm 3 as described:
# multi-start argmax of the classifier, no local screen) does not beat random search here:
# mean regret 2.64 against 1.09 (measured 2026-12-16); its improved variant
# bore-mlp-local, which screens Gaussian perturbations of the best point first, does. The
# expected failure is strict, so a change that makes the paper's method pass is seen.
PAPER_BORE_MLP_LOSES = pytest.mark.xfail(
    strict=True, reason="the paper's BORE-MLP: 2.64 against random's 1.09 on noise-free Branin"
)
QUALITY_OPTIONS = {
    "gp-homo": GP_FAST,
    "gp-hetero": {**GP_FAST, "svi_steps": 100},
}
# Noise-free Branin keeps the comparison stable with few seeds.
PROBLEM = dataclasses.replace(BRANIN, noise_std=lambda x: jnp.zeros(x.shape[:-1]))


@functools.cache
def mean_regret(name: str) -> float:
    """Mean simple regret over SEEDS runs; one compiled run, looped over seeds.

    A Python loop over seeds beats ``vmap`` here: under ``vmap`` the classifiers'
    training loops run to the longest member and compile much more slowly.
    """
    opt = factory(name)(PROBLEM.box.ndim, BUDGET, **QUALITY_OPTIONS.get(name, {}))
    run = jax.jit(make_scan_run(opt, objective(PROBLEM), BUDGET))
    regrets = [
        simple_regret(PROBLEM, *run(key)) for key in jax.random.split(jax.random.key(0), SEEDS)
    ]
    return float(np.mean(regrets))


@pytest.mark.slow
@pytest.mark.parametrize(
    "name",
    [
        pytest.param(n, marks=PAPER_BORE_MLP_LOSES) if n == "bore-mlp" else n
        for n in NAMES
        if n != "random"
    ],
)
def test_beats_random_search_on_branin(name: str) -> None:
    regret, baseline = mean_regret(name), mean_regret("random")
    print(f"{name}: mean regret {regret:.3f}, random {baseline:.3f}")
    assert regret < 0.8 * baseline
