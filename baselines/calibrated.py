"""``CalibratedPinhole``: a geometric baseline whose camera rig is learned from the training split.

A pole-mounted or vehicle-mounted camera of one benchmark shares its intrinsics and mount height
across scenes; only its place and direction change. ``fit`` estimates the shared focal length
(square pixels, principal point at the image centre, no roll) and mount height from training
windows, where the target's true boxes may be used: a pinhole camera is fitted to each training
window's context and target pairs, the medians are taken, and refined on a small grid by the
training targets' squared foot-point error with the pose fitted from the context alone. ``predict`` then solves only the
pose that remains (ground position, yaw, pitch: 4 parameters instead of the free homography's 8)
from each test window's context pairs, by robust least squares, and proceeds as
:class:`baselines.geometric.HomographyCV`: polynomial smoothing, constant velocity, boxes sized
from the context.

On the ``-calib`` track, where ``inputs.calib_sensor`` is not None, a window also carries a
causal calibration history: (sensor, box) pairs of other agents seen by the same camera in the
seconds before the window. Those pairs join the context pairs in every camera fit of that window
(the rig fits of ``fit`` and the pose fit of ``predict``): the fair form of pooling a scene's
windows. Without a history (None) the model is exactly the one above. Where the task gives each window's
intrinsics (``inputs.camera_K``, the v3 tasks), ``predict`` uses the window's focal length in place
of the learned one.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.optimize import least_squares

from oostraj_bench.geometry.camera import box_feet, look_rotation
from oostraj_bench.evaluation.protocol import Prediction
from oostraj_bench.data.samples import Inputs, WindowSet
from oostraj_bench.infra.errors import ConfigError, ModelError
from oostraj_bench.infra.opencv_dispatch import opencv_baseline

from oostraj_bench.baselines.geometric import polynomial_smooth
from oostraj_bench.baselines.image_geometry import (
    extrapolate,
    linear_velocity,
    pinhole_camera,
    render_boxes,
    window_homographies,
)


def _intrinsics(f: float, image_size: tuple[int, int]) -> np.ndarray:
    W, H = image_size
    return np.array([[f, 0.0, W / 2.0], [0.0, f, H / 2.0], [0.0, 0.0, 1.0]])


def rig_homography(pose: np.ndarray, f: float, height_m: float, image_size: tuple[int, int]) -> np.ndarray:
    """Ground-to-image homography (3, 3) of a camera at ``pose = (x, y, yaw, pitch)`` (m, rad)."""
    x, y, yaw, pitch = pose
    R = look_rotation(yaw, pitch, 0.0)
    t = -R @ np.array([x, y, height_m])
    return _intrinsics(f, image_size) @ np.column_stack([R[:, 0], R[:, 1], t])


def _residuals(pose, src, dst, f, h, size, prior):
    ph = np.column_stack([src, np.ones(len(src))]) @ rig_homography(pose, f, h, size).T
    w = np.maximum(ph[:, 2], 1e-3)
    r = (ph[:, :2] / w[:, None] - dst).ravel()
    if prior is None:
        return r
    pitch0, weight = prior
    return np.append(r, weight * (pose[3] - pitch0))


def fit_pose(src: np.ndarray, dst: np.ndarray, f: float, height_m: float, image_size: tuple[int, int],
             pitch_prior: tuple[float, float] | None = None) -> np.ndarray | None:
    """The pose ``(x, y, yaw, pitch)`` of a camera with known ``f`` and height fitted to pairs.

    ``src`` (P, 2) ground metres, ``dst`` (P, 2) pixels. Initialised by ``cv2.solvePnP`` with the
    known intrinsics, refined by soft-L1 least squares on the reprojection error, plus, with
    ``pitch_prior = (pitch0, weight)``, the term ``weight * (pitch - pitch0)`` (px per rad): a
    Gaussian prior on the pitch that steadies windows whose context says little about it. None
    where the pairs are too few or no fit succeeds.
    """
    ok = np.isfinite(src).all(axis=1) & np.isfinite(dst).all(axis=1)
    src, dst = src[ok], dst[ok]
    if len(src) < 4:
        return None
    mu = src.mean(axis=0)
    K = _intrinsics(f, image_size)
    try:
        with opencv_baseline():
            good, rv, tv = cv2.solvePnP(np.column_stack([src - mu, np.zeros(len(src))]), dst, K, None)
    except cv2.error:
        return None
    if not good:
        return None
    with opencv_baseline():
        R, _ = cv2.Rodrigues(rv)
    centre = -R.T @ tv[:, 0]
    fwd = R[2]
    p0 = np.array([centre[0] + mu[0], centre[1] + mu[1], np.arctan2(fwd[1], fwd[0]),
                   np.arcsin(np.clip(-fwd[2], -1.0, 1.0))])
    if pitch_prior is not None:
        p0[3] = pitch_prior[0]
    res = least_squares(_residuals, p0, args=(src, dst, f, height_m, image_size, pitch_prior), loss="soft_l1",
                        f_scale=20.0, max_nfev=60)
    return res.x if np.isfinite(res.x).all() else None


class CalibratedPinhole:
    """Pinhole camera with a learned rig (focal length, mount height, pitch prior) and a per-window pose.

    Args:
        calib_windows: training windows whose pinhole fits give the rig (seeded choice).
        pitch_prior: use the learned pitch as a prior in the per-window pose fit.
        smooth_degree: degree of the polynomial fitted to the observed sensor track.
        velocity_window: frames at the end of the smoothed track used for the velocity.
        frame_step: pairs are taken every ``frame_step`` frames.
        seed: the choice of calibration windows.
    """

    def __init__(self, calib_windows: int = 200, pitch_prior: bool = True, smooth_degree: int = 2,
                 velocity_window: int = 30, frame_step: int = 4, seed: int = 0) -> None:
        for name, v, lo in (("calib_windows", calib_windows, 1), ("smooth_degree", smooth_degree, 0),
                            ("velocity_window", velocity_window, 2), ("frame_step", frame_step, 1)):
            if not (isinstance(v, int) and v >= lo):
                raise ConfigError(f"{name}: expected an integer >= {lo}, got {v!r}")
        if not isinstance(pitch_prior, bool):
            raise ConfigError(f"pitch_prior: expected true or false, got {pitch_prior!r}")
        self.calib_windows = calib_windows
        self.pitch_prior = pitch_prior
        self.smooth_degree = smooth_degree
        self.velocity_window = velocity_window
        self.frame_step = frame_step
        self.seed = seed
        self.focal_px: float | None = None
        self.height_m: float | None = None
        self.pitch_rad = 0.0
        self.pitch_weight = 0.0

    def _pairs(self, inputs: Inputs, b: int) -> tuple[np.ndarray, np.ndarray]:
        m = inputs.context_mask[b]
        k = self.frame_step
        src = inputs.context_sensor[b, m, ::k].reshape(-1, 2).astype(np.float64)
        dst = box_feet(inputs.context_box[b, m, ::k].astype(np.float64)).reshape(-1, 2)
        return src, dst

    @staticmethod
    def _calib_pairs(inputs: Inputs, b: int) -> tuple[np.ndarray, np.ndarray]:
        """Window ``b``'s calibration pairs: sensor (P, 2) m and box feet (P, 2) px where
        ``calib_mask`` (B, M, Tc) holds; none where the inputs carry no calibration history."""
        sensor = inputs.calib_sensor
        if sensor is None:
            return np.zeros((0, 2)), np.zeros((0, 2))
        m = np.asarray(inputs.calib_mask[b], bool)                             # (M, Tc)
        src = sensor[b][m].astype(np.float64)                                  # (P, 2)
        dst = box_feet(inputs.calib_box[b][m].astype(np.float64))              # (P, 2)
        return src, dst

    def _window_pairs(self, inputs: Inputs, b: int) -> tuple[np.ndarray, np.ndarray]:
        """Context pairs then calibration pairs of window ``b``: (P, 2) m and (P, 2) px."""
        (src, dst), (cs, cd) = self._pairs(inputs, b), self._calib_pairs(inputs, b)
        if not len(cs):
            return src, dst
        return np.concatenate([src, cs]), np.concatenate([dst, cd])

    def fit(self, train: WindowSet, val: WindowSet | None = None) -> None:
        """Learn the rig: medians over training windows of pinhole fits to context + target pairs
        (and calibration-history pairs where the windows carry them)."""
        rng = np.random.default_rng(self.seed)
        idx = np.sort(rng.choice(len(train), min(self.calib_windows, len(train)), replace=False))
        size = train.inputs.image_size
        k = self.frame_step
        target_feet = box_feet(train.truth.box_obs[:, ::k].astype(np.float64))
        focal, height, pitch, resid = [], [], [], []
        for b in idx:
            src, dst = self._window_pairs(train.inputs, b)
            src = np.concatenate([src, train.inputs.target_sensor[b, ::k].astype(np.float64)])
            dst = np.concatenate([dst, target_feet[b]])
            fit = pinhole_camera(src, dst, size, refine=True)
            if fit is None:
                continue
            H, f, centre, R = fit
            focal.append(f)
            height.append(centre[2])
            pitch.append(np.arcsin(np.clip(-R[2, 2], -1.0, 1.0)))
            ph = np.column_stack([src, np.ones(len(src))]) @ H.T
            resid.append(np.median(np.linalg.norm(ph[:, :2] / ph[:, 2:3] - dst, axis=1)))
        if not focal:
            raise ValueError("CalibratedPinhole: no training window gave a camera fit")
        self.focal_px = float(np.median(focal))
        self.height_m = float(np.median(height))
        self.pitch_rad = float(np.median(pitch))
        # Prior weight: a pair's pixel noise over the pitch's spread across scenes (robust).
        spread = max(1.4826 * float(np.median(np.abs(np.asarray(pitch) - self.pitch_rad))), np.radians(1.0))
        self.pitch_weight = max(float(np.median(resid)), 1.0) / spread

    def predict(self, inputs: Inputs) -> Prediction:
        if self.focal_px is None or self.height_m is None:
            raise ModelError("CalibratedPinhole: predict() before fit()")
        size = inputs.image_size
        prior = (self.pitch_rad, self.pitch_weight) if self.pitch_prior else None
        H = window_homographies(inputs, "dlt")  # the fallback where a pose fit fails
        for b in range(len(inputs)):
            src, dst = self._window_pairs(inputs, b)
            f = self.focal_px if inputs.camera_K is None else float(inputs.camera_K[b, 0, 0])   # given: a calibrated camera
            pose = fit_pose(src, dst, f, self.height_m, size, prior)
            if pose is not None:
                H[b] = rig_homography(pose, f, self.height_m, size)
        world = polynomial_smooth(inputs.target_sensor.astype(np.float64), self.smooth_degree)
        v = linear_velocity(world, inputs.dt, self.velocity_window)
        future = extrapolate(world[:, -1], v, inputs.horizon, inputs.dt)
        den, fut = render_boxes(inputs, H, world, future)
        return Prediction(denoised_box=den, future_box=fut, denoised_world=world)
