"""The sweep's command line: one flag per :class:`~amppi.study.config.SweepConfig`
field (:data:`FLAGS`, with its help), :func:`parse_args`, and the ``amppi-sweep`` /
``python -m experiments.sweep`` entry :func:`main`.

This module imports neither JAX nor the library's compute modules: ``--help`` and every
error argparse finds (an unknown flag, a value of the wrong type, a choice not offered)
answer at once. The names and defaults ``--help`` shows are restated here
(:data:`SYSTEMS`, :data:`METHODS`, :data:`EXECUTORS`, :data:`INITIAL_DESIGNS`,
:data:`DEFAULTS`), equal to the library's (``amppi.envs.NAMES``,
``amppi.optim.registry.NAMES``, ``amppi.study.executors.NAMES``,
``amppi.outer_loop.INITIAL_DESIGNS``, SweepConfig's field defaults), which
``tests/experiments/test_entry_points.py`` checks. Building the
:class:`~amppi.study.config.SweepConfig` (which validates the rest, building every
optimiser for every system) imports the library.

``--fast-compile`` (or ``AMPPI_FAST_COMPILE=1`` in the environment) is resolved while the
arguments are read, before JAX starts: ``import amppi`` has set the CPU's XLA flags by
then, and :func:`amppi.workarounds.xla_flags.enable_fast_compile` adds LLVM's level 1 to
them (and to the environment of the processes the sweep starts).
"""

from __future__ import annotations

import argparse
import ast
import warnings
from typing import TYPE_CHECKING

from amppi.defaults import NUM_INITIAL
from amppi.study.programs import program
from amppi.workarounds import xla_flags

if TYPE_CHECKING:
    from amppi.study.config import SweepConfig

__all__ = [
    "DEFAULTS",
    "EXECUTORS",
    "FLAGS",
    "INITIAL_DESIGNS",
    "METHODS",
    "SYSTEMS",
    "check_args",
    "parse_args",
    "parse_option",
]

#: ``amppi.envs.NAMES``: the systems ``--systems`` may name.
SYSTEMS = ("pendulum", "half_cheetah", "fetch_reach", "panda_reach")
#: ``amppi.optim.registry.NAMES``: the optimisers ``--methods`` may name, in its order.
METHODS = (
    "random",
    "bore-mlp",
    "bore-rf",
    "gp-homo",
    "gp-hetero",
    "tpe",
    "cmaes",
    "bore-mlp-local",
    "bore-rf-cap",
    "gp-homo-map",
    "gp-hetero-map",
)
#: ``amppi.study.executors.NAMES``.
EXECUTORS = ("local", "ray")
#: ``amppi.outer_loop.INITIAL_DESIGNS``.
INITIAL_DESIGNS = ("uniform", "worst")
#: ``amppi.study.config.EXIT_TIME_BUDGET``: the exit status of a sweep stopped by its budget.
_EXIT_TIME_BUDGET = 3

#: Each SweepConfig field's default, by field name (``amppi.study.config.SweepConfig``'s).
DEFAULTS: dict[str, object] = {
    "systems": ("pendulum",),
    "methods": ("random", "bore-mlp"),
    "seeds": 2,
    "iterations": 10,
    "num_episodes": 10,
    "num_samples": None,
    "horizon": None,
    "episode_length": None,
    "out": "runs/default",
    "options": (),
    "system_options": (),
    "progress": True,
    "executor": "local",
    "address": None,
    "stall_timeout": 900.0,
    "chunk_iterations": 1,
    "time_budget": None,
    "num_initial": NUM_INITIAL,
    "initial_design": "uniform",
    "batch": 1,
    "fast_compile": False,
}


def _names(text: str) -> tuple[str, ...]:
    return tuple(part.strip() for part in text.split(",") if part.strip())


def _option_value(text: str) -> object:
    """``amppi.optim.registry.option_value``: a Python literal where ``text`` reads as
    one, else the text itself."""
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def parse_option(text: str) -> tuple[str, str, object]:
    """``--set METHOD.KEY=VALUE`` as ``(method, key, value)``, the value a Python literal
    where it reads as one (:func:`amppi.optim.registry.option_value`)."""
    head, sep, value = text.partition("=")
    method, dot, key = head.partition(".")
    if not (sep and dot and method and key):
        raise argparse.ArgumentTypeError(f"expected METHOD.KEY=VALUE, got {text!r}")
    return method, key, _option_value(value)


#: ``(flag, argparse keywords)``: one row per SweepConfig field, in --help's order; a row
#: without a default takes :data:`DEFAULTS`'.
FLAGS: tuple[tuple[str, dict], ...] = (
    (
        "--systems",
        dict(
            type=_names,
            help=f"comma-separated systems, from: {', '.join(SYSTEMS)} (default: pendulum)",
        ),
    ),
    (
        "--methods",
        dict(
            type=_names,
            help=f"comma-separated optimisers, from: {', '.join(METHODS)} "
            f"(default: {','.join(DEFAULTS['methods'])}); 'all' selects every one",
        ),
    ),
    ("--seeds", dict(type=int, help="number of seeds, run as seeds 0..N-1 (default: %(default)s)")),
    (
        "--iterations",
        dict(
            type=int,
            help="iterations per run, n in Algorithm 3, the initial design's included "
            "(paper: 50; with --batch 1, the evaluations per method; default: %(default)s)",
        ),
    ),
    (
        "--num-episodes",
        dict(type=int, help="episodes n_e averaged per evaluation of g (paper section 5.4: 10)"),
    ),
    (
        "--num-samples",
        dict(type=int, help="MPPI rollouts K per control step (default: Table 1's M per system)"),
    ),
    ("--horizon", dict(type=int, help="MPPI horizon T (default: Table 1's per system)")),
    (
        "--episode-length",
        dict(type=int, help="control steps per episode (default: 200; Panda 480)"),
    ),
    (
        "--out",
        dict(help="output folder; a rerun into it skips finished cells (default: %(default)s)"),
    ),
    (
        "--set",
        dict(
            dest="options",
            type=parse_option,
            action="append",
            default=[],
            metavar="METHOD.KEY=VALUE",
            help="an optimiser option, e.g. --set bore-mlp.epochs=200 (repeatable)",
        ),
    ),
    (
        "--system-option",
        dict(
            dest="system_options",
            type=parse_option,
            action="append",
            default=[],
            metavar="SYSTEM.KEY=VALUE",
            help="a system option, passed to amppi.envs.make: e.g. --system-option "
            "half_cheetah.solver=default (MuJoCo's own Newton 100 / 50 instead of the chosen "
            "fast setting) or panda_reach.cost=storm (repeatable)",
        ),
    ),
    (
        "--no-progress",
        dict(dest="progress", action="store_false", help="do not show progress bars"),
    ),
    (
        "--executor",
        dict(
            choices=EXECUTORS,
            help="local: run here, sharded over this host's devices; ray: one task per system on "
            "a Ray cluster, the local run's rows (default: %(default)s)",
        ),
    ),
    (
        "--stall-timeout",
        dict(
            type=float,
            metavar="SECONDS",
            help="restart the sweep (it resumes) when no chunk of iterations (--chunk-"
            "iterations) has finished for this long (or 10x the longest idle wait for a chunk "
            "so far) while the process sat idle: jaxlib's CPU runtime can hang in a long "
            "scan; 0 never restarts (default: %(default)s)",
        ),
    ),
    (
        "--num-initial",
        dict(
            type=int,
            metavar="N",
            help="initial design: N uniform points per seed, the same for every method, "
            "evaluated once and told to each before its first ask; 0: each method draws its "
            "own (default: %(default)s)",
        ),
    ),
    (
        "--initial-design",
        dict(
            choices=INITIAL_DESIGNS,
            help="uniform: the N points are the first N iterations; worst: of the N points only "
            "the one with the lowest g is told, as iteration 0, so every method starts at the "
            "same worst point (the paper's Figure 3) (default: %(default)s)",
        ),
    ),
    (
        "--batch",
        dict(
            type=int,
            metavar="Q",
            help="candidates each method asks per iteration after the initial design "
            "(amppi.optim.batch), all methods x Q evaluated in one batched call; a cell "
            "then has one row per evaluation, its iteration and batch_index; 1: Algorithm 3 "
            "(default: %(default)s)",
        ),
    ),
    (
        "--chunk-iterations",
        dict(
            type=int,
            metavar="N",
            help="iterations per compiled chunk, at most: the chunks are of one length, the "
            "largest that divides the iterations left, so one program runs them all; the "
            "run's carry is checkpointed and the progress bar, the stall watchdog and the "
            "rows' elapsed_s are updated after each, so a killed or stopped sweep resumes "
            "from its last chunk (default: %(default)s)",
        ),
    ),
    (
        "--time-budget",
        dict(
            type=float,
            metavar="SECONDS",
            help="stop cleanly after the last chunk that fits in this many seconds (estimated "
            f"from the chunks so far), with exit status {_EXIT_TIME_BUDGET}; rerun the same "
            "command to resume (default: no budget)",
        ),
    ),
    (
        "--fast-compile",
        dict(
            action="store_true",
            help="compile at LLVM's optimisation level 1 on the CPU (XLA's "
            f"{xla_flags.FAST_COMPILE_FLAGS}): about half the compile, the same run time, "
            "but other rounding, which MPPI's closed loop amplifies (g differs by up to a "
            "few percent per evaluation), so the rows are not the default's: the run's "
            "settings record the mode and a resume under the other mode is refused. CPU "
            f"only (a GPU build ignores it), --executor local only. {xla_flags.FAST_COMPILE}"
            "=1 in the environment does the same, here and for amppi.tune and "
            "amppi.optim.minimize in Python (set it before JAX starts; docs/sweep.md)",
        ),
    ),
    (
        "--address",
        dict(
            help="the Ray cluster for --executor ray: HOST:PORT, ray://HOST:10001, 'auto' (the "
            "cluster this machine belongs to) or 'local' (start a private one for this run)"
        ),
    ),
)


def _defaults() -> dict:
    """Each SweepConfig field's default (:data:`DEFAULTS`), a fresh dict."""
    return dict(DEFAULTS)


def _help_with_default(keywords: dict, default: object) -> dict:
    """``keywords`` with ``(default: ...)`` added to a help that does not name its default
    (left as it is for switches and for defaults of None or nothing)."""
    text = keywords.get("help", "")
    if (
        "default" in text
        or default is None
        or default == ()
        or keywords.get("action") in ("store_true", "store_false")
    ):
        return keywords
    return {**keywords, "help": f"{text} (default: %(default)s)"}


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=program("sweep"),
        description="Tune MPPI's temperature, noise and Gamma model distribution with each "
        "optimiser on the paper's systems (Algorithm 3), and write results, Figure 3, Table 2 "
        "and their statistics.",
    )
    for flag, keywords in FLAGS:
        dest = keywords.get("dest", flag[2:].replace("-", "_"))
        default = keywords.get("default", DEFAULTS[dest])
        parser.add_argument(flag, **{"default": default, **_help_with_default(keywords, default)})
    return parser


def _compile_mode(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Resolve ``args.fast_compile``: asked for by ``--fast-compile`` or
    ``AMPPI_FAST_COMPILE=1``, it is turned on here (before JAX starts) where it applies,
    and read as off, with a warning, where it does not (a GPU build, ``AMPPI_XLA_FLAGS=0``)."""
    if not (args.fast_compile or xla_flags.fast_compile()):
        return
    try:
        args.fast_compile = xla_flags.enable_fast_compile()
    except RuntimeError as error:
        parser.error(f"--fast-compile: {error}")
    if not args.fast_compile:
        warnings.warn(
            "--fast-compile applies to CPU runs whose XLA flags amppi sets: with a CUDA "
            f"plugin installed or {xla_flags.OPT_OUT}=0 it is ignored, and the run compiles "
            "and records the default mode",
            RuntimeWarning,
            stacklevel=2,
        )


def _read(argv: list[str] | None) -> tuple[argparse.ArgumentParser, argparse.Namespace]:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.methods == ("all",):
        args.methods = METHODS
    _compile_mode(parser, args)
    return parser, args


def check_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line as argparse reads it, without importing JAX: ``--help`` prints
    and exits 0; an unknown flag, a badly typed value or a choice not offered prints
    usage and exits 2. The values are not validated further (:func:`parse_args` does).
    Fast compile, if asked for, is turned on here (:func:`_compile_mode`): call it
    before JAX starts."""
    return _read(argv)[1]


def parse_args(argv: list[str] | None = None) -> SweepConfig:
    """Parse the command line into a validated :class:`SweepConfig` (exit 2 on bad input)."""
    parser, args = _read(argv)
    from amppi.study.config import SweepConfig  # imports the library, and JAX

    try:
        return SweepConfig(
            **{
                **vars(args),
                "options": tuple(args.options),
                "system_options": tuple(args.system_options),
            }
        )
    except ValueError as error:
        parser.error(str(error))
