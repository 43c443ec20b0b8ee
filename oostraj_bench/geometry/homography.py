"""The ground-plane homography: from a camera, and estimated from correspondences (OpenCV).

A homography ``H`` (3, 3) maps ground points ``[x, y, 1]`` (metres, z = 0) to homogeneous pixels.
For a camera ``K [R | t]`` it is ``K [r1 r2 t]``. Given in-view agents' sensor positions and the
foot points of their boxes, it can be estimated without knowing the camera: this is the geometric
content of the paper's Camera Parameters Estimator.
"""

from __future__ import annotations

import cv2
import numpy as np

from oostraj_bench.geometry.camera import Camera
from oostraj_bench.infra.opencv_dispatch import opencv_baseline


def ground_homography(camera: Camera) -> np.ndarray:
    """The (3, 3) homography from the world ground plane (m) to pixels of ``camera``."""
    return camera.K @ np.column_stack([camera.R[:, 0], camera.R[:, 1], camera.t])


def apply_homography(H: np.ndarray, xy: np.ndarray, min_w: float = 1e-6) -> np.ndarray:
    """Map points (..., 2) through ``H`` (3, 3) or batched ``H`` (..., 3, 3) to (..., 2).

    The homogeneous coordinate is clamped to at least ``min_w`` so that points beyond the
    horizon give large finite values rather than flipping to the other side.
    """
    H = np.asarray(H, dtype=np.float64)
    xy = np.asarray(xy, dtype=np.float64)
    ones = np.ones(xy.shape[:-1] + (1,))
    ph = np.concatenate([xy, ones], axis=-1)
    if H.ndim == 2:
        out = ph @ H.T
    else:
        out = np.einsum("...ij,...tj->...ti", H, ph)
    w = np.maximum(out[..., 2:3], min_w)
    return out[..., :2] / w


def estimate_homography(
    world_xy: np.ndarray, pixel_xy: np.ndarray, ransac_px: float | None = None
) -> np.ndarray | None:
    """Estimate the ground-to-pixel homography from correspondences.

    Args:
        world_xy: (P, 2) ground positions, metres.
        pixel_xy: (P, 2) the same points in the image, pixels.
        ransac_px: RANSAC reprojection threshold in pixels; None for plain least squares (DLT
            with OpenCV's normalisation).

    Returns:
        ``H`` (3, 3) with unit Frobenius norm and the sign that puts the given points in front
        of the camera (positive homogeneous coordinate, as :func:`apply_homography` expects),
        or None when the points are too few (< 4), degenerate, or OpenCV finds no solution.
    """
    src = np.asarray(world_xy, dtype=np.float64)
    dst = np.asarray(pixel_xy, dtype=np.float64)
    ok = np.isfinite(src).all(axis=1) & np.isfinite(dst).all(axis=1)
    src, dst = src[ok], dst[ok]
    if len(src) < 4:
        return None
    # Centre the world points: GPS coordinates far from the origin make the DLT ill-conditioned.
    mean = src.mean(axis=0)
    method = 0 if ransac_px is None else cv2.RANSAC
    with opencv_baseline():      # the same kernels on every CPU (infra.opencv_dispatch)
        H, _ = cv2.findHomography(src - mean, dst, method, ransac_px or 3.0)
    if H is None or not np.isfinite(H).all() or abs(H[2, 2]) < 1e-12:
        return None
    T = np.array([[1.0, 0.0, -mean[0]], [0.0, 1.0, -mean[1]], [0.0, 0.0, 1.0]])
    H = H @ T
    w = np.column_stack([src, np.ones(len(src))]) @ H[2]
    return H * (np.sign(np.median(w)) or 1.0) / np.linalg.norm(H)
