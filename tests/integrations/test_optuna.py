"""AmppiSampler inside real Optuna studies: quality, encodings, directions, failures,
continuation and the budget.

The model-based tests share one optimiser size (``bore-mlp-local``, 2-D, budget 20, 5
start-up trials), so the module compiles its rebuild-and-ask once.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

optuna = pytest.importorskip("optuna")

from optuna.distributions import (  # noqa: E402
    CategoricalDistribution,
    FloatDistribution,
    IntDistribution,
)
from optuna.trial import TrialState  # noqa: E402

from amppi.integrations.optuna import (  # noqa: E402
    AmppiSampler,
    _compiled_ask,
    decode,
    encode,
    width,
)

BUDGET, STARTUP = 20, 5
pytestmark = pytest.mark.xdist_group("optuna_sampler")  # one worker compiles the ask once


@pytest.fixture(autouse=True)
def quiet_optuna():
    verbosity = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    yield
    optuna.logging.set_verbosity(verbosity)


def bore(seed: int = 0, **kwargs) -> AmppiSampler:
    return AmppiSampler(
        "bore-mlp-local", budget=BUDGET, seed=seed, n_startup_trials=STARTUP, **kwargs
    )


def quadratic(trial) -> float:
    x = trial.suggest_float("x", -5.0, 5.0)
    y = trial.suggest_float("y", -5.0, 5.0)
    return (x - 1.0) ** 2 + (y + 2.0) ** 2


def params(study) -> list[dict]:
    return [trial.params for trial in study.trials]


class CountingSampler(optuna.samplers.RandomSampler):
    """A RandomSampler that records which trials it sampled."""

    def __init__(self, seed: int) -> None:
        super().__init__(seed=seed)
        self.trials: list[int] = []

    def sample_independent(self, study, trial, param_name, param_distribution):
        self.trials.append(trial.number)
        return super().sample_independent(study, trial, param_name, param_distribution)


def test_bore_beats_random_search_on_a_quadratic_at_equal_budget():
    ours, theirs = [], []
    for seed in range(5):
        study = optuna.create_study(sampler=bore(seed))
        study.optimize(quadratic, n_trials=BUDGET)
        ours.append(study.best_value)
        study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=seed))
        study.optimize(quadratic, n_trials=BUDGET)
        theirs.append(study.best_value)
    ours, theirs = np.array(ours), np.array(theirs)
    # measured: mean 0.34 against 1.28, better on 5 of 5 seeds
    assert ours.mean() < 0.5 * theirs.mean(), (ours, theirs)
    assert np.sum(ours < theirs) >= 4, (ours, theirs)


def test_maximize_and_minimize_make_the_same_asks_for_the_negated_objective():
    minimised = optuna.create_study(sampler=bore(), direction="minimize")
    minimised.optimize(quadratic, n_trials=12)
    maximised = optuna.create_study(sampler=bore(), direction="maximize")
    maximised.optimize(lambda trial: -quadratic(trial), n_trials=12)
    assert params(minimised) == params(maximised)
    assert maximised.best_value == -minimised.best_value
    # the model's asks (trials 5..11) move towards the minimum of the quadratic
    startup = min(t.value for t in minimised.trials[:STARTUP])
    assert minimised.best_value < 0.5 * startup
    # every ask of both studies ran one compilation (the count and the keys are traced)
    compiled = _compiled_ask("bore-mlp-local", 2, BUDGET, (("num_initial", STARTUP),))
    assert compiled._cache_size() == 1


def test_a_study_continued_by_a_new_sampler_makes_the_asks_of_an_unbroken_run():
    enqueued = {"x": 0.5, "y": -1.5}

    def run(samplers):
        storage = optuna.storages.InMemoryStorage()
        study = optuna.create_study(storage=storage, study_name="s", sampler=samplers[0])
        study.optimize(quadratic, n_trials=8)
        study = optuna.load_study(storage=storage, study_name="s", sampler=samplers[1])
        study.enqueue_trial(enqueued)  # the user's own point enters the model
        study.optimize(quadratic, n_trials=5)
        return study

    same = bore(seed=3)
    unbroken = run([same, same])
    continued = run([bore(seed=3), bore(seed=3)])
    assert len(unbroken.trials) == 13 and unbroken.trials[8].params == enqueued
    assert params(continued) == params(unbroken)
    other_seed = run([bore(seed=3), bore(seed=4)])
    assert params(other_seed)[9:] != params(unbroken)[9:]  # the keys come from the seed


def test_failed_and_pruned_trials_never_enter_the_model():
    def objective(trial):
        value = quadratic(trial)
        if trial.number == 6:
            raise RuntimeError("the simulator crashed")
        if trial.number == 7:
            return math.nan
        if trial.number == 8:
            raise optuna.TrialPruned()
        if trial.number == 9:
            return math.inf  # COMPLETE, but not finite
        return value

    study = optuna.create_study(sampler=bore())
    study.optimize(objective, n_trials=10, catch=(RuntimeError,))
    states = [trial.state for trial in study.trials]
    assert states[6:9] == [TrialState.FAIL, TrialState.FAIL, TrialState.PRUNED]
    assert states.count(TrialState.COMPLETE) == 7 and study.trials[9].value == math.inf

    # The same study with those four trials elsewhere: the next ask is the same.
    moved = optuna.create_study(sampler=bore())
    for trial in study.trials:
        if trial.number < 6:
            moved.add_trial(trial)
        else:
            moved.add_trial(
                optuna.trial.create_trial(
                    params={"x": 5.0, "y": 5.0},
                    distributions=trial.distributions,
                    state=trial.state,
                    value=trial.value,
                )
            )
    study.optimize(quadratic, n_trials=1)
    moved.optimize(quadratic, n_trials=1)
    assert moved.trials[-1].params == study.trials[-1].params


def test_every_distribution_decodes_inside_its_range_and_round_trips():
    distributions = [
        FloatDistribution(-2.0, 3.0),
        FloatDistribution(1e-4, 1.0, log=True),
        FloatDistribution(0.0, 1.0, step=0.25),
        IntDistribution(-3, 4),
        IntDistribution(1, 1000, log=True),
        IntDistribution(0, 10, step=5),
        CategoricalDistribution(["a", "b", None, 3]),
    ]
    grid = np.linspace(0.0, 1.0, 401)
    for distribution in distributions:
        if isinstance(distribution, CategoricalDistribution):
            values = [decode(distribution, corner) for corner in np.eye(4)]
            assert values == list(distribution.choices)
        else:
            values = [decode(distribution, np.array([u])) for u in grid]
            assert values[0] == pytest.approx(distribution.low, rel=1e-12)
            assert values[-1] == pytest.approx(distribution.high, rel=1e-12)
        for value in values:
            assert distribution._contains(distribution.to_internal_repr(value)), value
            unit = encode(distribution, value)
            assert unit.shape == (width(distribution),) and np.all((0 <= unit) & (unit <= 1))
            again = decode(distribution, unit)
            if isinstance(distribution, FloatDistribution) and distribution.step is None:
                assert again == pytest.approx(value, rel=1e-9)
            else:
                assert again == value and type(again) is type(value)
    # a linear int: a uniform point picks each value with equal probability
    values, counts = np.unique(
        [decode(IntDistribution(-3, 4), [u]) for u in grid[:-1]], return_counts=True
    )
    assert values.tolist() == list(range(-3, 5)) and np.all(counts == 50)
    assert encode(FloatDistribution(0.0, 1.0), 7.0) == 1.0  # an enqueued value out of range


def test_a_mixed_search_space_is_sampled_relatively_within_bounds():
    def objective(trial):
        lr = trial.suggest_float("lr", 1e-5, 1e-1, log=True)
        units = trial.suggest_int("units", 8, 512, log=True)
        layers = trial.suggest_int("layers", 1, 4)
        dropout = trial.suggest_float("dropout", 0.0, 0.5, step=0.1)
        act = trial.suggest_categorical("act", ["relu", "tanh", "elu"])
        fixed = trial.suggest_int("fixed", 3, 3)  # single-valued: never in the model
        return math.log10(lr) ** 2 + layers + dropout + units / 512 + (act == "tanh") + fixed

    independent = CountingSampler(seed=0)
    sampler = AmppiSampler(
        "random", budget=12, seed=0, n_startup_trials=2, independent_sampler=independent
    )
    study = optuna.create_study(sampler=sampler)
    study.optimize(objective, n_trials=12)
    assert set(independent.trials) == {0, 1}  # the start-up trials only
    for trial in study.trials:
        p = trial.params
        assert 1e-5 <= p["lr"] <= 1e-1 and isinstance(p["lr"], float)
        assert 8 <= p["units"] <= 512 and isinstance(p["units"], int)
        assert p["layers"] in (1, 2, 3, 4) and p["act"] in ("relu", "tanh", "elu")
        assert (
            0.0 <= p["dropout"] <= 0.5 and abs(p["dropout"] * 10 - round(p["dropout"] * 10)) < 1e-8
        )
        assert p["fixed"] == 3
    space = sampler.infer_relative_search_space(study, study.trials[-1])
    assert list(space) == ["act", "dropout", "layers", "lr", "units"]

    by_choice = AmppiSampler("random", budget=12, categorical="independent")
    assert "act" not in by_choice.infer_relative_search_space(study, study.trials[-1])


def test_a_dynamic_parameter_is_sampled_independently_with_a_warning(caplog):
    def objective(trial):
        x = trial.suggest_float("x", 0.0, 1.0)
        if trial.number >= 3:
            x += trial.suggest_float(f"extra{trial.number}", 0.0, 1.0)
        return x

    study = optuna.create_study(sampler=AmppiSampler("random", budget=6, n_startup_trials=2))
    with caplog.at_level(logging.WARNING, logger="amppi.integrations.optuna"):
        study.optimize(objective, n_trials=5)
    warned = [r.getMessage() for r in caplog.records if "sampled independently" in r.message]
    assert len(warned) == 2 and "'extra3' in trial 3" in warned[0]


def test_the_budget_is_enforced_with_a_clear_error():
    study = optuna.create_study(sampler=AmppiSampler("random", budget=6, n_startup_trials=2))
    study.optimize(quadratic, n_trials=6)  # the budget's trials
    with pytest.raises(ValueError, match=r"budget=6, and trial 6 would be asked with 6"):
        study.optimize(quadratic, n_trials=1)
    assert study.trials[-1].state == TrialState.FAIL


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(method="nosuch"), "unknown optimiser 'nosuch'"),
        (dict(method="bore-mlp", nosuch=1), "unknown option 'nosuch'"),
        (dict(num_initial=3), "pass n_startup_trials"),
        (dict(n_startup_trials=30), r"n_startup_trials must be <= budget \(20\)"),
        (dict(budget=0), "budget must be an int >= 1"),
        (dict(categorical="ordinal"), "categorical must be one of onehot, independent"),
        (dict(method="bore-mlp", hidden=[8, 8]), "options must be hashable"),
    ],
)
def test_invalid_settings_are_refused_at_construction(kwargs, message):
    kwargs = {"budget": BUDGET, **kwargs}
    with pytest.raises(ValueError, match=message):
        AmppiSampler(**kwargs)


def test_multi_objective_studies_are_refused():
    study = optuna.create_study(sampler=bore(), directions=["minimize", "minimize"])
    with pytest.raises(ValueError, match="multi-objective"):
        study.optimize(lambda trial: (quadratic(trial), 0.0), n_trials=1)
