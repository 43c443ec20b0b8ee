"""The harness: fit a submitted model on a task's train/val windows, predict the test windows,
score them and write a result record.

The model only ever receives :class:`~oostraj_bench.windows.Inputs` at prediction time; the
arrays it receives are read-only, so it cannot alter what is scored. Windows and targets are fixed
by the task's seed, never by the model's.
"""

from __future__ import annotations

import datetime as _dt
import resource
import subprocess
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from oostraj_bench import __version__
from oostraj_bench.atomic import atomic_directory
from oostraj_bench.checkpoint import CheckpointMeta, check_for_task, read_meta, supports_checkpoints, write_meta
from oostraj_bench.errors import DataError, ScoringError, TaskError
from oostraj_bench.protocol import call_model, instantiate, load_model_class, validate_prediction
from oostraj_bench.results import ResultRecord, write_record
from oostraj_bench.scoring import score
from oostraj_bench.storage import Dataset, read_dataset
from oostraj_bench.tasks import Registry, cached_dataset, check_official, config_hash, default_registry, window_spec
from oostraj_bench.windows import Inputs, WindowSet, build_windows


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
    config (:func:`~oostraj_bench.tasks.check_official`).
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
    wspec = window_spec(ds.meta.config, "dataset.json: config.windows")
    seed = ds.meta.config.get("task", {}).get("seed", 0)
    if not isinstance(seed, int):
        raise DataError(f"{ds.path}/dataset.json: config.task.seed: expected an integer, got {seed!r}")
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


def git_commit() -> str:
    """The commit of the checkout this package runs from, or ``unknown``."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=5)
        return out.stdout.strip() if out.returncode == 0 else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _timed(fn, *args):
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn(*args)
    return out, time.perf_counter() - w0, time.process_time() - c0


def fit_model(task: TaskData, model_spec: str, config: dict[str, Any] | None = None, seed: int = 0):
    """Instantiate ``model_spec`` with ``config`` and fit it on ``task``'s train (and val) windows.

    Returns:
        (model, timing) with ``fit_wall_s`` and ``fit_cpu_s``.
    """
    cls = load_model_class(model_spec)
    model = instantiate(cls, dict(config or {}), seed, model_spec)
    val = task.val if len(task.val) else None
    _, fit_wall, fit_cpu = _timed(call_model, model_spec, "fit", model.fit, task.train, val)
    return model, {"fit_wall_s": fit_wall, "fit_cpu_s": fit_cpu}


def train(task: TaskData, model_spec: str, out: str | Path, config: dict[str, Any] | None = None, seed: int = 0,
          overwrite: bool = False) -> CheckpointMeta:
    """Fit a model and keep it as a checkpoint directory ``out`` (written atomically)."""
    config = dict(config or {})
    model, timing = fit_model(task, model_spec, config, seed)
    supports_checkpoints(model, model_spec)
    meta = CheckpointMeta(model_spec, config, int(seed), task.task, task.dataset.meta.content_hash, timing)
    try:
        with atomic_directory(out, overwrite=overwrite) as tmp:
            call_model(model_spec, "save", model.save, tmp)
            write_meta(tmp, meta)
    except FileExistsError:
        raise TaskError(f"{out}: already exists (use --overwrite to replace it)") from None
    return meta


def load_checkpoint(task: TaskData, directory: str | Path, model_spec: str | None = None):
    """The model kept in ``directory``, checked against ``task`` (and ``model_spec`` if given).

    Returns:
        (model, meta).
    """
    meta = read_meta(directory)
    check_for_task(meta, directory, task.task, task.dataset.meta.content_hash, model_spec)
    cls = load_model_class(meta.model)
    model = instantiate(cls, dict(meta.config), meta.seed, meta.model)
    supports_checkpoints(model, meta.model)
    call_model(meta.model, "load", model.load, Path(directory))
    return model, meta


def evaluate(
    task: TaskData,
    model_spec: str | None,
    config: dict[str, Any] | None = None,
    seed: int = 0,
    name: str | None = None,
    n_boot: int = 1000,
    reference: bool = False,
    checkpoint: str | Path | None = None,
) -> ResultRecord:
    """Fit ``model_spec`` (``module:Class``) with ``config`` on ``task`` and score it on test.

    With ``checkpoint``, the model kept there by :func:`train` is loaded instead of fitted (its
    own config and seed are used; ``model_spec``, if given, must match it).
    """
    if checkpoint is not None:
        model, meta = load_checkpoint(task, checkpoint, model_spec)
        model_spec, config, seed, timing = meta.model, dict(meta.config), meta.seed, dict(meta.timing)
        timing["from_checkpoint"] = 1.0
    else:
        if model_spec is None:
            raise TaskError("evaluate: give --model or --checkpoint")
        config = dict(config or {})
        model, timing = fit_model(task, model_spec, config, seed)
    inputs = read_only(task.test.inputs)
    raw, pred_wall, pred_cpu = _timed(call_model, model_spec, "predict", model.predict, inputs)
    pred = validate_prediction(raw, task.test.inputs, model_spec)
    timing.update(predict_wall_s=pred_wall, predict_cpu_s=pred_cpu)
    return _record(task, pred, model_spec, name or model_spec.split(":")[1], config, seed, timing, n_boot, reference)


def score_predictions(task: TaskData, path: str | Path, name: str | None = None, seed: int = 0,
                      n_boot: int = 1000) -> ResultRecord:
    """Score a predictions file (see :mod:`oostraj_bench.submission`) for ``task``'s test windows."""
    from oostraj_bench.submission import read_predictions

    pred = read_predictions(path, task.test.inputs, task.dataset.meta.content_hash)
    return _record(task, pred, "predictions-file", name or Path(path).stem, {"file": Path(path).name}, seed,
                   {}, n_boot, False)


def evaluate_oracle(task: TaskData, seed: int = 0, n_boot: int = 1000) -> ResultRecord:
    """The oracle reference (:mod:`oostraj_bench.oracle`) on ``task``: true camera, tuned smoother."""
    from oostraj_bench.oracle import oracle_predict, process_noise

    if task.test.truth.camera_P is None:
        raise DataError(f"task {task.task!r}: the oracle needs the true camera, and this dataset has none")
    gps = task.dataset.meta.noise.get("gps", {})
    w0, c0 = time.perf_counter(), time.process_time()
    q = process_noise(task.train, task.test.inputs.dt)
    pred = validate_prediction(oracle_predict(task.test.inputs, task.test.truth, gps, q), task.test.inputs, "oracle")
    timing = {"fit_wall_s": 0.0, "fit_cpu_s": 0.0, "predict_wall_s": time.perf_counter() - w0,
              "predict_cpu_s": time.process_time() - c0}
    return _record(task, pred, "oostraj_bench.oracle:oracle_predict", "Oracle (true camera + RTS smoother)",
                   {"process_noise": q}, seed, timing, n_boot, True)


def _record(task: TaskData, pred, model_spec: str, name: str, config: dict[str, Any], seed: int,
            timing: dict[str, float], n_boot: int, reference: bool) -> ResultRecord:
    from oostraj_bench.examples import example_payload

    result = score(pred, task.test.inputs, task.test.truth, n_boot=n_boot, seed=seed)
    t = task.test
    if result["metrics"]["sum"]["n_windows"] != len(t):
        raise ScoringError(f"task {task.task!r}: {result['metrics']['sum']['n_windows']} of {len(t)} test windows scored")
    extra = {"image_size": list(t.inputs.image_size),
             "task_config_hash": config_hash(task.dataset.meta.config)[:12],
             "examples": example_payload(pred.denoised_box, pred.future_box, pred.future_prob, t.inputs, t.truth)}
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return ResultRecord(
        task=task.task,
        task_hash=task.dataset.meta.content_hash,
        model=model_spec,
        name=name,
        config=config,
        seed=int(seed),
        score=result,
        timing=timing,
        peak_rss_mb=peak,
        n_windows={"train": len(task.train), "val": len(task.val), "test": len(task.test)},
        package_version=__version__,
        git_commit=git_commit(),
        date=_dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        reference=reference,
        extra=extra,
    )


def evaluate_and_write(task: TaskData, model_spec: str, results_dir: str | Path, **kw: Any) -> tuple[ResultRecord, Path]:
    """:func:`evaluate`, then write the record into ``results_dir`` atomically."""
    rec = evaluate(task, model_spec, **kw)
    return rec, write_record(results_dir, rec)
