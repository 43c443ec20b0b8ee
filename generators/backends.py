"""Where the scenes run: local worker processes (one simulation per process: libsumo allows no
more) or Ray tasks; either way each finished scene is kept in the work directory, and the
dataset's bytes depend on neither the backend nor the number of workers."""

from __future__ import annotations

import multiprocessing as mp
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path


from oostraj_bench.infra.errors import GenerationError

from oostraj_bench.infra.processes import Terminated, exit_quietly, received_signals, stop_pool, stop_ray, worker_init
from oostraj_bench.generators.task_config import GenerationConfig
from oostraj_bench.generators.work_files import keep_scene_files, run_scene_to_work, scene_files




def _scene_in_worker(cfg: GenerationConfig, index: int, work: Path) -> str:
    """:func:`run_scene_to_work` in a pool worker: :class:`Terminated` ends the worker, not only the task."""
    try:
        return run_scene_to_work(cfg, index, work)
    except Terminated as exc:
        exit_quietly(128 + exc.signum)


def run_local(cfg: GenerationConfig, todo: list[int], work: Path, workers: int, bar) -> None:
    if workers == 1:
        for i in todo:
            run_scene_to_work(cfg, i, work)
            bar.update(1)
        return
    with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=mp.get_context("spawn"),
                             initializer=worker_init, initargs=(os.getpid(),)) as ex:
        try:
            futs = [ex.submit(_scene_in_worker, cfg, i, work) for i in todo]
            for fut in as_completed(futs):
                fut.result()
                bar.update(1)
        except BaseException as exc:
            stop_pool(ex)
            if isinstance(exc, BrokenProcessPool) and received_signals:
                raise Terminated(received_signals[-1]) from None   # Ctrl-C reached the workers first
            if isinstance(exc, BrokenProcessPool):
                raise GenerationError("a worker process died (killed, or out of memory?); the finished scenes "
                                      f"are kept in {work}: run again to resume") from None
            raise


def run_ray(cfg: GenerationConfig, todo: list[int], work: Path, workers: int, bar,
             address: str | None = None) -> None:
    """The scenes as Ray tasks: on the cluster ``address`` names, else on a loopback-only local Ray
    with ``workers`` CPUs (:func:`~oostraj_bench.infra.ray_session.ray_session`). Each task
    returns its scene's files and the driver writes them, so the workers need no shared disk."""
    from oostraj_bench.infra.ray_session import RAY_RETRIES, ray_session, task_error_cause

    with ray_session(workers, address) as ray:
        task = ray.remote(num_cpus=1, max_retries=RAY_RETRIES)(scene_files)   # a scene is seeded: a retry gives its bytes
        pending = [task.remote(cfg, i) for i in todo]
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                try:
                    _, files = ray.get(done[0])
                except ray.exceptions.RayTaskError as exc:
                    raise (task_error_cause(ray, exc)
                           or GenerationError(f"a Ray worker failed: {' '.join(str(exc).split())[:300]}")) from None
                keep_scene_files(work, files)
                bar.update(1)
        except BaseException:
            stop_ray(ray, pending)
            raise


BACKENDS = ("local", "ray")
