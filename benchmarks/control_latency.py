"""Host-synced MPPI control-step latency: amppi, pytorch_mppi and jax_mppi side by side.

A controller that drives a real robot calls one control step at a time and waits for
the action, so the number a roboticist compares first is the wall time of one step
with the observation coming from the host and the action fetched back to it. This
script runs every controller on the same pendulum in one process on one machine:

- the system is gym's Pendulum-v1 (:mod:`amppi.envs.pendulum`, true rod length 1);
  every controller plans with those dynamics and the running cost ``-reward`` on the
  state each step reaches (amppi's Eq. (1) convention, which pytorch_mppi shares;
  jax_mppi scores the state *before* a step, so it is handed
  ``c(s, a) = -reward(f(s, a), a)``, the same cost);
- the same K (``--num-samples``), T (``--horizon``), temperature lambda and noise std
  sigma (pytorch_mppi and jax_mppi take the covariance sigma^2), action bounds +-2;
- each controller keeps its own update rule (amppi and pytorch_mppi: Eq. (2) with the
  clipped noise; jax_mppi: its own ``0.5 eps^T Sigma^-1 eps`` noise cost, unclipped
  noise) and its own plan shift (amppi repeats the last action, the peers append 0);
  amppi also draws a rod length per rollout, theta_k ~ Gamma(mean 1, std
  ``--theta-std``), which the peers cannot;
- each step is timed from the host observation (NumPy) to the host action (NumPy);
  the episodes are interleaved across controllers (episode i of every controller,
  then episode i + 1), so that load on a shared machine hits them alike;
- the swing-up reward (the return of each ``--episode-length`` episode from the same
  start states: hanging at rest, then gym reset draws; the true system stepped outside
  the timed region) shows that no speed
  is bought with control quality.

amppi appears several times: ``amppi realtime`` is :func:`amppi.control.realtime` with
``predraw=False`` (one ahead-of-time compiled program, the key and plan kept on the
device, one transfer each way), ``amppi realtime predraw`` the same with its default
``predraw`` (the next step's random numbers drawn after the action is out),
``amppi jit(step)`` is ``jax.jit(ctrl.step)`` with a ``fold_in`` key made per step (the
issue's measurement), and ``amppi in-scan`` is the same step inside one ``lax.scan``
over the episode, the true system stepped in the scan (not host-synced: the rate a
simulated experiment gets, the issue's in-scan target). The profile table times the
pieces of one amppi step as separately jitted programs on device-resident inputs (noise
draw, theta draws, rollouts, weights and update, shift), the dispatch of a no-op program
with the same arguments, the host-to-device and device-to-host transfers, and candidate
cheaper samplers of the same distributions (other PRNG implementations, Box-Muller
normals). A separately jitted piece also pays its own dispatch, so the pieces add up to
more than the fused step.

Install the peers (not part of amppi's dependencies; jax-mppi 0.3.0 declares Python
>= 3.12 but runs on 3.11, and its CUDA extension is not needed)::

    pip install torch --index-url https://download.pytorch.org/whl/cpu   # CPU-only torch
    pip install pytorch-mppi==0.9.1
    pip install --ignore-requires-python \\
        --config-settings=cmake.define.CMAKE_DISABLE_FIND_PACKAGE_CUDAToolkit=ON jax-mppi==0.3.0

A peer that is not installed is reported as not measured. torch runs with its default
thread count unless ``--torch-threads`` says otherwise (on a loaded 2-core machine its
two threads contend with the load: 15.9 ms a step against 2.5 ms with one thread).

CPU run (the issue's setting) and the GPU run (one command on a GPU machine with the
peers installed; the GPU image has no torch, so carry a CUDA torch wheel, and
pytorch_mppi then runs on ``cuda``)::

    python -m benchmarks.control_latency --num-samples 1000 --horizon 15 \\
        --out benchmarks/results/control_latency/control_latency_cpu
    python -m benchmarks.control_latency --num-samples 1000 --horizon 15 --torch-device cuda \\
        --out benchmarks/results/control_latency/control_latency_gpu

``--period-ms P`` starts each step P ms after the last (a fixed control rate: the idle
time in which ``predraw`` draws); by default the steps run back to back.

``--quick`` shrinks everything (K = 16, T = 4, 2 episodes of 3 steps, no candidate
samplers) for the CPU smoke test. Writes ``OUT.md`` (the tables) and ``OUT.json`` (every
number and version).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
import os
import pathlib
import statistics
import time
from collections.abc import Callable, Sequence
from importlib import metadata

from amppi.workarounds import xla_flags

xla_flags.configure()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from amppi.control import MPPIParams, mppi_weights, realtime, rollout_cost  # noqa: E402
from amppi.distributions import GammaParams, sample_theta  # noqa: E402
from amppi.envs import pendulum  # noqa: E402
from amppi.outer_loop import make_controller  # noqa: E402
from benchmarks.common import machine, median_seconds  # noqa: E402

PEERS = ("amppi", "pytorch_mppi", "jax_mppi")
DISTRIBUTIONS = {"amppi": "amppi", "pytorch_mppi": "pytorch-mppi", "jax_mppi": "jax-mppi"}
TRUE_THETA = np.array([1.0], np.float32)


@dataclasses.dataclass(frozen=True)
class Setting:
    """What every controller is given (lambda, sigma, K, T), and the episodes."""

    num_samples: int
    horizon: int
    temperature: float
    noise_std: float
    theta_std: float
    episode_length: int
    episodes: int
    warmup: int
    seed: int
    period_ms: float = 0.0


@dataclasses.dataclass
class Row:
    """One controller's measurement; milliseconds unless named otherwise."""

    controller: str
    version: str | None
    note: str = ""
    median_ms: float | None = None
    p90_ms: float | None = None
    mean_ms: float | None = None
    timed_steps: int = 0
    mean_return: float | None = None
    returns: list[float] = dataclasses.field(default_factory=list)
    setup_s: float | None = None


class Runner:
    """A controller behind one interface: ``reset(episode)``, ``act(obs) -> action``."""

    name: str
    distribution: str
    note: str = ""

    def reset(self, episode: int) -> None:
        raise NotImplementedError

    def act(self, observation: np.ndarray) -> np.ndarray:
        raise NotImplementedError


def version(distribution: str) -> str | None:
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return None


def amppi_inputs(setting: Setting):
    """The pendulum controller, phi and psi of amppi at ``setting``."""
    task = pendulum.make_task()
    ctrl = make_controller(task, setting.num_samples, setting.horizon)
    params = MPPIParams.create(setting.temperature, setting.noise_std)
    psi = GammaParams.create(TRUE_THETA, [setting.theta_std])
    return ctrl, params, psi


class AmppiRealtime(Runner):
    name, distribution = "amppi realtime", "amppi"
    note = "amppi.control.realtime(predraw=False): AOT-compiled, key and plan on the device"
    predraw = False

    def __init__(self, setting: Setting, example: np.ndarray):
        ctrl, self.params, self.psi = amppi_inputs(setting)
        self.seed = setting.seed
        self.rt = realtime(ctrl, example, self.params, self.psi, predraw=self.predraw)
        self.carry = self.rt.init(jax.random.key(self.seed), self.params, self.psi)
        self.rt.warmup(self.carry, example, setting.warmup)

    def reset(self, episode: int) -> None:
        self.carry = self.rt.init(jax.random.key(self.seed + episode), self.params, self.psi)

    def act(self, observation: np.ndarray) -> np.ndarray:
        action, self.carry = self.rt.step(self.carry, observation)
        return action


class AmppiPredraw(AmppiRealtime):
    name = "amppi realtime predraw"
    note = "amppi.control.realtime (predraw, the default): the next step's draws after the action"
    predraw = True


class AmppiJitStep(Runner):
    name, distribution = "amppi jit(step)", "amppi"
    note = "jax.jit(ctrl.step), a fold_in key dispatched per step"

    def __init__(self, setting: Setting, example: np.ndarray):
        self.ctrl, self.params, self.psi = amppi_inputs(setting)
        self.seed = setting.seed
        self.step = jax.jit(self.ctrl.step)
        self.reset(-1)
        for _ in range(setting.warmup):
            self.act(example)
        self.reset(0)

    def reset(self, episode: int) -> None:
        self.cstate = self.ctrl.init(jax.random.key(0))
        self.key = jax.random.key(self.seed + episode)
        self.t = 0

    def act(self, observation: np.ndarray) -> np.ndarray:
        key = jax.random.fold_in(self.key, self.t)
        self.t += 1
        action, self.cstate, _ = self.step(key, self.cstate, observation, self.params, self.psi)
        return np.asarray(action)


class TorchMPPI(Runner):
    """pytorch_mppi's ``MPPI`` on gym's pendulum, written with torch operations."""

    name, distribution = "pytorch_mppi", "pytorch-mppi"

    def __init__(self, setting: Setting, example: np.ndarray, device: str, threads: int):
        import torch
        from pytorch_mppi import MPPI

        if threads:
            torch.set_num_threads(threads)
        self.note = f"torch {device}, {torch.get_num_threads()} threads"

        self.torch, self.device, self.horizon = torch, device, setting.horizon
        length = float(TRUE_THETA[0])

        def dynamics(state, action):
            th, thdot = state[:, 0], state[:, 1]
            u = torch.clamp(action[:, 0], -pendulum.MAX_TORQUE, pendulum.MAX_TORQUE)
            accel = (
                3 * pendulum.GRAVITY / (2 * length) * torch.sin(th)
                + 3.0 / (pendulum.MASS * length**2) * u
            )
            new_thdot = torch.clamp(
                thdot + accel * pendulum.DT, -pendulum.MAX_SPEED, pendulum.MAX_SPEED
            )
            return torch.stack([th + new_thdot * pendulum.DT, new_thdot], dim=1)

        def running_cost(state, action):
            th, thdot = state[:, 0], state[:, 1]
            u = torch.clamp(action[:, 0], -pendulum.MAX_TORQUE, pendulum.MAX_TORQUE)
            wrapped = ((th + math.pi) % (2 * math.pi)) - math.pi
            return wrapped**2 + 0.1 * thdot**2 + 0.001 * u**2

        torch.manual_seed(setting.seed)
        self.ctrl = MPPI(
            dynamics,
            running_cost,
            nx=2,
            noise_sigma=torch.tensor([[setting.noise_std**2]], dtype=torch.float32),
            num_samples=setting.num_samples,
            horizon=setting.horizon,
            device=device,
            lambda_=setting.temperature,
            u_min=torch.tensor([-pendulum.MAX_TORQUE]),
            u_max=torch.tensor([pendulum.MAX_TORQUE]),
            U_init=torch.zeros(setting.horizon, 1, device=device),
        )
        for _ in range(setting.warmup):
            self.act(example)
        self.reset(0)

    def reset(self, episode: int) -> None:
        self.torch.manual_seed(episode)
        self.ctrl.U = self.torch.zeros(self.horizon, 1, device=self.device)

    def act(self, observation: np.ndarray) -> np.ndarray:
        state = self.torch.tensor(observation, device=self.device)
        return self.ctrl.command(state).cpu().numpy()


class JaxMPPI(Runner):
    """jax_mppi's functional ``create`` / ``command``, the command jitted."""

    name, distribution = "jax_mppi", "jax-mppi"
    note = "jax.jit(jax_mppi.mppi.command), key in its state"

    def __init__(self, setting: Setting, example: np.ndarray):
        from jax_mppi import mppi as jax_mppi

        theta = jnp.asarray(TRUE_THETA)

        def dynamics(state, action):
            return pendulum.step(state, action, theta)

        def running_cost(state, action):  # scored on the state the step reaches
            return -pendulum.reward(pendulum.step(state, action, theta), action, theta)

        self.module, self.seed, self.horizon = jax_mppi, setting.seed, setting.horizon
        self.config, self.state = jax_mppi.create(
            nx=2,
            nu=1,
            noise_sigma=jnp.array([[setting.noise_std**2]]),
            num_samples=setting.num_samples,
            horizon=setting.horizon,
            lambda_=setting.temperature,
            u_min=jnp.array([-pendulum.MAX_TORQUE]),
            u_max=jnp.array([pendulum.MAX_TORQUE]),
            key=jax.random.key(setting.seed),
        )
        self.command = jax.jit(
            lambda state, obs: jax_mppi.command(self.config, state, obs, dynamics, running_cost)
        )
        for _ in range(setting.warmup):
            self.act(example)
        self.reset(0)

    def reset(self, episode: int) -> None:
        key = jax.random.key(self.seed + episode)
        self.state = self.module.reset(self.config, self.state, key)

    def act(self, observation: np.ndarray) -> np.ndarray:
        action, self.state = self.command(self.state, observation)
        return np.asarray(action)


def make_runners(
    peers: Sequence[str],
    setting: Setting,
    example: np.ndarray,
    torch_device: str = "cpu",
    torch_threads: int = 0,
) -> tuple[list[Runner], list[Row]]:
    """Build (compile, warm up) each requested controller; rows for those that failed."""
    builders: dict[str, list[tuple[str, Callable[[], Runner]]]] = {
        "amppi": [
            ("amppi realtime", lambda: AmppiRealtime(setting, example)),
            ("amppi realtime predraw", lambda: AmppiPredraw(setting, example)),
            ("amppi jit(step)", lambda: AmppiJitStep(setting, example)),
        ],
        "pytorch_mppi": [
            ("pytorch_mppi", lambda: TorchMPPI(setting, example, torch_device, torch_threads)),
        ],
        "jax_mppi": [("jax_mppi", lambda: JaxMPPI(setting, example))],
    }
    runners, rows = [], []
    for peer in peers:
        for name, build in builders[peer]:
            start = time.perf_counter()
            try:
                runner = build()
            except ImportError as error:
                rows.append(Row(name, None, note=f"not measured: {error}"))
                continue
            runner.setup_s = time.perf_counter() - start
            runners.append(runner)
    return runners, rows


def start_states(setting: Setting) -> list[np.ndarray]:
    """One start per episode, the same for every controller: hanging at rest first (the
    full swing-up), then draws of gym's reset distribution."""
    theta = jnp.asarray(TRUE_THETA)
    hanging = np.array([np.pi, 0.0], np.float32)
    drawn = [
        np.asarray(pendulum.reset(jax.random.key(setting.seed + 1000 + i), theta))
        for i in range(1, setting.episodes)
    ]
    return [hanging, *drawn]


def measure(runners: Sequence[Runner], setting: Setting) -> list[Row]:
    """Run the interleaved episodes; one row per runner (latency and returns)."""
    theta = jnp.asarray(TRUE_THETA)

    @jax.jit
    def true_system(state, action):
        return pendulum.step(state, action, theta), pendulum.reward(state, action, theta)

    latencies = {r.name: [] for r in runners}
    returns = {r.name: [] for r in runners}
    period = setting.period_ms / 1e3
    for episode, start in enumerate(start_states(setting)):
        for runner in runners:
            runner.reset(episode)
            state, total = start, 0.0
            for _ in range(setting.episode_length):
                begin = time.perf_counter()
                action = runner.act(state)
                latencies[runner.name].append(time.perf_counter() - begin)
                next_state, reward = true_system(state, action)
                state, total = np.asarray(next_state), total + float(reward)
                wait_until(begin + period)
            returns[runner.name].append(total)
    rows = []
    for runner in runners:
        ms = 1e3 * np.asarray(latencies[runner.name])
        rows.append(
            Row(
                controller=runner.name,
                version=version(runner.distribution),
                note=runner.note,
                median_ms=float(np.median(ms)),
                p90_ms=float(np.percentile(ms, 90)),
                mean_ms=float(ms.mean()),
                timed_steps=int(ms.size),
                mean_return=float(np.mean(returns[runner.name])),
                returns=[float(g) for g in returns[runner.name]],
                setup_s=runner.setup_s,
            )
        )
    return rows


def wait_until(deadline: float) -> None:
    """Sleep until ``time.perf_counter()`` reaches ``deadline`` (the next control tick)."""
    while (left := deadline - time.perf_counter()) > 0:
        time.sleep(left)


def scan_latency(setting: Setting, example: np.ndarray) -> Row:
    """amppi's control step inside one ``lax.scan`` over a whole episode (the true
    system stepped in the same scan): the episode's wall time over its steps, the rate
    a simulated or batched experiment gets; not host-synced. Median over the episodes
    (each from :func:`start_states`), after one compile-and-run call."""
    ctrl, params, psi = amppi_inputs(setting)
    theta = jnp.asarray(TRUE_THETA)

    @jax.jit
    def episode(key, start):
        def body(carry, key_t):
            state, cstate = carry
            action, cstate, _ = ctrl.step(key_t, cstate, state, params, psi)
            reward = pendulum.reward(state, action, theta)
            return (pendulum.step(state, action, theta), cstate), reward

        keys = jax.random.split(key, setting.episode_length)
        _, rewards = jax.lax.scan(body, (start, ctrl.init(key)), keys)
        return rewards.sum()

    starts = [jnp.asarray(s) for s in start_states(setting)]
    begin = time.perf_counter()
    jax.block_until_ready(episode(jax.random.key(setting.seed), starts[0]))
    setup_s = time.perf_counter() - begin
    seconds, returns = [], []
    for i, start in enumerate(starts):
        begin = time.perf_counter()
        total = float(episode(jax.random.key(setting.seed + i), start))
        seconds.append(time.perf_counter() - begin)
        returns.append(total)
    ms = 1e3 * np.asarray(seconds) / setting.episode_length
    return Row(
        controller="amppi in-scan",
        version=version("amppi"),
        note="ctrl.step inside one lax.scan over the episode: ms = episode time / steps",
        median_ms=float(np.median(ms)),
        p90_ms=float(np.percentile(ms, 90)),
        mean_ms=float(ms.mean()),
        timed_steps=setting.episode_length * len(starts),
        mean_return=float(np.mean(returns)),
        returns=returns,
        setup_s=setup_s,
    )


def time_ms(fn: Callable, *args, repeats: int) -> float:
    """Median milliseconds of ``block_until_ready(fn(*args))`` after one warm-up call."""
    return 1e3 * median_seconds(fn, args, repeats)


def box_muller_normal(key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    """Exact N(0, 1) draws from pairs of uniforms (a candidate, not amppi's sampler)."""
    size = math.prod(shape)
    uniform = jax.random.uniform(
        key, (2, (size + 1) // 2), minval=jnp.finfo(jnp.float32).tiny, maxval=1.0
    )
    radius = jnp.sqrt(-2.0 * jnp.log(uniform[0]))
    angle = 2.0 * jnp.pi * uniform[1]
    return jnp.concatenate([radius * jnp.cos(angle), radius * jnp.sin(angle)])[:size].reshape(shape)


def profile(
    setting: Setting, example: np.ndarray, repeats: int, candidates: bool = True
) -> list[tuple[str, float]]:
    """Milliseconds of each piece of one amppi control step (separately jitted), then,
    with ``candidates``, of other samplers of the same distributions."""
    ctrl, params, psi = amppi_inputs(setting)
    k, t = setting.num_samples, setting.horizon
    task = pendulum.make_task()
    low, high = jnp.asarray(task.action_low), jnp.asarray(task.action_high)
    key = jax.random.key(setting.seed)
    cstate = ctrl.init(key)
    nominal = cstate.nominal
    state = jax.device_put(example)
    noise_key, theta_key = jax.random.split(key)

    def noise(key, nominal, params):
        eps = params.noise_std * jax.random.normal(key, (k, t, nominal.shape[-1]))
        return jnp.clip(nominal + eps, low, high)

    perturbed = jax.jit(noise)(noise_key, nominal, params)
    thetas = jax.jit(sample_theta, static_argnums=2)(theta_key, psi, k)

    def cost(state, actions, theta):
        return rollout_cost(
            task.env.step, lambda s, a, th: -task.env.reward(s, a, th), state, actions, theta
        )

    def rollouts(state, perturbed, thetas):
        return jax.vmap(cost, in_axes=(None, 0, 0))(state, perturbed, thetas)

    costs = jax.jit(rollouts)(state, perturbed, thetas)

    def update(costs, nominal, perturbed, params):
        weights = mppi_weights(costs, nominal, perturbed, params)
        plan = nominal + jnp.einsum("k,kta->ta", weights, perturbed - nominal)
        return jnp.where(jnp.any(weights > 0), plan, nominal)

    def shift(plan):
        return plan[0], jnp.concatenate([plan[1:], plan[-1:]], axis=0)

    step = jax.jit(ctrl.step)
    action = step(key, cstate, state, params, psi)[0]
    shape = (k, t, nominal.shape[-1])
    pieces = [
        ("key split", jax.jit(jax.random.split), (key,)),
        ("noise: normals (K, T, A), scale, clip", jax.jit(noise), (noise_key, nominal, params)),
        (
            "theta: K Gamma draws",
            jax.jit(lambda key, psi: sample_theta(key, psi, k)),
            (theta_key, psi),
        ),
        ("rollouts: K x T pendulum steps and costs", jax.jit(rollouts), (state, perturbed, thetas)),
        ("weights (Eq. 2) and plan update", jax.jit(update), (costs, nominal, perturbed, params)),
        ("shift", jax.jit(shift), (nominal,)),
        ("whole step on device (jit(ctrl.step))", step, (key, cstate, state, params, psi)),
        (
            "dispatch: no-op program, same arguments",
            jax.jit(lambda key, cstate, state, params, psi: state),
            (key, cstate, state, params, psi),
        ),
        ("transfer host -> device (observation)", jax.device_put, (example,)),
    ]
    rows = [(name, time_ms(fn, *args, repeats=repeats)) for name, fn, args in pieces]
    out = []
    for _ in range(repeats):  # a fresh device array each time: np.asarray caches its copy
        fresh = jax.block_until_ready(action + 0.0)
        start = time.perf_counter()
        np.asarray(fresh)
        out.append(time.perf_counter() - start)
    rows.append(("transfer device -> host (action)", 1e3 * statistics.median(out)))
    if not candidates:
        return rows
    rbg_key = jax.random.key(setting.seed, impl="unsafe_rbg")
    rows.append(
        (
            "candidate: whole step on device, the caller's key unsafe_rbg",
            time_ms(step, rbg_key, cstate, state, params, psi, repeats=repeats),
        )
    )
    reseed = functools.partial(jax.random.wrap_key_data, impl="unsafe_rbg")
    samplers = [
        ("normals (K, T, A), threefry (today's)", jax.random.normal, "threefry2x32"),
        ("normals, Box-Muller from threefry uniforms", box_muller_normal, "threefry2x32"),
        ("normals, rbg key", jax.random.normal, "rbg"),
        ("normals, unsafe_rbg key", jax.random.normal, "unsafe_rbg"),
        (
            "normals, unsafe_rbg key seeded by 128 threefry bits",
            lambda key, shape: jax.random.normal(
                reseed(jax.random.bits(key, (4,), jnp.uint32)), shape
            ),
            "threefry2x32",
        ),
        ("K Gamma draws, rbg key", lambda key, shape: sample_theta(key, psi, k), "rbg"),
        (
            "K Gamma draws, unsafe_rbg key",
            lambda key, shape: sample_theta(key, psi, k),
            "unsafe_rbg",
        ),
    ]
    for name, draw, impl in samplers:
        fn = jax.jit(lambda key, draw=draw: draw(key, shape))
        other = jax.random.key(setting.seed, impl=impl)
        rows.append((f"candidate: {name}", time_ms(fn, other, repeats=repeats)))
    return rows


def markdown(
    rows: Sequence[Row], pieces: Sequence[tuple[str, float]], device: str, setting: Setting
) -> str:
    """The latency table (against pytorch_mppi where measured) and the profile table."""
    base = next((r.median_ms for r in rows if r.controller == "pytorch_mppi" and r.median_ms), None)
    period = (
        f"a step every {setting.period_ms:g} ms (a fixed control rate)"
        if setting.period_ms
        else "steps back to back"
    )
    lines = [
        device,
        "",
        f"Pendulum swing-up, K = {setting.num_samples}, T = {setting.horizon}, lambda = "
        f"{setting.temperature}, sigma = {setting.noise_std} (amppi: theta ~ Gamma(1, "
        f"{setting.theta_std})); {setting.episodes} episodes of {setting.episode_length} steps "
        "from the same start states (hanging at rest, then gym reset draws), interleaved "
        "across controllers. Latency: one host-synced control step (host observation in, "
        f"host action out), {period}, over every step of "
        "the episodes after each controller's warm-up. Return: mean over the episodes (higher "
        "is better). Only ratios within one run compare.",
        "",
        "| controller | version | median ms | p90 ms | mean ms | steps | vs pytorch_mppi "
        "| mean return | returns | setup s | note |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r.median_ms is None:
            lines.append(f"| {r.controller} | {r.version or '—'} | {r.note} |||||||||")
            continue
        ratio = f"{base / r.median_ms:.2f}x" if base else "—"
        returns = ", ".join(f"{g:.1f}" for g in r.returns)
        lines.append(
            f"| {r.controller} | {r.version} | {r.median_ms:.3f} | {r.p90_ms:.3f} "
            f"| {r.mean_ms:.3f} | {r.timed_steps} | {ratio} | {r.mean_return:.1f} | {returns} "
            f"| {r.setup_s:.1f} | {r.note} |"
        )
    lines += [
        "",
        "Profile of one amppi control step: each piece a separately jitted program on "
        "device-resident inputs (median ms; each also pays its own dispatch), then candidate "
        "samplers of the same distributions.",
        "",
        "| piece | median ms |",
        "|---|---|",
        *(f"| {name} | {ms:.3f} |" for name, ms in pieces),
    ]
    return "\n".join(lines) + "\n"


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--peers", default=",".join(PEERS), help="comma-separated: " + ", ".join(PEERS)
    )
    parser.add_argument("--num-samples", type=int, default=1000, help="K")
    parser.add_argument("--horizon", type=int, default=15, help="T")
    parser.add_argument("--temperature", type=float, default=1.0, help="lambda")
    parser.add_argument("--noise-std", type=float, default=1.0, help="sigma")
    parser.add_argument("--theta-std", type=float, default=0.01, help="amppi's Gamma std of l")
    parser.add_argument(
        "--steps", type=int, default=300, help="timed steps (rounded up to whole episodes)"
    )
    parser.add_argument("--episode-length", type=int, default=200)
    parser.add_argument("--warmup", type=int, default=20, help="untimed steps per controller")
    parser.add_argument("--repeats", type=int, default=200, help="calls per profiled piece")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--period-ms",
        type=float,
        default=0.0,
        help="control period: each step starts one period after the last (0: back to back)",
    )
    parser.add_argument("--torch-device", default="cpu", help="pytorch_mppi's device")
    parser.add_argument(
        "--torch-threads", type=int, default=0, help="torch CPU threads (0: torch's default)"
    )
    parser.add_argument("--quick", action="store_true", help="tiny sizes (CPU smoke test)")
    parser.add_argument("--out", default="benchmarks/results/control_latency/control_latency")
    args = parser.parse_args(argv)
    if args.quick:
        args.num_samples, args.horizon, args.steps, args.episode_length = 16, 4, 6, 3
        args.warmup, args.repeats = 2, 3
    for name in ("num_samples", "horizon", "steps", "episode_length", "repeats"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if not (math.isfinite(args.period_ms) and args.period_ms >= 0):
        parser.error(f"--period-ms must be >= 0, got {args.period_ms}")
    for name in ("warmup", "torch_threads"):
        if getattr(args, name) < 0:
            parser.error(f"--{name.replace('_', '-')} must be >= 0, got {getattr(args, name)}")
    for name in ("temperature", "noise_std", "theta_std"):
        if not (math.isfinite(getattr(args, name)) and getattr(args, name) > 0):
            parser.error(f"--{name.replace('_', '-')} must be > 0, got {getattr(args, name)}")
    args.peer_list = [p for p in args.peers.split(",") if p]
    unknown = [p for p in args.peer_list if p not in PEERS]
    if unknown or not args.peer_list:
        parser.error(f"--peers: {unknown or args.peers!r} not among {', '.join(PEERS)}")
    return args


def main(argv: Sequence[str] | None = None) -> list[Row]:
    args = parse_args(argv)
    setting = Setting(
        num_samples=args.num_samples,
        horizon=args.horizon,
        temperature=args.temperature,
        noise_std=args.noise_std,
        theta_std=args.theta_std,
        episode_length=args.episode_length,
        episodes=math.ceil(args.steps / args.episode_length),
        warmup=args.warmup,
        seed=args.seed,
        period_ms=args.period_ms,
    )
    load_before = os.getloadavg()
    versions = {p: version(DISTRIBUTIONS[p]) for p in PEERS}
    extra = [f"{p} {v}" for p, v in versions.items() if v and p != "amppi"]
    if version("torch"):
        extra.append(f"torch {version('torch')}")
    device = machine(*extra)
    print(device, flush=True)
    example = start_states(setting)[0]
    runners, failed = make_runners(
        args.peer_list, setting, example, args.torch_device, args.torch_threads
    )
    rows = measure(runners, setting) + failed
    if "amppi" in args.peer_list:
        rows.append(scan_latency(setting, example))
    pieces = []
    if "amppi" in args.peer_list:
        pieces = profile(setting, example, args.repeats, candidates=not args.quick)
    load_after = os.getloadavg()
    device = f"{device}; load average (1, 5, 15 min) {load_before} before, {load_after} after"
    table = markdown(rows, pieces, device, setting)
    print(table)
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".md").write_text(table)
    payload = {
        "device": device,
        "versions": versions,
        "setting": dataclasses.asdict(setting),
        "args": {k: v for k, v in vars(args).items() if k != "peer_list"},
        "rows": [dataclasses.asdict(r) for r in rows],
        "profile_ms": dict(pieces),
    }
    out.with_suffix(".json").write_text(json.dumps(payload, indent=2) + "\n")
    return rows


if __name__ == "__main__":
    main()
