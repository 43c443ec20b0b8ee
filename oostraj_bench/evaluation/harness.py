"""The harness: fit a submitted model on a task's train/val windows, predict the test windows,
score them and write a result record.

The model only ever receives :class:`~oostraj_bench.data.samples.Inputs` at prediction time; the
arrays it receives are read-only, so it cannot alter what is scored. Windows and targets are fixed
by the task's seed, never by the model's. The test windows are predicted under the per-window
protocol (:mod:`~oostraj_bench.evaluation.per_window`); the task's data comes from
:mod:`~oostraj_bench.evaluation.task_data`, the fit and the checkpoints from
:mod:`~oostraj_bench.evaluation.fitting`.
"""

from __future__ import annotations

import datetime as _dt
import resource
import time
from pathlib import Path
from typing import Any


from oostraj_bench.infra.version import __version__
from oostraj_bench.infra.errors import DataError, ScoringError, TaskError
from oostraj_bench.geometry.noise import GpsNoiseConfig
from oostraj_bench.infra.names import canonical_model
from oostraj_bench.infra.provenance import machine
from oostraj_bench.evaluation.protocol import validate_prediction
from oostraj_bench.evaluation.controls import CONTROL_SUFFIX, apply_control, check_control
from oostraj_bench.evaluation.digests import checkpoint_digest, prediction_digest
from oostraj_bench.evaluation.examples import example_payload
from oostraj_bench.evaluation.reference import (REFERENCE_MODEL, REFERENCE_NAME, choose_motion, choose_reference,
                                                motions, process_noise, reference_predict)
from oostraj_bench.evaluation.submission import read_predictions
from oostraj_bench.evaluation.results import ResultRecord, write_record
from oostraj_bench.evaluation.scoring import score
from oostraj_bench.data.tasks import config_hash
from oostraj_bench.evaluation.fitting import fit_model, git_commit, keep_checkpoint, load_checkpoint, reads_training_cameras
from oostraj_bench.evaluation.per_window import NOT_CHECKED, predict_per_window
from oostraj_bench.evaluation.task_data import TaskData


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
    control: str | None = None,
    public_hash: str | None = None,
) -> ResultRecord:
    """Fit ``model_spec`` (``module:Class``) with ``config`` on ``task`` and score it on test.

    With ``checkpoint``, the model kept there by :func:`train` is loaded instead of fitted (its
    own config and seed are used; ``model_spec``, if given, must match it). With ``keep`` (a
    directory), the fitted model is kept there as a checkpoint before it predicts (replacing one
    there), so that ``evaluate --checkpoint`` scores this record's very model. ``bootstrap_seed``
    seeds the intervals (default :data:`DEFAULT_BOOTSTRAP_SEED`, whatever the run seed).

    Args:
        task: the task's data (:func:`~oostraj_bench.evaluation.task_data.load_task`).
        model_spec: ``module:Class`` of the submission (None with ``checkpoint``).
        config: the constructor's keyword arguments.
        seed: the run's seed (passed to the constructor where it takes one; orders the test windows).
        name: the board's name of the row (default: the class name).
        n_boot: scene-bootstrap resamples of the intervals.
        reference: mark the record as a reference row, not a submission.
        checkpoint: a directory from :func:`~oostraj_bench.evaluation.fitting.train` to load.
        bootstrap_seed: the intervals' seed.
        keep: a directory to keep the fitted model in.
        control: score the model under a control (:mod:`~oostraj_bench.evaluation.controls`): the
            record is a control row, named with the control, never a submission.
        public_hash: on a task's held-out twin, the public data's identity a ``checkpoint`` may
            have been trained on.

    Returns:
        The :class:`~oostraj_bench.evaluation.results.ResultRecord` (not written: see
        :func:`evaluate_and_write`).

    Raises:
        ModelError: the model failed, returned a malformed prediction, or broke the per-window
            protocol (one line naming the window).
    """
    bootstrap_seed = DEFAULT_BOOTSTRAP_SEED if bootstrap_seed is None else bootstrap_seed
    model_spec = canonical_model(model_spec) if model_spec is not None else None
    check_control(control)
    if checkpoint is not None:
        model, meta = load_checkpoint(task, checkpoint, model_spec, public_hash)
        model_spec, config, seed, timing = meta.model, dict(meta.config), meta.seed, dict(meta.timing)
        timing["from_checkpoint"] = 1.0
    else:
        if model_spec is None:
            raise TaskError("evaluate: give --model or --checkpoint")
        config = dict(config or {})
        model, timing = fit_model(task, model_spec, config, seed)
        if keep is not None:
            keep_checkpoint(task, model, model_spec, config, seed, timing, keep, overwrite=True)
    inputs, controlled = task.test.inputs, None
    if control is not None:
        inputs, controlled = apply_control(control, inputs, seed, task.dataset.meta.content_hash)
    pred, pred_timing, protocol = predict_per_window(model, model_spec, inputs, seed, task.dataset.meta.content_hash)
    timing.update(pred_timing)
    name = (name or model_spec.split(":")[1]) + (CONTROL_SUFFIX[control] if control else "")
    rec = _record(task, pred, model_spec=model_spec, name=name, config=config, seed=seed, timing=timing,
                  n_boot=n_boot, bootstrap_seed=bootstrap_seed, reference=reference, protocol=protocol)
    if controlled is not None:
        rec.extra["control"] = controlled
    if checkpoint is not None or keep is not None:   # the very model scored
        rec.extra["digests"]["checkpoint"] = checkpoint_digest(checkpoint if checkpoint is not None else keep)
    if reads_training_cameras(model):
        rec.extra["training_cameras"] = True   # its fit read the training windows' true cameras
    report = getattr(model, "fit_report", None)
    if callable(report):   # a trained model's epochs, stop reason and validation curve
        rec.extra["training"] = report()
    return rec


def score_predictions(task: TaskData, path: str | Path, name: str | None = None, seed: int = 0,
                      n_boot: int = 1000, bootstrap_seed: int | None = None) -> ResultRecord:
    """Score a predictions file (see :mod:`oostraj_bench.evaluation.submission`) for ``task``'s test windows."""
    pred = read_predictions(path, task.test.inputs, task.dataset.meta.content_hash)
    return _record(task, pred, model_spec="predictions-file", name=name or Path(path).stem,
                   config={"file": Path(path).name}, seed=seed, timing={}, n_boot=n_boot,
                   bootstrap_seed=DEFAULT_BOOTSTRAP_SEED if bootstrap_seed is None else bootstrap_seed,
                   reference=False, protocol=unchecked_protocol("predictions-file"))


def evaluate_reference(task: TaskData, seed: int = 0, n_boot: int = 1000, bootstrap_seed: int | None = None) -> ResultRecord:
    """The true-camera reference (:mod:`oostraj_bench.evaluation.reference`) on ``task``: true camera, tuned
    smoother (the process noise of the training tracks, scaled), motion model per agent type, the
    scale and the motion chosen on the val split (:func:`choose_reference`; a reference, not a bound)."""
    if task.test.truth.camera_P is None or task.train.truth.camera_P is None:
        raise DataError(f"task {task.task!r}: the true-camera reference needs the true camera, and this dataset has none")
    given = task.dataset.meta.extra.get("reference")  # real data: parameters given, nothing to tune them on
    gps = task.dataset.meta.gps_noise or GpsNoiseConfig(**(given or {}).get("gps", {}))
    w0, c0 = time.perf_counter(), time.process_time()
    if given:
        types = sorted(set(task.train.inputs.target_type.tolist()) | set(task.test.inputs.target_type.tolist()))
        q = {kind: float(given["process_noise"]) for kind in types}
        choice = choose_motion(task.train, gps, q)
        motion, family = motions(choice), {kind: c.as_dict() for kind, c in choice.items()}
        differential: frozenset[str] = frozenset()
    else:   # the family: each type's smoother scale and motion, chosen on val
        q0 = process_noise(task.train, task.test.inputs.dt)
        chosen = choose_reference(task.train, task.val, gps, q0)
        q = {kind: q0[kind] * chosen[kind].q_scale if kind in chosen else q0[kind] for kind in q0}
        motion = {kind: c.choice.motion for kind, c in chosen.items()}
        family = {kind: c.as_dict() for kind, c in chosen.items()}
        differential = frozenset(kind for kind, c in chosen.items() if c.differential)
    w1, c1 = time.perf_counter(), time.process_time()
    pred = validate_prediction(reference_predict(task.test.inputs, task.test.truth, gps, q, motion, differential),
                               task.test.inputs, "reference")
    timing = {"fit_wall_s": w1 - w0, "fit_cpu_s": c1 - c0, "predict_wall_s": time.perf_counter() - w1,
              "predict_cpu_s": time.process_time() - c1}
    config = {"process_noise": q, "motion": family}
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
#: that the run seed (``--seeds 0,1,2``) changes the training and never the intervals. The
#: earliest records used the run seed (their :attr:`ResultRecord.bootstrap_seed` says so).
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
    result = score(pred, task.test.inputs, task.test.truth, n_boot=n_boot, seed=bootstrap_seed)
    t = task.test
    if result.metrics["sum"].n_windows != len(t):
        raise ScoringError(f"task {task.task!r}: {result.metrics['sum'].n_windows} of {len(t)} test windows scored")
    extra = {"image_size": list(t.inputs.image_size),
             "task_config_hash": config_hash(task.dataset.meta.config)[:12],
             "examples": example_payload(pred.denoised_box, pred.future_box, pred.future_prob, t.inputs, t.truth),
             "protocol": protocol, "bootstrap_seed": int(bootstrap_seed), "n_boot": int(n_boot),
             "digests": {"predictions": prediction_digest(pred, t.inputs.window_id)}, "machine": machine()}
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
