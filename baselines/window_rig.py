"""A pole camera's rig read off one window's boxes: single-view metrology on the visible
pedestrians.

On a task whose scenes each draw their own mount height, pitch and roll (the v3 tasks), the rig
learned as the training cameras' median is wrong for most test scenes, and it is most of
RigPose's error (on the static v3 mini: SUM 26.7 with the median rig, 5.9 with each window's
true rig, 1.1 with its whole true camera). A window's boxes tell its rig: every pedestrian is one
height ``H`` (learned at fit), so a box's pixel height says how far it stands, and where its foot
falls below the horizon says how high the camera is. To first order (normalised image
coordinates, ``y = (v - cy) / fy``, ``x = (u - cx) / fx``), a box with foot row ``y_b``, height
``h`` and column ``x`` satisfies::

    y_b = -tan(pitch) + (height / H) * h - tan(roll) * x

which is linear in three unknowns: :func:`linear_rigs` solves it per window (IRLS). The exact
model (:func:`box_heights`: the head height a rig implies for each box, through the rays of its
foot and top pixels) is then fitted by Gauss-Newton with a prior on the rig learned from the
training cameras (:func:`window_rigs`), so that a window whose boxes barely tell (few boxes, all
at one distance) stays near the training rigs' mean, and each estimate comes with its standard
deviation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oostraj_bench.geometry.camera import look_rotation

#: The rig's three parameters, in this order: mount height m, pitch rad (down), roll rad.
RIG_KEYS = ("height_m", "pitch", "roll")


@dataclass(frozen=True)
class RigPrior:
    """What the training cameras say of a rig before a window's boxes do: the mean and standard
    deviation of each of :data:`RIG_KEYS` (m, rad, rad), and the spread of a box's log head
    height about its type's (``sigma_log_h``: the boxes' own noise, learned)."""

    mean: tuple[float, float, float]
    sd: tuple[float, float, float]
    sigma_log_h: float


def _normalised(box: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Foot column, foot row and top row of boxes (B, P, 4) px in normalised coordinates through
    intrinsics ``K`` (B, 3, 3); each (B, P)."""
    fx, fy, cx, cy = (K[:, 0, 0, None], K[:, 1, 1, None], K[:, 0, 2, None], K[:, 1, 2, None])
    x = (box[..., 0] + 0.5 * box[..., 2] - cx) / fx
    yb = (box[..., 1] + box[..., 3] - cy) / fy
    yt = (box[..., 1] - cy) / fy
    return x, yb, yt, box[..., 3] / fy


def _depressions(box: np.ndarray, K: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``a``, the tangent of the foot pixel's depression below the horizon, and ``b``, of the top
    pixel's elevation above it, of boxes (B, P, 4) px through intrinsics ``K`` (B, 3, 3) on
    cameras tilted by ``pitch`` and ``roll`` (B,) rad; each (B, P)."""
    x, yb, yt, _ = _normalised(box, K)
    R = look_rotation(np.zeros_like(pitch), pitch, roll)                     # (B, 3, 3) rows: right, down, fwd

    def ray(y: np.ndarray) -> np.ndarray:
        return x[..., None] * R[:, None, 0] + y[..., None] * R[:, None, 1] + R[:, None, 2]

    rf, rt = ray(yb), ray(yt)
    with np.errstate(divide="ignore", invalid="ignore"):
        return -rf[..., 2] / np.hypot(rf[..., 0], rf[..., 1]), rt[..., 2] / np.hypot(rt[..., 0], rt[..., 1])


def box_heights(box: np.ndarray, K: np.ndarray, height_m: np.ndarray, pitch: np.ndarray, roll: np.ndarray,
                extent_m: np.ndarray | float = 0.0) -> np.ndarray:
    """The head height (B, P) m that rigs ``height_m``, ``pitch``, ``roll`` (each (B,)) imply for
    boxes (B, P, 4) px of agents standing on the ground. A box's bottom is its footprint's near
    edge, its top the far edge of its roof: with the footprint reaching ``extent_m`` (B, P) m on
    either side of its centre along the ray, the foot ray meets the ground at ``d - e`` and the
    top ray passes ``d + e`` away at the head height, so ``H = height (a + b) / a + 2 e b``
    (``a``, ``b``: :func:`_depressions`). NaN where the foot is not below the horizon."""
    a, b = _depressions(box, K, pitch, roll)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = height_m[:, None] * (a + b) / a + 2.0 * extent_m * b
    return np.where(a > 1e-4, out, np.nan)


def linear_rigs(box: np.ndarray, w: np.ndarray, K: np.ndarray, head_m: np.ndarray,
                iterations: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """The first-order rig of each window (module docstring): (B, 3) ``(height_m, pitch, roll)``
    and the number of boxes that carried it (B,), from boxes (B, P, 4) px with weights ``w``
    (B, P) (0: not a pedestrian's box, or none), each box's type's head height ``head_m`` (B, P)
    m. Huber-weighted least squares (IRLS); NaN rows where fewer than four boxes count."""
    x, yb, _, h = _normalised(box, K)
    X = np.stack([np.ones_like(h), h / np.where(head_m > 0, head_m, 1.0), -x], axis=-1)   # (B, P, 3)
    X = np.where((w > 0)[..., None], np.nan_to_num(X), 0.0)
    y = np.where(w > 0, np.nan_to_num(yb), 0.0)
    n = (w > 0).sum(1)
    weight = w.astype(np.float64)
    beta = np.zeros((len(box), 3))
    for _ in range(iterations):
        A = np.einsum("bpi,bp,bpj->bij", X, weight, X) + 1e-12 * np.eye(3)
        beta = np.linalg.solve(A, np.einsum("bpi,bp,bp->bi", X, weight, y)[..., None])[..., 0]
        r = y - np.einsum("bpi,bi->bp", X, beta)
        s = 1.4826 * np.sqrt(np.einsum("bp,bp->b", (w > 0), r ** 2) / np.maximum(n, 1)) + 1e-9
        weight = w * np.minimum(1.0, 2.0 * s[:, None] / np.maximum(np.abs(r), 1e-12))
    rig = np.column_stack([beta[:, 1], np.arctan(-beta[:, 0]), np.arctan(beta[:, 2])])
    rig[n < 4] = np.nan
    return rig, n


def window_rigs(box: np.ndarray, w: np.ndarray, K: np.ndarray, head_m: np.ndarray, prior: RigPrior,
                extent_m: np.ndarray | float = 0.0, sigma: np.ndarray | float | None = None, iterations: int = 6,
                huber: float = 2.5, start: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Each window's rig (B, 3) ``(height_m, pitch, roll)`` m, rad, rad and its standard deviation
    (B, 3): the exact model (:func:`box_heights` with each box's type's ``extent_m``, against its
    ``head_m`` (B, P), in
    log height, Huber-weighted) fitted by Gauss-Newton from the first-order rig
    (:func:`linear_rigs`, the prior's mean where it has none), with the prior's mean and standard
    deviation as three more residuals; ``sigma`` (B, P): each box's log-height spread (default the
    prior's). A window without a box of a rig type gets the prior. ``start`` (B, 3): where the
    Gauss-Newton steps begin instead (the fit's objective has more than one minimum where few
    boxes tell: :class:`baselines.rig_pose_window.WindowRigPose` tries more than one start)."""
    B = len(box)
    mean, sd = np.asarray(prior.mean, np.float64), np.asarray(prior.sd, np.float64)
    lo, hi = mean - 4.0 * sd, mean + 4.0 * sd
    if start is None:
        start, _ = linear_rigs(box, w, K, head_m)
    theta = np.where(np.isfinite(start) & (start > lo) & (start < hi), start, mean)        # (B, 3)
    log_head = np.log(np.where(head_m > 0, head_m, 1.0))
    sigma = prior.sigma_log_h if sigma is None else np.where(w > 0, sigma, 1.0)
    steps = np.array([1e-3, 1e-5, 1e-5])                                                     # m, rad, rad

    def residuals(t: np.ndarray) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            r = (np.log(box_heights(box, K, t[:, 0], t[:, 1], t[:, 2], extent_m)) - log_head) / sigma
        return np.where((w > 0) & np.isfinite(r), r, 0.0)

    cov = np.broadcast_to(np.diag(sd ** 2), (B, 3, 3)).copy()
    for _ in range(iterations):
        r = residuals(theta)
        J = np.stack([(residuals(theta + np.eye(3)[k] * steps[k]) - r) / steps[k] for k in range(3)], axis=-1)
        hub = np.minimum(1.0, huber / np.maximum(np.abs(r), 1e-12)) * (w > 0)
        A = np.einsum("bpi,bp,bpj->bij", J, hub, J) + np.diag(1.0 / sd ** 2)
        g = np.einsum("bpi,bp,bp->bi", J, hub, r) + (theta - mean) / sd ** 2
        delta = -np.linalg.solve(A, g[..., None])[..., 0]
        theta = np.clip(theta + delta, lo, hi)
        cov = np.linalg.inv(A)
    return theta, np.sqrt(np.einsum("bii->bi", cov))


def learn_prior(box: np.ndarray, w: np.ndarray, K: np.ndarray, rigs: np.ndarray, types: np.ndarray,
                kinds: tuple[str, ...]) -> tuple[dict[str, tuple[float, float, float]], RigPrior]:
    """From training windows' boxes (B, P, 4) px, weights ``w`` (B, P), intrinsics ``K`` (B, 3, 3),
    true rigs ``rigs`` (B, 3) and each box's type ``types`` (B, P): each type of ``kinds``'s
    ``(head height, extent, log-height spread)`` as the boxes show them (:func:`box_heights`:
    least squares of ``height (a + b) / a = H - 2 e b`` through the true rigs; the spread 1.4826
    MAD about it), and the prior: the rigs' mean and standard deviation, the first type's spread."""
    a, b = _depressions(box, K, rigs[:, 1], rigs[:, 2])
    with np.errstate(divide="ignore", invalid="ignore"):
        y = rigs[:, 0, None] * (a + b) / a
    shape: dict[str, tuple[float, float, float]] = {}
    for kind in kinds:
        sel = (w > 0) & (types == kind) & (a > 1e-4) & np.isfinite(y) & np.isfinite(b)
        if sel.sum() < 10:
            continue
        X = np.column_stack([np.ones(int(sel.sum())), -2.0 * b[sel]])
        H, e = np.linalg.lstsq(X, y[sel], rcond=None)[0]
        for _ in range(3):   # the fit again without the boxes it misses by far (clipped by the image edge)
            r = np.abs(np.log(np.maximum(y[sel] + 2.0 * e * b[sel], 1e-6) / H))
            keep = r < 5.0 * 1.4826 * np.median(r) + 1e-9
            H, e = np.linalg.lstsq(X[keep], y[sel][keep], rcond=None)[0]
        r = np.abs(np.log(np.maximum(y[sel] + 2.0 * e * b[sel], 1e-6) / H))
        shape[kind] = (float(H), float(e), max(float(1.4826 * np.median(r)), 1e-3))
    sigma = next(iter(shape.values()))[2] if shape else 0.05
    sd = np.maximum(rigs.std(axis=0), np.array([0.05, np.radians(0.2), np.radians(0.2)]))
    return shape, RigPrior(tuple(map(float, rigs.mean(axis=0))), tuple(map(float, sd)), max(sigma, 1e-3))
