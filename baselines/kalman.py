"""``KalmanHomography``: the oracle's smoother as a real baseline, with no truth at prediction.

The same constant-velocity Kalman filter + RTS smoother as the oracle reference
(:func:`oostraj_bench.evaluation.reference.rts_smooth`), but everything it needs is estimated: the GPS
variance from the training split's sensor-minus-truth residuals, the fix interval from how often
the nearest-sample sensor track changes, the process noise from the training truth tracks; the
camera is the per-window pinhole fit to the context pairs of
:class:`baselines.geometric.HomographyCV`, and boxes are sized from the context.
"""

from __future__ import annotations

import numpy as np

from oostraj_bench.evaluation.reference import process_noise, smooth_by_type
from oostraj_bench.evaluation.protocol import Prediction
from oostraj_bench.data.samples import Inputs, WindowSet

from oostraj_bench.baselines.image_geometry import extrapolate, render_boxes, window_homographies
from oostraj_bench.infra.errors import ConfigError, ModelError


def fix_interval(nearest: np.ndarray) -> int:
    """Frames between sensor fixes, from how often nearest-sample tracks (B, T, 2) change."""
    changes = np.any(np.diff(nearest, axis=1) != 0, axis=-1).sum()
    steps = nearest.shape[0] * (nearest.shape[1] - 1)
    return max(1, int(round(steps / max(int(changes), 1))))


class KalmanHomography:
    """Kalman/RTS smoothing with noise learned from the training split, pinhole camera per window.

    Args:
        homography: ``pinhole`` or ``dlt`` (see :func:`baselines.image_geometry.window_homographies`).
    """

    def __init__(self, homography: str = "pinhole") -> None:
        if homography not in ("pinhole", "dlt"):
            raise ConfigError(f"homography: expected 'pinhole' or 'dlt', got {homography!r}")
        self.homography = homography
        self.r_m2: float | None = None
        self.every = 10
        self.q: dict[str, float] = {}

    def fit(self, train: WindowSet, val: WindowSet | None = None) -> None:
        """Learn the GPS variance, the fix interval and the process noise from the training split."""
        res = (train.inputs.target_sensor - train.truth.world_obs).astype(np.float64)
        res = res[np.isfinite(res).all(axis=-1)]
        if res.size == 0:
            raise ValueError("KalmanHomography: the training split has no world truth to learn the noise from")
        self.r_m2 = float(np.mean(res.var(axis=0)))
        self.every = fix_interval(train.inputs.target_sensor_nearest.astype(np.float64))
        self.q = process_noise(train, train.inputs.dt)

    def predict(self, inputs: Inputs) -> Prediction:
        if self.r_m2 is None:
            raise ModelError("KalmanHomography: predict() before fit()")
        fallback = float(np.mean(list(self.q.values()))) if self.q else 1.0
        smooth, vel = smooth_by_type(inputs.target_sensor.astype(np.float64), inputs.target_type, inputs.dt,
                                     self.every, self.r_m2, self.q, fallback)
        future = extrapolate(smooth[:, -1], vel, inputs.horizon, inputs.dt)
        H = window_homographies(inputs, self.homography)
        den, fut = render_boxes(inputs, H, smooth, future)
        return Prediction(denoised_box=den, future_box=fut, denoised_world=smooth)
