"""The oracle reference: the line to beat, shown on boards but never a submission.

It is given the **true camera** of each window (and nothing else of the truth) and smooths the
target's sensor track with a constant-velocity Kalman filter and Rauch-Tung-Striebel smoother,
tuned to the task's true GPS noise (measurement variance ``sigma_white^2 + sigma_bias^2`` per
axis, one fix per ``1 / rate_hz`` s) and to the process noise measured on the training split's
true tracks. The smoothed track is projected through the true camera as a 3D box of the agent
type's typical size, heading along the velocity; the future continues the last filtered
velocity. Vectorised over windows: every window shares dt and noise, so the gains are computed
once.
"""

from __future__ import annotations

import numpy as np

from oostraj_bench.camera import box_corners
from oostraj_bench.protocol import Prediction
from oostraj_bench.windows import Inputs, Truth, WindowSet

#: Typical 3D box (length, width, height) m by agent type.
TYPICAL_SIZE = {"pedestrian": (0.3, 0.5, 1.75), "vehicle": (4.5, 1.8, 1.5), "cyclist": (1.8, 0.6, 1.7)}


def process_noise(train: WindowSet, dt: float) -> dict[str, float]:
    """White-acceleration spectral density (m^2/s^3) per agent type, from training truth tracks.

    Robust (median absolute deviation): SUMO's pedestrians jump now and then where a sidewalk
    meets a walking area, and a mean of squares would be dominated by those few steps.
    """
    out = {}
    world = train.truth.world_obs.astype(np.float64)
    for kind in sorted(set(train.inputs.target_type.tolist())):
        w = world[train.inputs.target_type == kind]
        acc = np.diff(w, n=2, axis=1) / dt ** 2
        acc = acc[np.isfinite(acc).all(axis=-1)]
        sigma = 1.4826 * np.median(np.abs(acc - np.median(acc, axis=0)), axis=0) if acc.size else None
        out[kind] = float(np.mean(sigma ** 2) * dt) if acc.size else 1.0
    return out


def rts_smooth(z: np.ndarray, dt: float, every: int, r: float, q: float) -> tuple[np.ndarray, np.ndarray]:
    """Constant-velocity Kalman filter + RTS smoother on tracks (B, T, 2) m.

    Measurements are taken every ``every`` frames (variance ``r`` m^2 per axis); ``q`` is the
    white-acceleration density. Returns the smoothed positions (B, T, 2) and the filtered
    velocity at the last frame (B, 2).
    """
    B, T, _ = z.shape
    F = np.array([[1.0, dt], [0.0, 1.0]])
    Q = q * np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
    H = np.array([[1.0, 0.0]])
    # One axis at a time shares the same matrices: state (B, 2 axes, 2), covariance (2, 2).
    x = np.zeros((B, 2, 2))
    x[:, :, 0] = z[:, 0]
    P = np.diag([r, 4.0])
    xs_f, Ps_f, xs_p, Ps_p = [], [], [], []
    for k in range(T):
        if k:
            x = x @ F.T
            P = F @ P @ F.T + Q
        xs_p.append(x.copy())
        Ps_p.append(P.copy())
        if k % every == 0 or k == T - 1:
            S = float((H @ P @ H.T)[0, 0]) + r
            K = (P @ H.T / S)[:, 0]
            innov = z[:, k] - x[:, :, 0]
            x = x + innov[..., None] * K
            P = P - np.outer(K, H @ P)
        xs_f.append(x.copy())
        Ps_f.append(P.copy())
    xs = xs_f[-1]
    out = np.empty((B, T, 2))
    out[:, -1] = xs[:, :, 0]
    for k in range(T - 2, -1, -1):
        C = Ps_f[k] @ F.T @ np.linalg.inv(Ps_p[k + 1])
        xs = xs_f[k] + (xs - xs_p[k + 1]) @ C.T
        out[:, k] = xs[:, :, 0]
    return out, xs_f[-1][:, :, 1]


def _boxes(xy: np.ndarray, vel: np.ndarray, types: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Boxes (B, T, 4) of typical-size agents at (B, T, 2) heading along (B, T, 2), cameras (B, T, 3, 4)."""
    size = np.array([TYPICAL_SIZE.get(t, TYPICAL_SIZE["pedestrian"]) for t in types])       # (B, 3)
    heading = np.arctan2(vel[..., 1], vel[..., 0])
    corners = box_corners(xy[..., 0], xy[..., 1], heading, size[:, None, 0], size[:, None, 1], size[:, None, 2])
    B, T = xy.shape[:2]
    # P = K [R | t] maps [X, 1] to homogeneous pixels whose last coordinate is the depth.
    M = P[..., :3].astype(np.float64).reshape(-1, 3, 3)
    p4 = P[..., 3].astype(np.float64).reshape(-1, 3)
    cam = np.einsum("mij,mpj->mpi", M, corners.reshape(-1, 8, 3)) + p4[:, None, :]
    z = cam[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u, v = cam[..., 0] / z, cam[..., 1] / z
    box = np.stack([u.min(-1), v.min(-1), u.max(-1) - u.min(-1), v.max(-1) - v.min(-1)], axis=-1)
    behind = (z <= 0.1).any(axis=-1)
    box[behind] = np.nan
    return box.reshape(B, T, 4)


def oracle_predict(inputs: Inputs, truth: Truth, gps: dict, q: dict[str, float]) -> Prediction:
    """The oracle's prediction for windows with known cameras (``truth.camera_P`` not None)."""
    if truth.camera_P is None:
        raise ValueError("the oracle needs the true camera")
    T, Tp, dt = inputs.target_sensor.shape[1], inputs.horizon, inputs.dt
    r = float(gps.get("sigma_white_m", 1.0)) ** 2 + float(gps.get("sigma_bias_m", 1.5)) ** 2
    every = max(1, int(round(1.0 / (float(gps.get("rate_hz", 1.0)) * dt))))
    z = inputs.target_sensor.astype(np.float64)
    smooth = np.empty_like(z)
    vel = np.empty((len(z), 2))
    for kind in sorted(set(inputs.target_type.tolist())):
        sel = inputs.target_type == kind
        smooth[sel], vel[sel] = rts_smooth(z[sel], dt, every, r, q.get(kind, 1.0))
    future = smooth[:, -1:, :] + vel[:, None, :] * (np.arange(1, Tp + 1)[None, :, None] * dt)
    v_obs = np.gradient(smooth, dt, axis=1)
    v_fut = np.broadcast_to(vel[:, None, :], future.shape)
    P = truth.camera_P
    den = _boxes(smooth, v_obs, inputs.target_type, P[:, :T])
    fut = _boxes(future, v_fut, inputs.target_type, P[:, T:])
    W, H = inputs.image_size
    for b in (den, fut):  # a point that falls behind the camera: keep the prediction finite
        bad = ~np.isfinite(b)
        b[bad] = 0.0
        np.clip(b, [-W, -H, 0, 0], [2 * W, 2 * H, 3 * W, 3 * H], out=b)
    return Prediction(denoised_box=den, future_box=fut, denoised_world=smooth)
