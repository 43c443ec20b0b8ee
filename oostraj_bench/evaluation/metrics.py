"""Metrics: pure functions on arrays, one value per window (aggregate with a mean).

Boxes are ``[x_min, y_min, w, h]`` in pixels. Shapes: B windows, T frames, K modes.

Paper-compatible metrics reproduce the released OOSTraj code exactly: boxes are divided by
``PAPER_SCALE`` (2048), the squared error is averaged over all 4 box values and all frames, and
the mean is multiplied by 2048, so each equals mean squared pixel error / 2048. ``mse_p`` is
taken over the concatenated ``[denoised, future]`` sequence (the released code scores all 200
steps), ``sum = mse_d + mse_p``. Averaging the per-window values over windows gives the
paper's figure, since every window has the same length.

The honest companions are distances between box centres in pixels (ADE/FDE), IoU, per-horizon
curves and the multi-modal minADE/minFDE/miss rate.
"""

from __future__ import annotations

import numpy as np

from oostraj_bench.geometry.camera import box_centers
from oostraj_bench.infra.arrays import ArrayLike, NDArrayFloat, NDArrayInt

#: The released code's normalisation of boxes (pixels).
PAPER_SCALE = 2048.0


def paper_mse(pred: ArrayLike, true: ArrayLike) -> NDArrayFloat:
    """The released code's MSE of boxes: ``mean((p/2048 - t/2048)**2) * 2048`` over frames and values.

    Args:
        pred: (B, T, 4) predicted boxes, px.
        true: (B, T, 4) true boxes, px.

    Returns:
        (B,) mean squared pixel error / 2048, one per window.
    """
    d = (np.asarray(pred, np.float64) - np.asarray(true, np.float64)) / PAPER_SCALE
    return np.mean(d * d, axis=(-2, -1)) * PAPER_SCALE


def mse_d(denoised: ArrayLike, box_obs: ArrayLike) -> NDArrayFloat:
    """MSE-D: the paper's MSE of the denoised boxes over the observation.

    Args:
        denoised: (B, T, 4) denoised boxes, px.
        box_obs: (B, T, 4) true boxes of the observed frames, px.

    Returns:
        (B,) :func:`paper_mse` per window.
    """
    return paper_mse(denoised, box_obs)


def mse_p(denoised: ArrayLike, future: ArrayLike, box_obs: ArrayLike, box_future: ArrayLike) -> NDArrayFloat:
    """MSE-P as the released code computes it: the paper's MSE over ``[denoised, future]``.

    Args:
        denoised: (B, T, 4) denoised boxes, px.
        future: (B, T_pred, 4) predicted future boxes, px.
        box_obs: (B, T, 4) true observed boxes, px.
        box_future: (B, T_pred, 4) true future boxes, px.

    Returns:
        (B,) :func:`paper_mse` over the L = T + T_pred concatenated frames.
    """
    return paper_mse(np.concatenate([denoised, future], axis=1), np.concatenate([box_obs, box_future], axis=1))


def mse_p_future(future: ArrayLike, box_future: ArrayLike) -> NDArrayFloat:
    """The paper's MSE of the future boxes only: what MSE-P should have meant.

    Args:
        future: (B, T_pred, 4) predicted future boxes, px.
        box_future: (B, T_pred, 4) true future boxes, px.

    Returns:
        (B,) :func:`paper_mse` per window.
    """
    return paper_mse(future, box_future)


def center_errors(pred: ArrayLike, true: ArrayLike) -> NDArrayFloat:
    """Distances between box centres.

    Args:
        pred: (..., T, 4) boxes, px.
        true: (..., T, 4) boxes, px (broadcast against ``pred``).

    Returns:
        (..., T) L2 distance between the centres, px.
    """
    d = box_centers(np.asarray(pred, np.float64)) - box_centers(np.asarray(true, np.float64))
    return np.sqrt(np.sum(d * d, axis=-1))


def ade(pred: ArrayLike, true: ArrayLike) -> NDArrayFloat:
    """Average displacement of the box centre over frames.

    Args:
        pred: (B, T, 4) boxes, px.
        true: (B, T, 4) boxes, px.

    Returns:
        (B,) mean centre error, px.
    """
    return center_errors(pred, true).mean(axis=-1)


def fde(pred: ArrayLike, true: ArrayLike) -> NDArrayFloat:
    """Displacement of the box centre at the last frame.

    Args:
        pred: (B, T, 4) boxes, px.
        true: (B, T, 4) boxes, px.

    Returns:
        (B,) centre error at frame T - 1, px.
    """
    return center_errors(pred[:, -1:], true[:, -1:])[:, 0]


def iou(pred: ArrayLike, true: ArrayLike) -> NDArrayFloat:
    """Intersection over union of boxes.

    Args:
        pred: (..., 4) boxes, px.
        true: (..., 4) boxes, px.

    Returns:
        (...) IoU in [0, 1]; 0 where either box is empty.
    """
    p = np.asarray(pred, np.float64)
    t = np.asarray(true, np.float64)
    pw, ph = np.maximum(p[..., 2], 0), np.maximum(p[..., 3], 0)
    tw, th = np.maximum(t[..., 2], 0), np.maximum(t[..., 3], 0)
    ix = np.clip(np.minimum(p[..., 0] + pw, t[..., 0] + tw) - np.maximum(p[..., 0], t[..., 0]), 0, None)
    iy = np.clip(np.minimum(p[..., 1] + ph, t[..., 1] + th) - np.maximum(p[..., 1], t[..., 1]), 0, None)
    inter = ix * iy
    union = pw * ph + tw * th - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(union > 0, inter / union, 0.0)
    return out


def mean_iou(pred: ArrayLike, true: ArrayLike) -> NDArrayFloat:
    """IoU averaged over frames.

    Args:
        pred: (B, T, 4) boxes, px.
        true: (B, T, 4) boxes, px.

    Returns:
        (B,) mean :func:`iou`.
    """
    return iou(pred, true).mean(axis=-1)


def horizon_curve(pred: ArrayLike, true: ArrayLike) -> NDArrayFloat:
    """Centre error by horizon, over windows.

    Args:
        pred: (B, T_pred, 4) future boxes, px.
        true: (B, T_pred, 4) true future boxes, px.

    Returns:
        (T_pred,) mean centre error at each future step, px.
    """
    return center_errors(pred, true).mean(axis=0)


def min_ade_k(future_k: ArrayLike, box_future: ArrayLike) -> NDArrayFloat:
    """minADE-K: the best mode's average centre error.

    Args:
        future_k: (B, K, T_pred, 4) future boxes of K modes, px.
        box_future: (B, T_pred, 4) true future boxes, px.

    Returns:
        (B,) the minimum over modes of the mean centre error, px.
    """
    e = center_errors(future_k, box_future[:, None])
    return e.mean(axis=-1).min(axis=-1)


def min_fde_k(future_k: ArrayLike, box_future: ArrayLike) -> NDArrayFloat:
    """minFDE-K: the best mode's final centre error.

    Args:
        future_k: (B, K, T_pred, 4) future boxes of K modes, px.
        box_future: (B, T_pred, 4) true future boxes, px.

    Returns:
        (B,) the minimum over modes of the centre error at the last frame, px.
    """
    e = center_errors(future_k[..., -1:, :], box_future[:, None, -1:])
    return e[..., 0].min(axis=-1)


def miss_rate(future_k: ArrayLike, box_future: ArrayLike, threshold_px: float) -> NDArrayFloat:
    """Misses: windows whose every mode ends too far off (the mean over windows is the miss rate).

    Args:
        future_k: (B, K, T_pred, 4) future boxes of K modes, px.
        box_future: (B, T_pred, 4) true future boxes, px.
        threshold_px: the final centre error beyond which a mode misses, px.

    Returns:
        (B,) 1.0 where every mode's final centre error exceeds ``threshold_px``, else 0.0.
    """
    return (min_fde_k(future_k, box_future) > threshold_px).astype(np.float64)


def world_ade(pred_xy: ArrayLike, true_xy: ArrayLike) -> NDArrayFloat:
    """Average distance between world tracks.

    Args:
        pred_xy: (B, T, 2) positions, m.
        true_xy: (B, T, 2) true positions, m.

    Returns:
        (B,) mean L2 distance, m; NaN where the truth is unknown.
    """
    d = np.asarray(pred_xy, np.float64) - np.asarray(true_xy, np.float64)
    return np.sqrt(np.sum(d * d, axis=-1)).mean(axis=-1)


def best_mode(future_prob: ArrayLike | None, B: int) -> NDArrayInt:
    """The most probable mode of each window.

    Args:
        future_prob: (B, K) the modes' probabilities, or None (a single mode).
        B: the number of windows.

    Returns:
        (B,) mode index; 0 where no probabilities are given.
    """
    if future_prob is None:
        return np.zeros(B, dtype=np.int64)
    return np.argmax(future_prob, axis=-1)
