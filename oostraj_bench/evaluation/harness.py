"""The harness: fit a submitted model on a task's train/val windows, predict the test windows,
score them and write a result record.

The model only ever receives :class:`~oostraj_bench.data.windows.Inputs` at prediction time; the
arrays it receives are read-only, so it cannot alter what is scored. Windows and targets are fixed
by the task's seed, never by the model's.

The per-window protocol: a window's prediction may depend only on that window's inputs and on
the training data. :func:`evaluate` hands the test windows to ``predict`` in a seeded shuffled
order (un-shuffled before scoring) and checks batch invariance: a deep copy of the fitted model,
taken before the full ``predict``, predicts a seeded sample of :data:`BATCH_CHECK_WINDOWS`
windows one at a time; a box more than :data:`BATCH_TOLERANCE_PX` from the scored prediction
refuses the record, naming the window (:func:`check_batch_invariance`).
"""

from __future__ import annotations

import contextlib
import copy
import datetime as _dt
import resource
import subprocess
import sys
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from oostraj_bench.infra.version import __version__
from oostraj_bench.infra.atomic import atomic_directory
from oostraj_bench.evaluation.checkpoint import (CheckpointMeta, check_for_task, is_checkpoint_dir, read_meta,
                                                 supports_checkpoints, write_meta)
from oostraj_bench.infra.errors import DataError, ModelError, ScoringError, TaskError
from oostraj_bench.geometry.noise import GpsNoiseConfig
from oostraj_bench.infra.names import canonical_model
from oostraj_bench.evaluation.protocol import (Prediction, call_model, describe_exception, instantiate, load_model_class,
                                    validate_prediction)
from oostraj_bench.evaluation.results import ResultRecord, write_record
from oostraj_bench.evaluation.scoring import score
from oostraj_bench.data.storage import Dataset, read_dataset
from oostraj_bench.data.tasks import Registry, config_hash
from oostraj_bench.evaluation.catalogue import cached_dataset, check_official, default_registry
from oostraj_bench.data.samples import Inputs, WindowSet, take_windows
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
    config (:func:`~oostraj_bench.data.tasks.check_official`).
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


#: Test windows that a copy of the fitted model predicts one at a time (fewer where the test
#: split is smaller): the batch-invariance check of the per-window protocol.
BATCH_CHECK_WINDOWS = 64
#: How far (pixels) a box of a window predicted alone may lie from the scored prediction ...
BATCH_TOLERANCE_PX = 1e-3
#: ... or, for values far from the image, this fraction of the value (8 float32 rounding steps:
#: beyond 1,000 px one step of float32 is already 1e-4 px or more, and a per-window model's
#: kernels may round differently in a batch of one).
BATCH_TOLERANCE_REL = 1e-6
#: The same for a mode probability (no unit) and for a denoised world position (metres).
BATCH_TOLERANCE_PROB = 1e-4
BATCH_TOLERANCE_M = 1e-3

#: Why a record's per-window protocol was not checked, by route (``extra["protocol"]["reason"]``).
NOT_CHECKED = {
    "predictions-file": "predictions file: the harness runs none of the submitter's code",
    "reference": "reference: computed by the harness, one window at a time",
}


def protocol_rng(seed: int, task_hash: str, stream: int) -> np.random.Generator:
    """The generator of the protocol's draws (``stream`` 0: the order, 1: the sample), seeded by
    the run's seed and the task's content hash (hex digits), never by the model."""
    return np.random.default_rng([int(seed), int(task_hash[:16] or "0", 16), int(stream)])


def shuffled_order(n: int, seed: int, task_hash: str) -> np.ndarray:
    """(n,) the seeded permutation in which the test windows go to ``predict``: position ``j``
    of the batch that ``predict`` receives holds window ``order[j]``."""
    return protocol_rng(seed, task_hash, 0).permutation(n)


def check_sample(n: int, seed: int, task_hash: str, k: int = BATCH_CHECK_WINDOWS) -> np.ndarray:
    """(min(k, n),) sorted indices of the windows that the batch-invariance check predicts alone."""
    return np.sort(protocol_rng(seed, task_hash, 1).choice(n, size=min(k, n), replace=False))


def copy_model(model: Any, model_spec: str) -> Any:
    """``copy.deepcopy(model)`` (torch modules included); a model that cannot be deep-copied is a
    one-line :class:`ModelError`, since the per-window protocol is checked on a copy."""
    try:
        return copy.deepcopy(model)
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - the model's own __deepcopy__/__reduce__
        raise ModelError(f"{model_spec}: the fitted model cannot be deep-copied ({describe_exception(exc)}); the "
                         "harness checks the per-window protocol with a copy that predicts sampled windows alone") from None


def take_prediction(pred: Prediction, idx: np.ndarray) -> Prediction:
    """The windows at integer index array ``idx`` of ``pred``."""
    return Prediction(*(None if v is None else v[idx] for v in
                        (pred.denoised_box, pred.future_box, pred.future_prob, pred.denoised_world)))


#: What the batch-invariance check compares: field, tolerance, unit.
_COMPARED = (("denoised_box", BATCH_TOLERANCE_PX, "px"), ("future_box", BATCH_TOLERANCE_PX, "px"),
             ("future_prob", BATCH_TOLERANCE_PROB, ""), ("denoised_world", BATCH_TOLERANCE_M, "m"))


def check_batch_invariance(probe: Any, model_spec: str, inputs: Inputs, pred: Prediction,
                           sample: np.ndarray) -> dict[str, Any]:
    """Predict each window of ``sample`` alone with ``probe`` and compare with ``pred``.

    Args:
        probe: a copy of the fitted model taken before the full ``predict``; it predicts the
            sampled windows one after the other, each as a batch of 1 with read-only arrays.
        model_spec: ``module:Class``, for messages.
        inputs: the test inputs (B windows, dataset order).
        pred: the validated prediction scored for ``inputs`` (dataset order).
        sample: (n,) integer indices into ``inputs`` of the windows to check.

    Returns:
        ``{"batch_checked": n, "max_batch_diff_px": d, "check_wall_s": s}``: the number of
        windows checked, the largest box difference over them (pixels), the check's wall time.

    Raises:
        ModelError: one line naming the first window (its opaque id) whose boxes predicted alone
            differ by more than :data:`BATCH_TOLERANCE_PX` px from the scored ones (or whose mode
            probabilities or world track differ), with the difference; or a failure of
            ``predict`` on that window alone.
    """
    w0 = time.perf_counter()
    with _one_torch_thread():
        worst = _compare_singles(probe, model_spec, inputs, pred, sample)
    return {"batch_checked": int(len(sample)), "max_batch_diff_px": worst, "check_wall_s": time.perf_counter() - w0}


def _compare_singles(probe: Any, model_spec: str, inputs: Inputs, pred: Prediction, sample: np.ndarray) -> float:
    """The loop of :func:`check_batch_invariance`; returns the largest box difference (px)."""
    worst = 0.0
    for i in np.asarray(sample, dtype=np.int64):
        idx = np.array([i])
        one = read_only(take_windows(inputs, idx))
        wid = str(inputs.window_id[i])
        try:
            alone = validate_prediction(call_model(model_spec, "predict", probe.predict, one), one, model_spec)
        except ModelError as exc:
            raise ModelError(f"{exc} (batch-invariance check: window {wid} predicted alone)") from None
        scored = take_prediction(pred, idx)
        for name, tol, unit in _COMPARED:
            a, b = getattr(alone, name), getattr(scored, name)
            if (a is None) != (b is None) or (a is not None and a.shape != b.shape):
                raise ModelError(f"{model_spec}: window {wid} predicted alone gives prediction.{name} of shape "
                                 f"{_shape(a)}, in the batch {_shape(b)}: a window's prediction may depend only on "
                                 "its own inputs (per-window protocol)")
            if a is None or not a.size:
                continue
            err = np.abs(a - b)
            if unit == "px":
                worst = max(worst, float(err.max()))
            over = err > np.maximum(tol, BATCH_TOLERANCE_REL * np.abs(b))
            if over.any():
                diff = float(err[over].max())
                what = f"{diff:.3g} {unit}" if unit else f"{diff:.3g}"
                raise ModelError(f"{model_spec}: window {wid} predicted alone differs from its prediction in the "
                                 f"batch by {what} in {name} (tolerance {tol:g}{' ' + unit if unit else ''}): a "
                                 "window's prediction may depend "
                                 "only on its own inputs (per-window protocol)")
    return worst


@contextlib.contextmanager
def torch_threads(n: int, import_torch: bool = True):
    """Within: torch's intra-op thread count is ``n``, restored afterwards. CPU reductions split
    over threads can round differently, so a fit is reproducible only at a pinned count. With
    ``import_torch = False`` nothing happens where no model has imported torch."""
    torch = sys.modules.get("torch")
    if torch is None and import_torch:
        import torch
    if torch is None:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _one_torch_thread():
    """While the check predicts windows one at a time: torch (where the model imported it) on one
    intra-op thread, restored afterwards. A batch of one gains nothing from more, and on a busy
    machine the idle threads' waiting made each single prediction of the default OOSTraj 25
    times slower (0.2 s instead of 8 ms on 2 cores under load)."""
    return torch_threads(1, import_torch=False)


def _shape(a: np.ndarray | None) -> str:
    return "None" if a is None else str(tuple(a.shape))


def predict_per_window(model: Any, model_spec: str, inputs: Inputs, seed: int, task_hash: str,
                       n_check: int = BATCH_CHECK_WINDOWS) -> tuple[Prediction, dict[str, float], dict[str, Any]]:
    """The per-window protocol: predict ``inputs`` (B windows) in a seeded shuffled order,
    un-shuffle, and check batch invariance on a seeded sample of ``min(n_check, B)`` windows
    (:func:`check_batch_invariance`) with a copy of ``model`` taken before the full predict.

    Returns:
        ``(prediction in the order of inputs, {"predict_wall_s", "predict_cpu_s"} of the full
        predict, {"shuffled", "batch_checked", "max_batch_diff_px", "check_wall_s"})``.
    """
    B = len(inputs)
    order = shuffled_order(B, seed, task_hash)
    sample = check_sample(B, seed, task_hash, n_check)
    probe = copy_model(model, model_spec)  # before the full predict: the copy never sees the batch
    shuffled = read_only(take_windows(inputs, order))
    raw, wall, cpu = _timed(call_model, model_spec, "predict", model.predict, shuffled)
    pred = take_prediction(validate_prediction(raw, shuffled, model_spec), np.argsort(order))
    protocol = {"shuffled": True, **check_batch_invariance(probe, model_spec, inputs, pred, sample)}
    return pred, {"predict_wall_s": wall, "predict_cpu_s": cpu}, protocol


def evaluate(
    task: TaskData,
    model_spec: str | None,
    config: dict[str, Any] | None = None,
    seed: int = 0,
    name: str | None = None,
    n_boot: int = 1000,
    reference: bool = False,
    checkpoint: str | Path | None = None,
    bootstrap_seed: int | None = None,
    keep: str | Path | None = None,
) -> ResultRecord:
    """Fit ``model_spec`` (``module:Class``) with ``config`` on ``task`` and score it on test.

    With ``checkpoint``, the model kept there by :func:`train` is loaded instead of fitted (its
    own config and seed are used; ``model_spec``, if given, must match it). With ``keep`` (a
    directory), the fitted model is kept there as a checkpoint before it predicts (replacing one
    there), so that ``evaluate --checkpoint`` scores this record's very model. ``bootstrap_seed``
    seeds the intervals (default :data:`DEFAULT_BOOTSTRAP_SEED`, whatever the run seed).
    """
    bootstrap_seed = DEFAULT_BOOTSTRAP_SEED if bootstrap_seed is None else bootstrap_seed
    model_spec = canonical_model(model_spec) if model_spec is not None else None
    if checkpoint is not None:
        model, meta = load_checkpoint(task, checkpoint, model_spec)
        model_spec, config, seed, timing = meta.model, dict(meta.config), meta.seed, dict(meta.timing)
        timing["from_checkpoint"] = 1.0
    else:
        if model_spec is None:
            raise TaskError("evaluate: give --model or --checkpoint")
        config = dict(config or {})
        model, timing = fit_model(task, model_spec, config, seed)
        if keep is not None:
            keep_checkpoint(task, model, model_spec, config, seed, timing, keep, overwrite=True)
    pred, pred_timing, protocol = predict_per_window(model, model_spec, task.test.inputs, seed,
                                                     task.dataset.meta.content_hash)
    timing.update(pred_timing)
    return _record(task, pred, model_spec=model_spec, name=name or model_spec.split(":")[1], config=config, seed=seed,
                   timing=timing, n_boot=n_boot, bootstrap_seed=bootstrap_seed, reference=reference, protocol=protocol)


def score_predictions(task: TaskData, path: str | Path, name: str | None = None, seed: int = 0,
                      n_boot: int = 1000, bootstrap_seed: int | None = None) -> ResultRecord:
    """Score a predictions file (see :mod:`oostraj_bench.evaluation.submission`) for ``task``'s test windows."""
    from oostraj_bench.evaluation.submission import read_predictions

    pred = read_predictions(path, task.test.inputs, task.dataset.meta.content_hash)
    return _record(task, pred, model_spec="predictions-file", name=name or Path(path).stem,
                   config={"file": Path(path).name}, seed=seed, timing={}, n_boot=n_boot,
                   bootstrap_seed=DEFAULT_BOOTSTRAP_SEED if bootstrap_seed is None else bootstrap_seed,
                   reference=False, protocol=unchecked_protocol("predictions-file"))


def evaluate_reference(task: TaskData, seed: int = 0, n_boot: int = 1000, bootstrap_seed: int | None = None) -> ResultRecord:
    """The true-camera reference (:mod:`oostraj_bench.evaluation.reference`) on ``task``: true camera, tuned
    smoother, motion model per agent type chosen on the training split (a reference, not a bound)."""
    from oostraj_bench.evaluation.reference import (REFERENCE_MODEL, REFERENCE_NAME, choose_motion, motions, process_noise,
                                                 reference_predict)

    if task.test.truth.camera_P is None or task.train.truth.camera_P is None:
        raise DataError(f"task {task.task!r}: the true-camera reference needs the true camera, and this dataset has none")
    given = task.dataset.meta.extra.get("reference")  # real data: parameters given, nothing to tune them on
    gps = task.dataset.meta.gps_noise or GpsNoiseConfig(**(given or {}).get("gps", {}))
    w0, c0 = time.perf_counter(), time.process_time()
    if given:
        types = sorted(set(task.train.inputs.target_type.tolist()) | set(task.test.inputs.target_type.tolist()))
        q = {kind: float(given["process_noise"]) for kind in types}
    else:
        q = process_noise(task.train, task.test.inputs.dt)
    choice = choose_motion(task.train, gps, q)
    w1, c1 = time.perf_counter(), time.process_time()
    pred = validate_prediction(reference_predict(task.test.inputs, task.test.truth, gps, q, motions(choice)),
                               task.test.inputs, "reference")
    timing = {"fit_wall_s": w1 - w0, "fit_cpu_s": c1 - c0, "predict_wall_s": time.perf_counter() - w1,
              "predict_cpu_s": time.process_time() - c1}
    config = {"process_noise": q, "motion": {kind: c.as_dict() for kind, c in choice.items()}}
    if given:
        config["parameters"] = (f"GPS noise and process noise from {given['from']}, not tuned: a real dataset "
                                "has no world truth to tune them on")
        config["gps"] = dict(given["gps"])
    return _record(task, pred, model_spec=REFERENCE_MODEL, name=REFERENCE_NAME, config=config, seed=seed,
                   timing=timing, n_boot=n_boot,
                   bootstrap_seed=DEFAULT_BOOTSTRAP_SEED if bootstrap_seed is None else bootstrap_seed, reference=True)


def unchecked_protocol(route: str) -> dict[str, Any]:
    """``extra["protocol"]`` of a record whose per-window protocol the harness did not check
    (``route`` a key of :data:`NOT_CHECKED`)."""
    return {"shuffled": False, "batch_checked": 0, "max_batch_diff_px": None, "reason": NOT_CHECKED[route]}


#: The scene bootstrap's seed unless a run asks for another: the same for every run of a task, so
#: that the run seed (``--seeds 0,1,2``) changes the training and never the intervals. Records
#: before issue 14 used the run seed (their :attr:`ResultRecord.bootstrap_seed` says so).
DEFAULT_BOOTSTRAP_SEED = 0


def _record(task: TaskData, pred, *, model_spec: str, name: str, config: dict[str, Any], seed: int,
            timing: dict[str, float], n_boot: int, bootstrap_seed: int, reference: bool,
            protocol: dict[str, Any] | None = None) -> ResultRecord:
    """The record of ``pred`` on ``task``'s test windows, its intervals from a scene bootstrap of
    ``n_boot`` resamples seeded by ``bootstrap_seed``. ``protocol`` (``extra["protocol"]``)
    defaults to the reference's "not checked" where ``reference``, else it must be given."""
    if protocol is None:
        if not reference:
            raise ValueError("_record: a submission's record needs its protocol check")
        protocol = unchecked_protocol("reference")
    from oostraj_bench.evaluation.examples import example_payload

    result = score(pred, task.test.inputs, task.test.truth, n_boot=n_boot, seed=bootstrap_seed)
    t = task.test
    if result.metrics["sum"].n_windows != len(t):
        raise ScoringError(f"task {task.task!r}: {result.metrics['sum'].n_windows} of {len(t)} test windows scored")
    extra = {"image_size": list(t.inputs.image_size),
             "task_config_hash": config_hash(task.dataset.meta.config)[:12],
             "examples": example_payload(pred.denoised_box, pred.future_box, pred.future_prob, t.inputs, t.truth),
             "protocol": protocol, "bootstrap_seed": int(bootstrap_seed)}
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
