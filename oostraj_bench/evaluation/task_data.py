"""A task's data as the harness uses it: the dataset and its train, val and test windows
(:class:`TaskData`), from a registered task's cache or a dataset directory (:func:`load_task`)."""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from oostraj_bench.infra.errors import DataError, TaskError
from oostraj_bench.data.storage import Dataset, read_dataset
from oostraj_bench.data.tasks import Registry
from oostraj_bench.evaluation.catalogue import cached_dataset, check_official, default_registry
from oostraj_bench.data.samples import Inputs, WindowSet
from oostraj_bench.data.windows import build_windows


@dataclass
class TaskData:
    """A task's dataset and its windows, cut once."""

    task: str
    dataset: Dataset
    train: WindowSet
    val: WindowSet
    test: WindowSet


def load_task(task_id: str | None, data: str | Path | None = None, workers: int = 1, progress: bool = True,
              registry: Registry | None = None) -> TaskData:
    """The task's data (from ``data`` if given, else the cache) cut into train/val/test windows.

    The window spec and the target-selection seed are read from the dataset's own stored config
    (``dataset.json``), so a dataset is self-describing and its windows are fixed by its data. With
    ``data``, ``task_id`` may be None (the dataset names its task) or a task that is not
    registered (a custom task); a dataset named like a registered task must hold that task's
    config (:func:`~oostraj_bench.evaluation.catalogue.check_official`).

    Args:
        task_id: a task id, or None with ``data``.
        data: a dataset directory (default: the registered task's cache, generated on first use).
        workers: generation workers where the cache must be filled.
        progress: show progress bars.
        registry: the tasks (default: the built-in catalogue).

    Returns:
        :class:`TaskData`: the dataset and its train, val and test :class:`WindowSet`.
    """
    reg = registry or default_registry()
    if data is not None:
        ds = read_dataset(data)
        if task_id is None:
            task_id = ds.meta.name
        elif ds.meta.name != task_id:
            raise TaskError(f"{data}: dataset is for task {ds.meta.name!r}, not {task_id!r}")
        check_official(task_id, ds.meta.config, f"{data}/dataset.json", reg, stored=True)
    else:
        if task_id is None:
            raise TaskError("give --task TASK, or --data DIR of a dataset (it names its task)")
        reg.get(task_id)
        ds = cached_dataset(task_id, workers=workers, progress=progress, registry=reg)
    wspec, seed = ds.meta.window_spec, ds.meta.task_seed
    sets = {s: build_windows(ds, s, wspec, seed) for s in ("train", "val", "test")}
    if len(sets["test"]) == 0:
        raise DataError(f"task {task_id!r}: the test split has no eligible windows")
    if len(sets["train"]) == 0:
        raise DataError(f"task {task_id!r}: the train split has no eligible windows")
    return TaskData(task_id, ds, sets["train"], sets["val"], sets["test"])


def read_only(inputs: Inputs) -> Inputs:
    """A copy of ``inputs`` whose arrays cannot be written."""
    kw = {}
    for f in fields(inputs):
        v = getattr(inputs, f.name)
        if isinstance(v, np.ndarray):
            v = v.copy()
            v.setflags(write=False)
        kw[f.name] = v
    return Inputs(**kw)
