"""The per-window protocol: a window's prediction may depend only on that window's inputs and on
the training data.

:func:`predict_per_window` hands the test windows to ``predict`` in a seeded shuffled order
(un-shuffled before scoring) and checks batch invariance: a deep copy of the fitted model, taken
before the full ``predict``, predicts a seeded sample of :data:`BATCH_CHECK_WINDOWS` windows one
at a time; a box more than :data:`BATCH_TOLERANCE_PX` from the scored prediction refuses the
record, naming the window (:func:`check_batch_invariance`).
"""

from __future__ import annotations

import copy
import time
from typing import Any

import numpy as np

from oostraj_bench.infra.errors import ModelError
from oostraj_bench.evaluation.protocol import Prediction, call_model, describe_exception, validate_prediction
from oostraj_bench.data.samples import Inputs, take_windows
from oostraj_bench.evaluation.fitting import timed
from oostraj_bench.evaluation.task_data import read_only
from oostraj_bench.evaluation.threads import one_torch_thread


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
    with one_torch_thread():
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
    raw, wall, cpu = timed(call_model, model_spec, "predict", model.predict, shuffled)
    pred = take_prediction(validate_prediction(raw, shuffled, model_spec), np.argsort(order))
    protocol = {"shuffled": True, **check_batch_invariance(probe, model_spec, inputs, pred, sample)}
    return pred, {"predict_wall_s": wall, "predict_cpu_s": cpu}, protocol
