"""Running a plan: every (task, model, seed) lacking a record for the task's current data.

The fits run one after the other in this process (``workers = 1``), side by side in worker
processes (``workers > 1``), or as Ray tasks (``backend = "ray"``: on the cluster that
``ray_address`` names, else on a loopback-only local Ray with ``workers`` CPUs). Whatever runs
them, every fit has torch pinned to ``threads`` intra-op threads (:func:`~oostraj_bench.evaluation.threads.torch_threads`), and the
driver writes each record as its fit returns: the records do not depend on the backend or the
number of workers, apart from their timings, peak memory and date (tested). A stopped run loses
only the fits in flight; run it again to resume.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import multiprocessing as mp
import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any, Callable

from oostraj_bench.evaluation.claims import Owner, release, try_claim
from oostraj_bench.evaluation.plan import Plan
from oostraj_bench.evaluation.results import ResultRecord, read_record, record_filename, write_record
from oostraj_bench.infra.errors import ConfigError, DataError, OostrajError
from oostraj_bench.infra.names import canonical_model, slugify

BACKENDS = ("local", "ray")
DEFAULT_THREADS = 1


@dataclasses.dataclass(frozen=True)
class PlanJob:
    """One fit of a plan: ``model`` (``module:Class``) with ``config`` and ``seed`` on ``task``, whose
    record is ``name``'s and goes to ``path``; ``checkpoint``: where the fitted model is kept (or None)."""

    task: str
    data: str | None
    name: str
    model: str
    config: dict[str, Any]
    seed: int
    path: Path
    checkpoint: Path | None = None
    control: str = ""


@dataclasses.dataclass(frozen=True)
class FitSettings:
    """What every fit of a run shares: bootstrap resamples and seed, torch threads per fit."""

    n_boot: int = 1000
    bootstrap_seed: int | None = None
    threads: int = DEFAULT_THREADS


def has_record(path: Path, task_hash: str) -> bool:
    """Whether ``path`` holds a valid record for the data ``task_hash`` (one that cannot be read does not count)."""
    if not path.exists():
        return False
    try:
        return read_record(path).task_hash == task_hash
    except DataError:
        return False


def fit_job(task: Any, job: PlanJob, settings: FitSettings) -> ResultRecord:
    """Fit and score one job on ``task`` (its :class:`~oostraj_bench.evaluation.task_data.TaskData`),
    with torch on ``settings.threads`` threads; the record notes that count (``extra.torch_threads``)."""
    from oostraj_bench.evaluation.harness import evaluate
    from oostraj_bench.evaluation.threads import torch_threads

    from oostraj_bench.evaluation.controls import CONTROL_SUFFIX

    name = job.name[:-len(CONTROL_SUFFIX[job.control])] if job.control else job.name
    with torch_threads(settings.threads):
        rec = evaluate(task, job.model, job.config, seed=job.seed, name=name, n_boot=settings.n_boot,
                       bootstrap_seed=settings.bootstrap_seed, keep=job.checkpoint, control=job.control or None)
    return dataclasses.replace(rec, extra={**rec.extra, "torch_threads": settings.threads})


@functools.lru_cache(maxsize=1)
def _task_in_worker(task_id: str, data: str | None) -> Any:
    """A worker's task, loaded once for the run of jobs on it (the jobs come task by task)."""
    from oostraj_bench.evaluation.task_data import load_task

    return load_task(task_id, data=data, progress=False)


def _fit_in_worker(job: PlanJob, settings: FitSettings) -> ResultRecord:
    """:func:`fit_job` in a local worker process, which loads the job's task itself."""
    from oostraj_bench.infra.processes import Terminated

    try:
        return fit_job(_task_in_worker(job.task, job.data), job, settings)
    except Terminated as exc:
        os._exit(int(exc.code))


def _run_here(jobs: list[PlanJob], task: Any, settings: FitSettings, done: Callable) -> None:
    for job in jobs:
        done(job, fit_job(task, job, settings))


def _run_pool(jobs: list[PlanJob], settings: FitSettings, workers: int, done: Callable) -> None:
    from oostraj_bench.infra.processes import stop_pool, worker_init

    with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=mp.get_context("spawn"),
                             initializer=worker_init, initargs=(os.getpid(),)) as ex:
        try:
            futs = {ex.submit(_fit_in_worker, job, settings): job for job in jobs}
            pending = set(futs)
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in sorted(finished, key=lambda f: jobs.index(futs[f])):
                    done(futs[fut], fut.result())
        except BaseException as exc:
            stop_pool(ex)
            if isinstance(exc, BrokenProcessPool):
                raise OostrajError("run-plan: a worker process died (killed, or out of memory?); the records "
                                   "written so far are kept: run again to resume") from None
            raise


def _run_ray(ray, jobs: list[PlanJob], task: Any, settings: FitSettings, done: Callable) -> None:
    """Each job a Ray task (1 CPU) on ``task``'s data, put into the object store once, so the
    workers need the package installed but no copy of the data."""
    from oostraj_bench.infra.processes import stop_ray
    from oostraj_bench.infra.ray_session import RAY_RETRIES, task_error_cause

    ref = ray.put(task)
    remote = ray.remote(num_cpus=1, max_retries=RAY_RETRIES)(fit_job)   # a fit is seeded: a retry writes the same record
    by_ref = {remote.remote(ref, j, settings): j for j in jobs}
    pending = list(by_ref)
    try:
        while pending:
            finished, pending = ray.wait(pending, num_returns=1)
            try:
                rec = ray.get(finished[0])
            except ray.exceptions.RayTaskError as exc:
                raise (task_error_cause(ray, exc)
                       or OostrajError(f"run-plan: a Ray worker failed: {' '.join(str(exc).split())[:300]}")) from None
            done(by_ref[finished[0]], rec)
    except BaseException:
        stop_ray(ray, pending)
        raise
    finally:
        del ref


#: The seed whose fits ``run-plan --keep`` keeps as checkpoints (one published model per entry).
KEPT_SEED = 0


def checkpoint_dir(checkpoints: str | Path, task: str, name: str) -> Path:
    """Where ``run-plan --checkpoints DIR --keep NAME`` keeps ``name``'s seed-0 model on ``task``."""
    return Path(checkpoints) / task / slugify(name)


def has_checkpoint(path: Path, task_hash: str, model: str, config: dict[str, Any], seed: int) -> bool:
    """Whether ``path`` holds a checkpoint of ``model`` with ``config`` and ``seed`` on the data ``task_hash``."""
    from oostraj_bench.evaluation.checkpoint import read_meta

    try:
        meta = read_meta(path)
    except DataError:
        return False
    return (meta.task_hash, meta.model, meta.config, meta.seed) == (task_hash, canonical_model(model), config, seed)


def plan_jobs(plan: Plan, results: str | Path, hashes: dict[str, str], data: dict[str, str],
              only: set[str] | None = None, checkpoints: str | Path | None = None,
              keep: set[str] | None = None) -> list[PlanJob]:
    """The jobs of ``plan`` on the tasks of ``hashes`` (task id -> the content hash of its data)
    that lack a valid record in ``results``, task by task in the plan's order. With
    ``checkpoints``, the seed-0 fit of every model named in ``keep`` keeps its model there
    (:func:`checkpoint_dir`), and is a job also where its record exists but its checkpoint does
    not (the refit rewrites the record, so record and checkpoint are one model)."""
    jobs = []
    for task_id in plan.tasks:
        if task_id not in hashes:
            continue
        for m in plan.models:
            if only and m.name not in only:
                continue
            for seed in plan.seeds_of(m):
                path = Path(results) / record_filename(task_id, m.name, m.model, m.config, seed, hashes[task_id])
                ck = (checkpoint_dir(checkpoints, task_id, m.name)
                      if checkpoints is not None and keep and m.name in keep and seed == KEPT_SEED else None)
                missing = ck is not None and not has_checkpoint(ck, hashes[task_id], m.model, dict(m.config), seed)
                if missing or not has_record(path, hashes[task_id]):
                    jobs.append(PlanJob(task_id, data.get(task_id), m.name, m.model, dict(m.config), seed, path, ck,
                                        m.control))
    return jobs


def _claim(jobs: list[PlanJob], stack: contextlib.ExitStack) -> tuple[list[PlanJob], dict[Path, Owner]]:
    """The jobs this process claims (:mod:`oostraj_bench.evaluation.claims`; released when their
    record is written, or when ``stack`` closes), and the owners of those another live run-plan holds."""
    mine, held = [], {}
    for job in jobs:
        owner = try_claim(job.path)
        if owner is None:
            mine.append(job)
            stack.callback(release, job.path)
        else:
            held[job.path] = owner
    return mine, held


def _check_options(plan: Plan, data: dict[str, str], only: set[str] | None, tasks: set[str] | None, backend: str,
                   workers: int, threads: int, checkpoints: str | Path | None, keep: set[str] | None) -> None:
    """Refuse, in one line each and before any work, options that do not fit ``plan``: a backend,
    worker or thread count out of range, ``--data``/``--only``/``--tasks``/``--keep`` naming what
    the plan lacks, ``--keep`` without ``--checkpoints``, or a model module that cannot be imported."""
    if backend not in BACKENDS:
        raise ConfigError(f"--backend: expected one of {BACKENDS}, got {backend!r}")
    for flag, value in (("--workers", workers), ("--threads", threads)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfigError(f"{flag}: expected an integer >= 1, got {value!r}")
    unknown = sorted(set(data) - set(plan.tasks))
    if unknown:
        raise ConfigError(f"--data {unknown[0]}=...: not a task of the plan {list(plan.tasks)}")
    if only:
        bad = sorted(only - {m.name for m in plan.models})
        if bad:
            raise ConfigError(f"--only {bad[0]!r}: not a model of the plan")
    if bool(keep) != (checkpoints is not None):
        raise ConfigError("--keep NAMES and --checkpoints DIR go together (the models to keep, and where)")
    if keep:
        bad = sorted(keep - {m.name for m in plan.models})
        if bad:
            raise ConfigError(f"--keep {bad[0]!r}: not a model of the plan")
        if not any(KEPT_SEED in plan.seeds_of(m) for m in plan.models if m.name in keep):
            raise ConfigError(f"--keep: no kept model has seed {KEPT_SEED} in the plan (only seed {KEPT_SEED} is kept)")
    if tasks:
        bad = sorted(tasks - set(plan.tasks))
        if bad:
            raise ConfigError(f"--tasks {bad[0]!r}: not a task of the plan {list(plan.tasks)}")
    from oostraj_bench.evaluation.protocol import load_model_class

    for m in plan.models:   # a plan's bad module path is named as the plan's, before any work
        if not only or m.name in only:
            load_model_class(m.model, f"plan model {m.name!r}: model {m.model!r}")


def run_plan(plan: Plan, results: str | Path, data: dict[str, str] | None = None, only: set[str] | None = None,
             progress: bool = True, n_boot: int = 1000, log=print, tasks: set[str] | None = None,
             workers: int = 1, bootstrap_seed: int | None = None, backend: str = "local",
             ray_address: str | None = None, threads: int = DEFAULT_THREADS, checkpoints: str | Path | None = None,
             keep: set[str] | None = None) -> int:
    """Evaluate every (task, model, seed) of ``plan`` that has no valid record for the task's data
    in ``results``; return how many were evaluated.

    Args:
        data: task id -> dataset directory (default: the cache, generated with ``workers`` where missing).
        only, tasks: restrict to some model names and tasks of the plan.
        workers: fits side by side (and generation workers for missing data); with ``backend =
            "ray"`` and no ``ray_address``, the CPUs of the local Ray.
        backend: ``local`` (this process, or worker processes) or ``ray``.
        ray_address: the Ray cluster to join (``backend = "ray"`` only; None: a local Ray).
        threads: torch intra-op threads of every fit (recorded as ``extra.torch_threads``).
        checkpoints, keep: keep the seed-0 models of the entries named in ``keep`` under
            ``checkpoints`` (:func:`plan_jobs`); with Ray, every worker must see that directory.
    """
    from oostraj_bench.evaluation.task_data import load_task
    from oostraj_bench.infra.progress import progress_bar

    data = data or {}
    _check_options(plan, data, only, tasks, backend, workers, threads, checkpoints, keep)
    settings = FitSettings(n_boot=n_boot, bootstrap_seed=bootstrap_seed, threads=threads)
    entries = sum(len(plan.seeds_of(m)) for m in plan.models if not only or m.name in only)
    selected = [t for t in plan.tasks if not tasks or t in tasks]
    # every entry of the selected tasks from the start (those with records count as done when
    # their task is reached), so the total never jumps
    bar = progress_bar(total=entries * len(selected), desc="run-plan", unit="fit", enabled=progress)
    if progress and log is print:
        log = bar.write   # result lines above the bar, never on its line
    count = 0

    def done(job: PlanJob, rec: ResultRecord) -> None:
        path = write_record(results, rec)
        release(job.path)
        bar.update(1)
        met = rec.score.metrics
        log(f"{job.task} {job.name} seed {job.seed}: SUM {met['sum'].mean:.2f} MSE-D {met['mse_d'].mean:.2f} "
            f"MSE-P {met['mse_p'].mean:.2f} (fit {rec.timing.get('fit_wall_s', 0):.0f} s) -> {path}")

    from oostraj_bench.infra.processes import sigterm_unwinds

    with sigterm_unwinds(), contextlib.ExitStack() as stack:   # SIGTERM unwinds: claims released
        ray = None   # the Ray session, opened with the first task that has fits to run
        stack.callback(bar.close)
        for task_id in selected:   # one task's data in memory at a time
            task = load_task(task_id, data=data.get(task_id), progress=progress, workers=workers)
            jobs = plan_jobs(plan, results, {task_id: task.dataset.meta.content_hash}, data, only, checkpoints, keep)
            jobs, held = _claim(jobs, stack)
            bar.update(entries - len(jobs))
            if entries > len(jobs) + len(held):
                log(f"{task_id}: {entries - len(jobs) - len(held)} of {entries} entries already have records")
            if held:
                owners = ", ".join(sorted({str(o) for o in held.values()}))
                log(f"{task_id}: {len(held)} entries skipped: another run-plan ({owners}) is fitting them")
            if not jobs:
                continue
            if backend == "ray":
                if ray is None:
                    from oostraj_bench.infra.ray_session import ray_session

                    ray = stack.enter_context(ray_session(workers, ray_address))
                _run_ray(ray, jobs, task, settings, done)
            elif workers == 1 or len(jobs) == 1:
                _run_here(jobs, task, settings, done)
            else:
                del task   # the workers load it themselves
                _run_pool(jobs, settings, workers, done)
            count += len(jobs)
    return count
