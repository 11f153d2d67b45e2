"""The same seed gives bit-identical results on the CPU in a fresh process."""

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]

SCRIPT = """
from amppi.workarounds import xla_flags
xla_flags.configure()
import jax, numpy as np
from amppi.envs import make
from amppi.outer_loop import EvalConfig, make_evaluate
from amppi.optim import registry
from amppi.outer_loop import make_run

task = make("pendulum")
evaluate = jax.jit(make_evaluate(task, EvalConfig(num_episodes=2, episode_length=20)))
g, metrics = evaluate(jax.random.key(3), *task.decode(jax.numpy.full(4, 0.4)))
run = jax.jit(make_run(task, [registry.make("random", 4, 3)], [0], 3,
                       EvalConfig(num_episodes=2, episode_length=10)))
result = run(jax.random.key(7))
print(np.asarray(g).tobytes().hex(), np.asarray(metrics.returns).tobytes().hex(),
      np.asarray(result.g).tobytes().hex(), np.asarray(result.x).tobytes().hex())
"""


def fresh_process_output() -> str:
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    return done.stdout.strip()


def test_fresh_processes_give_bit_identical_results():
    first, second = fresh_process_output(), fresh_process_output()
    assert first and first == second
