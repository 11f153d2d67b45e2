"""Every script in examples/ runs at a tiny setting, so an example that breaks fails CI."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TINY = ["--num-samples", "4", "--horizon", "3", "--episode-length", "5", "--num-episodes", "1"]


def load(name: str):
    spec = importlib.util.spec_from_file_location(f"examples_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_example_has_a_test():
    scripts = {p.stem for p in EXAMPLES.glob("*.py")}
    assert scripts == {
        "own_system_cartpole",
        "gym_pendulum",
        "gym_pendulum_host",
        "own_optimiser",
        "minimize",
        "optuna_bore",
    }


def test_own_system_cartpole():
    example = load("own_system_cartpole")
    argv = ["--method", "random", "--iterations", "2", "--num-initial", "0", *TINY]
    result = example.main(argv)
    assert result.task.name == "cartpole" and result.history.g.shape == (1, 1, 2)
    best = result.best["random"]
    assert np.isfinite(best.g) and best.g <= 0  # the reward is a cost, never positive
    assert 0.05 <= best.psi["pole_mass_mean"] <= 1.5 and 0.01 <= best.psi["pole_mass_std"] <= 0.2
    # the env keeps its state's shape and the pole's equations respond to the force
    state = np.zeros(4)
    pushed = example.step(state, np.array([10.0]), np.array([example.TRUE_POLE_MASS]))
    assert pushed.shape == (4,) and pushed[1] > 0 and pushed[3] < 0  # cart right, pole left


def test_gym_pendulum_model_matches_gym():
    example = load("gym_pendulum")
    argv = ["--method", "random", "--iterations", "2", "--num-initial", "0", "--gym-steps", "5"]
    outcome = example.main([*argv, *TINY])
    for run in (outcome["tuned"], outcome["untuned"]):
        assert run["model_error"] < 1e-4 and run["reward_error"] < 1e-4  # state/action mapping
        assert np.isfinite(run["return"]) and run["return"] < 0


def test_gym_pendulum_host_tunes_through_a_python_g():
    example = load("gym_pendulum_host")
    argv = ["--method", "random", "--iterations", "2", "--num-initial", "1", *TINY]
    result = example.main(argv)
    assert result.methods == ("random",) and result.history.g.shape == (1, 1, 2)
    g = result.history.g[0, 0]
    assert np.all(np.isfinite(g)) and np.all(g < 0)  # gym's reward is a cost
    assert result.best["random"].g == np.max(g)


def test_own_optimiser_asks_near_its_best_point():
    example = load("own_optimiser")
    # no shared design: the local search asks its own 3 uniform points, then searches
    argv = ["--against", "random", "--iterations", "5", "--seeds", "1", "--num-initial", "0"]
    result = example.main([*argv, "--step", "0.05", *TINY])
    assert result.methods == ("local-search", "random")
    x, g = result.history.x[0, 0], result.history.g[0, 0]
    for t in range(3, x.shape[0]):
        best = x[np.argmax(np.where(np.isfinite(g[:t]), g[:t], -np.inf))]
        assert np.max(np.abs(x[t] - best)) <= 0.05 + 1e-6  # told values reach its ask


def test_minimize_branin():
    example = load("minimize")
    result = example.main(["--method", "random", "--budget", "6"])
    assert result.success and result.xs.shape == (6, 2)
    assert result.fun == pytest.approx(example.branin(result.x)) and result.fun == result.ys.min()
    assert result.fun >= example.BRANIN_MINIMUM - 1e-6
    assert all(lo <= v <= hi for v, (lo, hi) in zip(result.x, example.BRANIN_BOUNDS, strict=True))


def test_optuna_bore_runs_both_samplers_on_the_mixed_space():
    pytest.importorskip("optuna")
    example = load("optuna_bore")
    studies = example.main(["--method", "random", "--trials", "5", "--startup", "2"])
    assert set(studies) == {"amppi", "tpe"}
    for study in studies.values():
        assert len(study.trials) == 5 and study.best_value >= 0  # the cost's minimum is 0
        assert study.best_params["schedule"] in example.SCHEDULE_COST
        assert 16 <= study.best_params["samples"] <= 4096
