"""Diagnose GP-BO runs seed by seed: fitted hyper-parameters, where the asks go, and the
acquisition maximiser's quality (``benchmarks/results/optimisers/gp_search.md``).

Run from the repository root::

    .venv/bin/python -m benchmarks.gp_diagnose --method gp-homo-map --seeds 2 6 8 3

For each seed it runs the benchmark's run (``benchmarks/optimisers.py``: the same keys,
so the same points) and then replays it ask by ask, with the told values, printing for
every model ask: the lengthscales, signal and noise variance of the fit (standardised
units; ``*`` marks a value within 5 % (log scale) of its bound; "true" is the noise
variance in the same units, ``std^2 / var(told g)``), how many of the asked point's
coordinates lie on the cube's faces (within 1e-3), its distance to the nearest earlier
point and to the best observed point, and the UCB at the returned point beside a check
maximiser's (65536 uniform points + L-BFGS from the best 32) and the best observed
point's, and what projected Adam ascent from the asked point gains (a maximiser without
the sine transform, whose gradient vanishes on the faces); then a summary line.
``--no-replay`` prints only each seed's regret, best observed point and how many of its
model asks (after ``num_initial``) have a coordinate on a face (of the searched box
``[m, 1 - m]^d`` with ``acq_margin=m``), then those figures over
the seeds (any registry GP-BO variant and option). The replay is for homoscedastic
variants (``gp-homo``, ``gp-homo-map``) without ``input_warp`` or ``prior_mean``; with
``acquisition=logei`` the UCB columns show log EI.
"""

from __future__ import annotations

import argparse
import math

from amppi.workarounds import xla_flags

xla_flags.configure()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from amppi.optim import make  # noqa: E402
from amppi.optim.acquisition import GradientConfig, maximise_by_gradient  # noqa: E402
from amppi.optim.gp_bo import log_expected_improvement  # noqa: E402
from amppi.optim.gp_regression import (  # noqa: E402
    KERNELS,
    LENGTHSCALE_BOUNDS,
    NOISE_VAR_BOUNDS,
    SIGNAL_VAR_BOUNDS,
    homoscedastic_posterior,
    predict,
    standardise,
    unpack_homoscedastic,
)
from amppi.optim.lbfgs import maximise_on_cube  # noqa: E402
from benchmarks.optimisers import PROBLEMS, parse_method  # noqa: E402
from benchmarks.synthetic import make_scan_run, objective, simple_regret  # noqa: E402

# One uniform start (never the best in practice) and the returned point, 300 Adam steps.
LOCAL = GradientConfig(num_candidates=1, num_starts=1, num_steps=300, learning_rate=0.005)


def _flag(value: float, bounds: tuple[float, float]) -> str:
    low, high = math.log(bounds[0]), math.log(bounds[1])
    near = min(math.log(value) - low, high - math.log(value)) < 0.05 * (high - low)
    return f"{value:.3g}{'*' if near else ''}"


def diagnose(
    spec: str, problem_name: str, seed: int, budget: int, delta: float, replay: bool = True
) -> tuple[float, float, float, int]:
    """Print one seed's diagnosis; return its regret, the fraction of model asks with a
    coordinate on a face, their mean number of face coordinates and the best point's."""
    problem = PROBLEMS[problem_name]
    dim = problem.box.ndim
    name, options = parse_method(spec)
    opt = make(name, dim, budget, **options)
    kernel = KERNELS[options.get("kernel", "se")]
    key = jax.random.split(jax.random.key(0), 10)[seed]  # bench_registry's keys, 10 seeds
    xs, ys = jax.jit(make_scan_run(opt, objective(problem), budget))(key)
    regret = float(simple_regret(problem, xs, ys))
    best = int(jnp.argmax(ys))
    x_best = np.asarray(xs[best])
    x_model = np.asarray(xs)[max(int(options.get("num_initial", 5)), 2) :]
    # With acq_margin m the searched box is [m, 1 - m]^d: its faces count.
    face = float(options.get("acq_margin", 0.0)) + 1e-3
    on_face = np.sum(np.minimum(x_model, 1 - x_model) < face, axis=1)
    best_faces = int(np.sum(np.minimum(x_best, 1 - x_best) < face))
    print(
        f"\n== {spec} {problem_name} seed {seed}: regret {regret:.3f}; best observed point "
        f"(ask {best}) {np.array2string(x_best, precision=2, suppress_small=True)}, "
        f"{best_faces} of {dim} coordinates on a face; model asks with a coordinate on a "
        f"face {np.mean(on_face > 0):.0%}, {on_face.mean():.1f} such coordinates an ask"
    )
    stats = (regret, float(np.mean(on_face > 0)), float(on_face.mean()), best_faces)
    if not replay:
        return stats
    if options.get("input_warp", "none") != "none" or options.get("prior_mean", "zero") != "zero":
        raise ValueError("the replay does not model input_warp or prior_mean; use --no-replay")

    # The run's keys (make_scan_run, then GP-BO's ask).
    init_key, key = jax.random.split(key)
    rounds = jax.random.split(key, budget)
    ask = jax.jit(opt.ask)
    tell = jax.jit(opt.tell)

    @jax.jit
    def acquisition(state, point):
        y, mask = standardise(state.obs)
        post = homoscedastic_posterior(state.obs.x, y, mask, state.hyper, kernel)

        best_y = jnp.max(jnp.where(mask, y, -jnp.inf))

        def ucb(p):  # the method's acquisition: UCB, or log EI with acquisition=logei
            mean, var = predict(post, p, kernel)
            if options.get("acquisition") == "logei":
                return log_expected_improvement(mean, var, best_y)
            return mean + delta * jnp.sqrt(var)

        check = jax.random.uniform(jax.random.key(99), (65536, dim))
        scores = ucb(check)
        starts = check[jax.lax.top_k(scores, 32)[1]]
        best_check, best_value = maximise_on_cube(lambda p: ucb(p[None])[0], starts, 60)
        best_obs = state.obs.x[jnp.argmax(jnp.where(mask, y, -jnp.inf))]
        # Projected Adam ascent (no sine transform) from the returned point: is it a local
        # maximum, or did the transform's vanishing gradient at the faces stop it there?
        local = maximise_by_gradient(
            jax.random.key(98), LOCAL, lambda p: ucb(p[None])[0], point[None]
        )
        mean, var = predict(post, point[None], kernel)
        return {
            "ucb_point": ucb(point[None])[0],
            "mu_point": mean[0],
            "sd_point": jnp.sqrt(var[0]),
            "ucb_check": best_value,
            "ucb_best_obs": ucb(best_obs[None])[0],
            "best_check": best_check,
            "ucb_local": ucb(local[None])[0],
            "local": local,
            "best_obs": best_obs,
        }

    state = opt.init(init_key)
    print(
        " t  lengthscales                               s2     n2      true | face  near  "
        "to_best | UCB pt / chk / best_obs   mu,sd at pt | g      best_g | local gain, faces"
    )
    x_all = np.asarray(xs)
    summary = []
    for t in range(budget):
        ask_key, _ = jax.random.split(rounds[t])
        point, state = ask(ask_key, state)
        drift = float(jnp.max(jnp.abs(point - xs[t])))
        if t >= 5:
            info = jax.tree.map(np.asarray, acquisition(state, xs[t]))
            ls, s2, n2 = (np.asarray(a) for a in unpack_homoscedastic(state.hyper))
            p = x_all[t]
            faces = int(np.sum(np.minimum(p, 1 - p) < 1e-3))
            g_told = np.asarray(ys[:t])
            true_n2 = float(problem.noise_std(problem.box.decode(xs[t]))) ** 2 / g_told.var()
            near = float(np.min(np.linalg.norm(x_all[:t] - p, axis=1)))
            to_best = float(np.linalg.norm(info["best_obs"] - p))
            s2_text = _flag(float(s2), SIGNAL_VAR_BOUNDS)
            n2_text = _flag(float(n2), NOISE_VAR_BOUNDS)
            ucb = f"{info['ucb_point']:.2f} / {info['ucb_check']:.2f} / {info['ucb_best_obs']:.2f}"
            local_faces = int(np.sum(np.minimum(info["local"], 1 - info["local"]) < 1e-3))
            local = f"{info['ucb_local'] - info['ucb_point']:+.3f} {local_faces}"
            print(
                f"{t:2d} "
                + " ".join(_flag(float(v), LENGTHSCALE_BOUNDS) for v in ls).ljust(42)
                + f" {s2_text:6s} {n2_text:7s} {true_n2:.3f} | {faces}   {near:.3f} {to_best:.3f}"
                + f" | {ucb}  {info['mu_point']:+.2f},{info['sd_point']:.2f}"
                + f" | {float(ys[t]):+.3f} {float(jnp.max(ys[: t + 1])):+.3f}"
                + f" | {local}"
                + (f"  (replay drift {drift:.1e})" if drift > 1e-4 else "")
            )
            summary.append(
                (
                    faces,
                    n2 / true_n2,
                    info["ucb_check"] - info["ucb_point"],
                    info["ucb_local"] - info["ucb_point"],
                    local_faces,
                )
            )
        state = tell(state, xs[t], ys[t])
    faces, noise_ratio, shortfall, gain, local_faces = (
        np.array(c) for c in zip(*summary, strict=True)
    )
    print(
        f"summary: asks with a coordinate on a face {np.mean(faces > 0):.0%}, mean such "
        f"coordinates {faces.mean():.1f} of {dim}; fitted / true noise variance median "
        f"{np.median(noise_ratio):.3f}; UCB shortfall to the check maximiser: max "
        f"{shortfall.max():.3f}, asks short by > 0.05: {np.sum(shortfall > 0.05)}; projected "
        f"ascent from the ask: gain median {np.median(gain):.3f}, max {gain.max():.3f}, "
        f"face coordinates {faces.sum()} -> {local_faces.sum()}"
    )
    return stats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--method", default="gp-homo-map")
    parser.add_argument("--problem", default="hartmann6", choices=list(PROBLEMS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[2, 6, 8, 3])
    parser.add_argument("--budget", type=int, default=50)
    parser.add_argument("--delta", type=float, default=3.0, help="the method's UCB delta")
    parser.add_argument(
        "--no-replay", action="store_true", help="only each seed's regret and best point"
    )
    args = parser.parse_args()
    stats = [
        diagnose(args.method, args.problem, seed, args.budget, args.delta, not args.no_replay)
        for seed in args.seeds
    ]
    regret, face_asks, face_coords, best_faces = (np.array(c) for c in zip(*stats, strict=True))
    print(
        f"\nover seeds {args.seeds}: regret mean {regret.mean():.3f}; model asks with a "
        f"coordinate on a face {face_asks.mean():.0%} (per seed {face_asks.min():.0%}-"
        f"{face_asks.max():.0%}), {face_coords.mean():.1f} face coordinates an ask; best point "
        f"on a face in {int(np.sum(best_faces > 0))} of {len(stats)} seeds"
    )


if __name__ == "__main__":
    main()
