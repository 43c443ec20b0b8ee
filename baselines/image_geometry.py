"""Shared geometry of the geometric baselines: per-window homographies and box sizes, estimated
from the in-view (context) pairs only, through the public API of ``oostraj_bench``.

For each window the ground-to-image homography is fitted to (context sensor position, context
box foot point) pairs over the observation. Box sizes follow the ground-plane rule that an
agent's pixel height and width grow linearly with the image row of its foot point; the line is
fitted to context agents of the target's type where there are any.
"""

from __future__ import annotations

import cv2
import numpy as np

from oostraj_bench.geometry.camera import box_feet
from oostraj_bench.infra.opencv_dispatch import opencv_baseline
from oostraj_bench.geometry.homography import apply_homography, estimate_homography
from oostraj_bench.data.samples import Inputs

#: How far outside the image (in image sizes) projected points are clipped: eligible targets
#: have box centres inside the extended image plane [-W, 2W] x [-H, 2H] by the task definition.
CLIP_IMAGES = 1.0


def _affine_homography(world: np.ndarray, pix: np.ndarray) -> np.ndarray | None:
    if len(world) < 3:
        return None
    A = np.column_stack([world, np.ones(len(world))])
    sol, *_ = np.linalg.lstsq(A, pix, rcond=None)
    H = np.eye(3)
    H[:2, :] = sol.T
    return H


def pinhole_camera(world: np.ndarray, pix: np.ndarray, image_size: tuple[int, int],
                   n_focal: int = 10, refine: bool = False) -> tuple[np.ndarray, float, np.ndarray, np.ndarray] | None:
    """A pinhole camera fitted to ground/image pairs (P, 2) m / (P, 2) px.

    Assumes square pixels and the principal point at the image centre; the focal length is
    searched on a log grid from 0.3 to 2 image widths, the pose solved by ``cv2.solvePnP`` for
    each (then, with ``refine``, by a golden-section search between the best grid point's
    neighbours), and the fit with the smallest mean reprojection error kept: 7 physical parameters
    instead of the free homography's 8. On synth-urban-static-v1 it halves the free
    homography's error (SUM 75 against 123), so it is the default.

    Returns:
        ``(H, f, centre, R)``: the ground-to-image homography (3, 3), the focal length (px), the
        camera centre (3,) in world metres and the world-to-camera rotation (3, 3); None when no
        fit succeeds.
    """
    W, Hh = image_size
    ok = np.isfinite(world).all(axis=1) & np.isfinite(pix).all(axis=1)
    world, pix = world[ok], pix[ok]
    if len(world) < 4:
        return None
    mu = world.mean(axis=0)
    obj = np.column_stack([world - mu, np.zeros(len(world))])

    def solve(f: float):
        K = np.array([[f, 0.0, W / 2.0], [0.0, f, Hh / 2.0], [0.0, 0.0, 1.0]])
        try:
            with opencv_baseline():
                good, rv, tv = cv2.solvePnP(obj, pix, K, None, flags=cv2.SOLVEPNP_ITERATIVE)
        except cv2.error:
            return None
        if not good:
            return None
        with opencv_baseline():
            proj, _ = cv2.projectPoints(obj, rv, tv, K, None)
        err = float(np.mean(np.linalg.norm(proj[:, 0] - pix, axis=1)))
        return (err, f, K, rv, tv) if np.isfinite(err) else None

    grid = np.geomspace(0.3 * W, 2.0 * W, n_focal)
    fits = [solve(f) for f in grid]
    scored = [(fit[0], i) for i, fit in enumerate(fits) if fit is not None]
    if not scored:
        return None
    _, i = min(scored)
    best = fits[i]
    # Refine between the neighbouring grid points (golden section on log f).
    lo, hi = np.log(grid[max(i - 1, 0)]), np.log(grid[min(i + 1, n_focal - 1)])
    g = (np.sqrt(5.0) - 1.0) / 2.0
    for _ in range(8 if refine else 0):
        a, b = hi - g * (hi - lo), lo + g * (hi - lo)
        fa, fb = solve(float(np.exp(a))), solve(float(np.exp(b)))
        ea = fa[0] if fa else np.inf
        eb = fb[0] if fb else np.inf
        for cand in (fa, fb):
            if cand is not None and cand[0] < best[0]:
                best = cand
        if ea < eb:
            hi = b
        else:
            lo = a
    _, f, K, rv, tv = best
    with opencv_baseline():
        R, _ = cv2.Rodrigues(rv)
    H = K @ np.column_stack([R[:, 0], R[:, 1], tv[:, 0]])
    H = H @ np.array([[1.0, 0.0, -mu[0]], [0.0, 1.0, -mu[1]], [0.0, 0.0, 1.0]])
    centre = -R.T @ tv[:, 0] + np.array([mu[0], mu[1], 0.0])
    return H / np.linalg.norm(H), float(f), centre, R


def pinhole_homography(world: np.ndarray, pix: np.ndarray, image_size: tuple[int, int],
                       n_focal: int = 10) -> np.ndarray | None:
    """The ground-to-image homography of :func:`pinhole_camera`, or None."""
    fit = pinhole_camera(world, pix, image_size, n_focal)
    return None if fit is None else fit[0]


def window_homographies(inputs: Inputs, method: str = "pinhole", ransac_px: float | None = None,
                        frame_step: int = 4) -> np.ndarray:
    """(B, 3, 3) ground-to-image homographies fitted to each window's context pairs.

    ``method`` is ``pinhole`` (:func:`pinhole_homography`) or ``dlt`` (a free homography,
    OpenCV's normalised DLT); pairs are taken every ``frame_step`` frames. Falls back to the free
    homography, then an affine fit where a fit is degenerate, and to a map onto the image centre
    where there is no context at all.
    """
    B = len(inputs)
    W, Hh = inputs.image_size
    out = np.empty((B, 3, 3))
    if method not in ("pinhole", "dlt"):
        raise ValueError(f"method: expected 'pinhole' or 'dlt', got {method!r}")
    feet = box_feet(inputs.context_box[:, :, ::frame_step].astype(np.float64))     # (B, N, T', 2)
    world = inputs.context_sensor[:, :, ::frame_step].astype(np.float64)           # (B, N, T', 2)
    for b in range(B):
        m = inputs.context_mask[b]
        src = world[b, m].reshape(-1, 2)
        dst = feet[b, m].reshape(-1, 2)
        H = pinhole_homography(src, dst, inputs.image_size) if method == "pinhole" else None
        if H is None or not _plausible(H, src, dst, W, Hh):
            H = estimate_homography(src, dst, ransac_px)
        if H is None or not _plausible(H, src, dst, W, Hh):
            H = _affine_homography(src, dst)
        if H is None:
            H = np.array([[0.0, 0.0, W / 2], [0.0, 0.0, Hh / 2], [0.0, 0.0, 1.0]])
        out[b] = H
    return out


def _plausible(H: np.ndarray, src: np.ndarray, dst: np.ndarray, W: int, Hh: int) -> bool:
    """A fitted homography must keep every context point in front (w > 0) and fit it roughly."""
    ph = np.column_stack([src, np.ones(len(src))]) @ H.T
    if (ph[:, 2] <= 0).any():
        return False
    err = np.linalg.norm(ph[:, :2] / ph[:, 2:3] - dst, axis=1)
    return bool(np.median(err) < 0.25 * max(W, Hh))


def project(H: np.ndarray, xy: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """Ground points (B, T, 2) m through per-window ``H`` (B, 3, 3) to pixels (B, T, 2), clipped."""
    W, Hh = image_size
    p = apply_homography(H, xy)
    p[..., 0] = np.clip(p[..., 0], -CLIP_IMAGES * W, (1 + CLIP_IMAGES) * W)
    p[..., 1] = np.clip(p[..., 1], -CLIP_IMAGES * Hh, (1 + CLIP_IMAGES) * Hh)
    return p


def size_lines(inputs: Inputs) -> np.ndarray:
    """(B, 2, 2) per-window lines ``[[a_w, b_w], [a_h, b_h]]``: size = a + b * foot_y (pixels).

    Fitted to context agents of the target's type (all context where none share it); a constant
    (the median) where the foot rows span less than 10 px.
    """
    B = len(inputs)
    out = np.zeros((B, 2, 2))
    box = inputs.context_box.astype(np.float64)
    for b in range(B):
        m = inputs.context_mask[b]
        same = m & (inputs.context_type[b] == inputs.target_type[b])
        sel = same if same.any() else m
        bx = box[b, sel].reshape(-1, 4)
        if len(bx) == 0:
            out[b] = [[20.0, 0.0], [50.0, 0.0]]
            continue
        y = bx[:, 1] + bx[:, 3]
        for k, col in enumerate((2, 3)):
            v = bx[:, col]
            if np.ptp(y) < 10.0:
                out[b, k] = [np.median(v), 0.0]
            else:
                slope, icpt = np.polyfit(y, v, 1)
                out[b, k] = [icpt, slope]
    return out


def boxes_from_feet(feet: np.ndarray, lines: np.ndarray, max_size: np.ndarray) -> np.ndarray:
    """Boxes (B, T, 4) standing on foot points (B, T, 2) with sizes from ``lines`` (B, 2, 2).

    Sizes are clamped to [2 px, ``max_size`` (B, 2)].
    """
    y = feet[..., 1]
    w = lines[:, None, 0, 0] + lines[:, None, 0, 1] * y
    h = lines[:, None, 1, 0] + lines[:, None, 1, 1] * y
    w = np.clip(w, 2.0, max_size[:, None, 0])
    h = np.clip(h, 2.0, max_size[:, None, 1])
    return np.stack([feet[..., 0] - 0.5 * w, feet[..., 1] - h, w, h], axis=-1)


def max_sizes(inputs: Inputs) -> np.ndarray:
    """(B, 2) twice the largest context box width and height of each window, at least 4 px."""
    box = np.where(inputs.context_mask[:, :, None, None], inputs.context_box, 0.0)
    return np.maximum(2.0 * box[..., 2:4].max(axis=(1, 2)), 4.0)


def linear_velocity(xy: np.ndarray, dt: float, window: int) -> np.ndarray:
    """(B, 2) least-squares velocity (units/s) over the last ``window`` frames of tracks (B, T, 2)."""
    seg = xy[:, -window:]
    n = seg.shape[1]
    if n < 2:
        return np.zeros((xy.shape[0], 2))
    tt = (np.arange(n) - (n - 1) / 2.0) * dt
    return np.einsum("t,btd->bd", tt, seg - seg.mean(axis=1, keepdims=True)) / np.sum(tt * tt)


def extrapolate(last: np.ndarray, velocity: np.ndarray, horizon: int, dt: float) -> np.ndarray:
    """(B, horizon, 2) constant-velocity future from the last point (B, 2) and velocity (B, 2)."""
    k = np.arange(1, horizon + 1)[None, :, None] * dt
    return last[:, None, :] + velocity[:, None, :] * k


def render_boxes(inputs: Inputs, H: np.ndarray, obs_xy: np.ndarray, future_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Boxes (B, T_obs, 4) and (B, T_pred, 4) px for ground tracks (B, T_obs, 2) / (B, T_pred, 2) m.

    The tracks are projected through the per-window homographies ``H`` (B, 3, 3) and the boxes
    sized by :func:`size_lines`, capped by :func:`max_sizes`.
    """
    lines, cap = size_lines(inputs), max_sizes(inputs)
    den = boxes_from_feet(project(H, obs_xy, inputs.image_size), lines, cap)
    fut = boxes_from_feet(project(H, future_xy, inputs.image_size), lines, cap)
    return den, fut
