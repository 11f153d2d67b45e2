"""Where a sweep's groups of cells run: here, one after another, or as tasks on a Ray cluster.

An executor takes ``work(group) -> timing`` (``amppi.study.sweep.run_group`` bound to
a config and an output folder: it compiles and runs one group and writes its cells
atomically) and the groups that :func:`amppi.study.cell_groups.plan_groups` left to do,
and returns the timings in the order of ``groups``.

- ``local`` runs every group in this process, a system's cells batched into one
  compiled call (grouping ``system``), sharded over this host's devices.
- ``ray`` sends every (system, method, seed) cell (grouping ``cell``) as a Ray task to
  a running cluster: ``num_gpus=1`` per task if the cluster has GPUs (Ray then gives
  every task a fresh worker process that sees one GPU), else ``num_cpus=1``. The code
  of ``amppi`` travels with the job (Ray ``py_modules``); the
  nodes need the dependencies installed, and ``--out`` must name a folder that every
  node sees at the same absolute path (a shared file system; the tasks also use the
  driver's JAX compilation cache folder, made absolute). A task whose worker
  dies (killed, out of memory, node lost) is retried up to ``max_retries`` times;
  that is safe because a cell's file is written atomically and a cell is
  deterministic (same key, same rows). A task that raises is not retried: the other
  cells still finish, and the first error is raised at the end (rerunning resumes).

Ray is the optional extra ``amppi[ray]``; only the ``ray`` executor imports it.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import jax

import amppi
from amppi.study.cell_groups import Group

__all__ = ["GROUPING", "NAMES", "run", "run_local", "run_ray"]

Work = Callable[[Group], dict]

#: executor -> how plan_groups batches the unfinished cells for it. Ray runs the local
#: executor's groups (one task per system): a cell's numbers depend on the vmapped width it
#: is computed at, so a task of one cell would round otherwise than the local run.
GROUPING = {"local": "system", "ray": "system"}
#: The executors' names.
NAMES = tuple(GROUPING)


def run_local(work: Work, groups: Sequence[Group]) -> list[dict]:
    """Run the groups one after another in this process."""
    return [work(group) for group in groups]


_CACHE_OPTIONS = (
    "jax_compilation_cache_dir",
    "jax_persistent_cache_min_compile_time_secs",
    "jax_persistent_cache_min_entry_size_bytes",
)


def _cache_settings() -> dict:
    """This process's persistent compilation cache settings, the folder made absolute."""
    settings = {name: getattr(jax.config, name) for name in _CACHE_OPTIONS}
    if settings["jax_compilation_cache_dir"] is not None:
        folder = Path(settings["jax_compilation_cache_dir"]).resolve()
        settings["jax_compilation_cache_dir"] = str(folder)
    return settings


def _run_task(work: Work, group: Group, cache: dict) -> dict:
    """The body of one Ray task: the driver's compilation-cache settings, then ``work``."""
    for name, value in cache.items():
        jax.config.update(name, value)
    return work(group)


def _package_dir(module) -> str:
    return str(Path(module.__file__).resolve().parent)


def run_ray(
    work: Work,
    groups: Sequence[Group],
    address: str,
    *,
    max_retries: int = 3,
    progress: bool = True,
) -> list[dict]:
    """Run every group as a Ray task and wait for all of them.

    Args:
        work: ``work(group) -> timing``; pickled to the workers, so it must refer to
            importable code (``functools.partial(run_group, config, out_dir=...)``)
            and to an absolute output folder that every node shares.
        groups: what to run, one task each (the sweep passes single cells).
        address: the cluster, as ``ray.init`` takes it: ``HOST:PORT`` of the head
            node, ``ray://HOST:10001`` (Ray Client), ``auto`` (the cluster this
            machine belongs to) or ``local`` (start a private instance on this
            machine for the run). Ignored when Ray is already initialised in this
            process: that connection is used and left open, and its job's runtime
            environment decides where the workers find the code.
        max_retries: how often a task whose worker process died is resubmitted.
        progress: show a bar of finished tasks on stderr.

    Returns:
        The timings, in the order of ``groups``.

    Raises:
        The first task error (as Ray raises it, an instance of the task's exception
        type), after every other task has finished.
    """
    import ray
    from tqdm import tqdm

    started = not ray.is_initialized()
    if started:
        code = [_package_dir(amppi)]
        ray.init(address=address, runtime_env={"py_modules": code})
    try:
        has_gpus = ray.cluster_resources().get("GPU", 0) > 0
        task = ray.remote(
            num_gpus=1 if has_gpus else 0,
            num_cpus=1,
            max_retries=max_retries,
            retry_exceptions=False,
        )(_run_task)
        cache = _cache_settings()
        refs = [task.remote(work, group, cache) for group in groups]
        index = {ref: i for i, ref in enumerate(refs)}
        timings: list[dict | None] = [None] * len(refs)
        errors: list[tuple[int, BaseException]] = []
        pending = list(refs)
        with tqdm(total=len(refs), desc="cells", disable=not progress, file=sys.stderr) as bar:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    try:
                        timings[index[ref]] = ray.get(ref)
                    except Exception as error:  # re-raised below, after every task ended
                        errors.append((index[ref], error))
                    bar.update(1)
        if errors:
            raise min(errors, key=lambda item: item[0])[1]
        return timings
    finally:
        if started:
            ray.shutdown()


def run(
    executor: str,
    work: Work,
    groups: Sequence[Group],
    address: str | None = None,
    progress: bool = True,
) -> list[dict]:
    """Run ``groups`` with the executor named ``executor`` (one of :data:`NAMES`)."""
    if executor == "local":
        return run_local(work, groups)
    if executor == "ray":
        if address is None:
            raise ValueError("the ray executor needs an address (see run_ray)")
        return run_ray(work, groups, address, progress=progress)
    raise ValueError(f"unknown executor {executor!r}; valid names: {', '.join(NAMES)}")
