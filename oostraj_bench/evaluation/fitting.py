"""Fitting a submitted model on a task's train (and val) windows, timed, and keeping or loading it
as a checkpoint directory."""

from __future__ import annotations

import dataclasses
import subprocess
import time
from pathlib import Path
from typing import Any


from oostraj_bench.infra.atomic import atomic_directory
from oostraj_bench.evaluation.checkpoint import (CheckpointMeta, check_for_task, is_checkpoint_dir, read_meta,
                                                 supports_checkpoints, write_meta)
from oostraj_bench.infra.errors import TaskError
from oostraj_bench.infra.names import canonical_model
from oostraj_bench.evaluation.protocol import call_model, instantiate, load_model_class
from oostraj_bench.evaluation.task_data import TaskData
from oostraj_bench.data.samples import WindowSet


def git_commit() -> str:
    """The commit of the checkout this package runs from, or ``unknown``."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=5)
        return out.stdout.strip() if out.returncode == 0 else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def timed(fn, *args):
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn(*args)
    return out, time.perf_counter() - w0, time.process_time() - c0


#: The class attribute by which a model declares that its ``fit`` reads the training windows' true
#: cameras (``Truth.camera_P``): only then does it receive them, and its records and rows say so.
READS_TRAINING_CAMERAS = "reads_training_cameras"


def reads_training_cameras(model: Any) -> bool:
    """Whether ``model`` (a class or an instance) declares :data:`READS_TRAINING_CAMERAS`."""
    return getattr(model if isinstance(model, type) else type(model), READS_TRAINING_CAMERAS, False) is True


def without_cameras(windows: WindowSet | None) -> WindowSet | None:
    """``windows`` with the true cameras left out of their truth (what ``fit`` receives unless the
    model declares :data:`READS_TRAINING_CAMERAS`)."""
    if windows is None or windows.truth.camera_P is None:
        return windows
    return WindowSet(windows.inputs, dataclasses.replace(windows.truth, camera_P=None))


def fit_model(task: TaskData, model_spec: str, config: dict[str, Any] | None = None, seed: int = 0):
    """Instantiate ``model_spec`` with ``config`` and fit it on ``task``'s train (and val) windows.

    The training truth holds the true cameras only for a model that declares it reads them
    (:data:`READS_TRAINING_CAMERAS`, as RigPose does): a model cannot use them unannounced.

    Returns:
        (model, timing) with ``fit_wall_s`` and ``fit_cpu_s``.
    """
    cls = load_model_class(model_spec)
    model = instantiate(cls, dict(config or {}), seed, model_spec)
    val = task.val if len(task.val) else None
    train = task.train
    if not reads_training_cameras(cls):
        train, val = without_cameras(train), without_cameras(val)
    _, fit_wall, fit_cpu = timed(call_model, model_spec, "fit", model.fit, train, val)
    return model, {"fit_wall_s": fit_wall, "fit_cpu_s": fit_cpu}


def train(task: TaskData, model_spec: str, out: str | Path, config: dict[str, Any] | None = None, seed: int = 0,
          overwrite: bool = False) -> CheckpointMeta:
    """Fit a model and keep it as a checkpoint directory ``out`` (written atomically)."""
    config = dict(config or {})
    model_spec = canonical_model(model_spec)
    model, timing = fit_model(task, model_spec, config, seed)
    return keep_checkpoint(task, model, model_spec, config, seed, timing, out, overwrite)


def keep_checkpoint(task: TaskData, model: Any, model_spec: str, config: dict[str, Any], seed: int,
                    timing: dict[str, float], out: str | Path, overwrite: bool = False) -> CheckpointMeta:
    """Keep the fitted ``model`` as the checkpoint directory ``out`` (written atomically)."""
    supports_checkpoints(model, model_spec)
    meta = CheckpointMeta(model_spec, dict(config), int(seed), task.task, task.dataset.meta.content_hash, dict(timing))
    try:
        with atomic_directory(out, overwrite=overwrite, recognise=is_checkpoint_dir, what="a checkpoint") as tmp:
            call_model(model_spec, "save", model.save, tmp)
            write_meta(tmp, meta)
    except FileExistsError:
        raise TaskError(f"{out}: already exists (use --overwrite to replace it)") from None
    return meta


def load_checkpoint(task: TaskData, directory: str | Path, model_spec: str | None = None,
                    public_hash: str | None = None):
    """The model kept in ``directory``, checked against ``task`` (and ``model_spec`` if given; with
    ``public_hash``, a checkpoint of the public data is accepted on ``task``'s held-out twin:
    :func:`~oostraj_bench.evaluation.checkpoint.check_for_task`).

    Returns:
        (model, meta).
    """
    meta = read_meta(directory)
    held_out = bool((task.dataset.meta.extra or {}).get("held_out_test"))
    check_for_task(meta, directory, task.task, task.dataset.meta.content_hash, model_spec,
                   public_hash if held_out else None)
    cls = load_model_class(meta.model)
    model = instantiate(cls, dict(meta.config), meta.seed, meta.model)
    supports_checkpoints(model, meta.model)
    call_model(meta.model, "load", model.load, Path(directory))
    return model, meta
