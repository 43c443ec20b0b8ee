"""``SensorConstant``: constant position or constant velocity in sensor space, no denoising.

The raw sensor track is projected through the per-window homography estimated from the context
pairs (as in :mod:`baselines.geometric`); the future holds the last sensor position
(``mode="position"``) or continues the velocity of the last ``velocity_window`` raw samples
(``mode="velocity"``). It shows what the sensor alone gives once mapped into the image.
"""

from __future__ import annotations

import numpy as np

from oostraj_bench.protocol import Prediction
from oostraj_bench.windows import Inputs, WindowSet

from baselines.image_geometry import extrapolate, linear_velocity, render_boxes, window_homographies

MODES = ("position", "velocity")


class SensorConstant:
    """Raw sensor track projected; constant position or velocity for the future.

    Args:
        mode: ``position`` or ``velocity``.
        velocity_window: frames of the raw track used for the velocity.
        homography: ``pinhole`` or ``dlt``, as in :class:`baselines.geometric.HomographyCV`.
    """

    def __init__(self, mode: str = "velocity", velocity_window: int = 20, homography: str = "pinhole") -> None:
        if homography not in ("pinhole", "dlt"):
            raise TypeError(f"homography: expected 'pinhole' or 'dlt', got {homography!r}")
        self.homography = homography
        if mode not in MODES:
            raise TypeError(f"mode: expected one of {MODES}, got {mode!r}")
        if not (isinstance(velocity_window, int) and velocity_window >= 2):
            raise TypeError(f"velocity_window: expected an integer >= 2, got {velocity_window!r}")
        self.mode = mode
        self.velocity_window = velocity_window

    def fit(self, train: WindowSet, val: WindowSet | None = None) -> None:
        """Nothing to learn."""

    def predict(self, inputs: Inputs) -> Prediction:
        H = window_homographies(inputs, self.homography)
        raw = inputs.target_sensor.astype(np.float64)
        v = linear_velocity(raw, inputs.dt, self.velocity_window) if self.mode == "velocity" else np.zeros((len(raw), 2))
        future = extrapolate(raw[:, -1], v, inputs.horizon, inputs.dt)
        den, fut = render_boxes(inputs, H, raw, future)
        return Prediction(denoised_box=den, future_box=fut, denoised_world=raw)
