"""``amppi.tune``'s compiled programs across processes (:mod:`amppi.tuning.compiled`,
issue 40): a default call's programs hold no host callback and, for a system by name,
are kept by :mod:`amppi.compile_cache`, so that the same call in a second process loads
them (compiles nothing) and gives the same history, in ``$JAX_CACHE_DIR`` with JAX's own
cache unconfigured (the store switched on: ``AMPPI_COMPILE_STORE=1``); a user's Env is
never stored; the history equals the per-iteration callback path's
(``progress="iteration"``, tune's default before)."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from tests.experiments.test_sweep_compile import REPO

TUNED = textwrap.dedent(
    """
    import json, sys
    from amppi import compile_cache
    import amppi
    from amppi.envs import Env, pendulum

    seen = {"loaded": 0, "compiled": 0}
    load, compile_and_store = compile_cache.load, compile_cache.compile_and_store

    def counted_load(where, key):
        program = load(where, key)
        seen["loaded"] += program is not None
        return program

    def counted_compile(lowered, keys, where):
        seen["compiled"] += len(lowered)
        return compile_and_store(lowered, keys, where)

    compile_cache.load, compile_cache.compile_and_store = counted_load, counted_compile
    sizes = dict(num_samples=4, horizon=3, episode_length=5, num_episodes=1, iterations=3,
                 seeds=2, num_initial=1)
    out = {}

    def run(name, system, progress=True, chunk_iterations=1, **fields):
        result = amppi.tune(system, "random", progress=progress,
                            chunk_iterations=chunk_iterations, **sizes, **fields)
        out[name] = {"seen": dict(seen), "history": [a.tolist() for a in result.history]}

    run("named", "pendulum")
    if sys.argv[1] == "user":  # pendulum's own functions as a user's Env: never stored
        task = amppi.envs.make("pendulum")
        own = {f: getattr(task, f) for f in ("action_low", "action_high", "true_theta",
               "temperature_range", "noise_std_range", "theta_mean_ranges", "theta_std_ranges")}
        run("user", Env(pendulum.reset, pendulum.step, pendulum.reward), **own)
    else:  # the per-iteration callback in one chunk, as tune's default was
        run("per iteration", "pendulum", progress="iteration", chunk_iterations=None)
    print(json.dumps(out))
    """
)


# Two tune processes, the first compiled cold, each compiling one more run (about 40-60 s
# on the loaded 2 cores)
@pytest.mark.slow
def test_a_second_process_loads_tune_s_programs_and_the_history_is_the_callback_path_s(
    tmp_path,
):
    cache = tmp_path / "cache"

    def tune_process(then: str) -> dict:
        done = subprocess.run(
            [sys.executable, "-c", TUNED, then],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=600,
            # JAX's own cache left unset, as in a user's script: amppi's folder is used
            env=os.environ
            | {"JAX_PLATFORMS": "cpu", "JAX_CACHE_DIR": str(cache), "AMPPI_COMPILE_STORE": "1"},
        )
        assert done.returncode == 0, done.stderr
        return json.loads(done.stdout.strip().splitlines()[-1])

    cold = tune_process("user")
    assert cold["named"]["seen"] == {"loaded": 0, "compiled": 2}  # init and advance(1)
    assert cold["user"]["seen"] == cold["named"]["seen"]  # the user's Env: no store at all
    assert len(list((cache / "amppi-executables").glob("*.pkl"))) == 2
    warm = tune_process("per iteration")
    assert warm["named"]["seen"] == {"loaded": 2, "compiled": 0}  # nothing traced
    # the callback's programs are compiled, never stored nor looked up
    assert warm["per iteration"]["seen"] == warm["named"]["seen"]
    assert len(list((cache / "amppi-executables").glob("*.pkl"))) == 2
    history = cold["named"]["history"]
    assert np.isfinite(history[1]).all()  # g
    for other in (cold["user"], warm["named"], warm["per iteration"]):
        assert other["history"] == history
