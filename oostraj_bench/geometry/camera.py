"""The pinhole camera: intrinsics, pose, projection of points and of 3D agent boxes.

Conventions (DESIGN.md): world is right-handed, metres, x east, y north, z up, ground z = 0.
The camera follows OpenCV: x right, y down, z forward, pixel origin top-left. A pose is the
world-to-camera rotation ``R`` (3, 3) and translation ``t`` (3,), so that a world point ``X``
has camera coordinates ``R @ X + t`` and pixel ``K @ (R @ X + t)`` after perspective division.
All functions here are pure and vectorised over leading dimensions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Camera-space depth (m) below which a point counts as behind the camera.
NEAR_PLANE_M = 0.1


@dataclass(frozen=True)
class Camera:
    """A calibrated camera: intrinsics ``K`` (3, 3), pose ``R`` (3, 3), ``t`` (3,), image size.

    ``width`` and ``height`` are the image size in pixels.
    """

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int
    height: int

    @property
    def P(self) -> np.ndarray:
        """The (3, 4) projection matrix ``K [R | t]``."""
        return self.K @ np.hstack([self.R, self.t.reshape(3, 1)])

    @property
    def center(self) -> np.ndarray:
        """The camera centre in world coordinates (3,), metres: ``-R^T t``."""
        return -self.R.T @ self.t


def intrinsics(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """The (3, 3) intrinsic matrix from focal lengths and principal point, all in pixels."""
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=np.float64)


def look_rotation(yaw, pitch, roll=0.0) -> np.ndarray:
    """World-to-camera rotation (..., 3, 3) for cameras whose optical axes have the given angles.

    Args:
        yaw: heading of the optical axis in the ground plane, radians, 0 along +x, CCW.
        pitch: downward tilt of the optical axis, radians (positive looks down).
        roll: rotation about the optical axis, radians (positive turns the image clockwise as
            seen by the camera, i.e. the right axis tilts down).
        Scalars or arrays that broadcast to a common shape (...).

    Returns:
        ``R`` whose rows are the camera's x (right), y (down) and z (forward) axes in world
        coordinates.
    """
    yaw, pitch, roll = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (yaw, pitch, roll)))
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    forward = np.stack([cp * cy, cp * sy, -sp], axis=-1)
    right = np.stack([sy, -cy, np.zeros_like(yaw)], axis=-1)
    down = np.cross(forward, right)
    cr, sr = np.cos(roll)[..., None], np.sin(roll)[..., None]
    right_r = cr * right + sr * down
    down_r = -sr * right + cr * down
    return np.stack([right_r, down_r, forward], axis=-2)


def camera_from_pose(
    K: np.ndarray,
    position: np.ndarray,
    yaw: float,
    pitch: float,
    roll: float,
    width: int,
    height: int,
) -> Camera:
    """A :class:`Camera` at world ``position`` (3,) metres looking along (yaw, pitch, roll)."""
    R = look_rotation(yaw, pitch, roll)
    t = -R @ np.asarray(position, dtype=np.float64)
    return Camera(K=np.asarray(K, dtype=np.float64), R=R, t=t, width=int(width), height=int(height))


def intrinsics_matrix(fx: np.ndarray, fy: np.ndarray, cx: np.ndarray, cy: np.ndarray) -> np.ndarray:
    """Pinhole intrinsics (..., 3, 3) float64 (no skew) from focal lengths and principal points
    (..., each) px; scalars give one (3, 3)."""
    fx, fy, cx, cy = np.broadcast_arrays(*(np.asarray(v, np.float64) for v in (fx, fy, cx, cy)))
    K = np.zeros(fx.shape + (3, 3))
    K[..., 0, 0], K[..., 1, 1], K[..., 0, 2], K[..., 1, 2], K[..., 2, 2] = fx, fy, cx, cy, 1.0
    return K


def to_camera(points: np.ndarray, R: np.ndarray, t: np.ndarray, fixed_order: bool = False) -> np.ndarray:
    """World points (..., 3) to camera coordinates (..., 3), metres.

    ``R`` (3, 3) and ``t`` (3,) for one camera, or per row: ``R`` (M, 3, 3) and ``t`` (M, 3) for
    points (M, 3) or (M, P, 3).

    ``fixed_order``: each coordinate as ``((r0 * x + r1 * y) + r2 * z) + t`` in separate IEEE
    operations, the same bits on every machine (a BLAS or einsum kernel may fuse or reorder them
    by CPU); the generators' exact float grid projects so.
    """
    if fixed_order:
        return _to_camera_fixed(np.asarray(points, dtype=np.float64), np.asarray(R, dtype=np.float64),
                                np.asarray(t, dtype=np.float64))
    if R.ndim == 2:
        return points @ R.T + t
    if points.ndim == 2:
        return np.einsum("mij,mj->mi", R, points) + t
    return np.einsum("mij,mpj->mpi", R, points) + t[:, None, :]


def _to_camera_fixed(points: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """:func:`to_camera` in a fixed order of elementwise operations (no BLAS, no einsum)."""
    if R.ndim == 3 and points.ndim == 3:   # (M, 3, 3) per row, points (M, P, 3)
        R, t = R[:, None], t[:, None, :]
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    rows = [((R[..., k, 0] * x + R[..., k, 1] * y) + R[..., k, 2] * z) + t[..., k] for k in range(3)]
    return np.stack(rows, axis=-1)


def project_points(
    points: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Project world points (..., 3) metres to pixels (..., 2); also return depth (...,) metres.

    Points with depth <= :data:`NEAR_PLANE_M` get NaN pixels.
    """
    cam = to_camera(np.asarray(points, dtype=np.float64), R, t)
    z = cam[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * cam[..., 0] / z + K[0, 1] * cam[..., 1] / z + K[0, 2]
        v = K[1, 1] * cam[..., 1] / z + K[1, 2]
    uv = np.stack([u, v], axis=-1)
    uv[z <= NEAR_PLANE_M] = np.nan
    return uv, z


def box_corners(
    x: np.ndarray,
    y: np.ndarray,
    heading: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    height: np.ndarray,
) -> np.ndarray:
    """The 8 corners (..., 8, 3) metres of agents' 3D boxes standing on the ground.

    All inputs broadcast to a common shape (...): footprint centre ``x, y`` (m), ``heading``
    (rad), and the box's ``length`` (along heading), ``width`` and ``height`` (m).
    """
    x, y, heading, length, width, height = np.broadcast_arrays(
        *(np.asarray(a, dtype=np.float64) for a in (x, y, heading, length, width, height))
    )
    sl = np.array([0.5, 0.5, -0.5, -0.5, 0.5, 0.5, -0.5, -0.5])
    sw = np.array([0.5, -0.5, -0.5, 0.5, 0.5, -0.5, -0.5, 0.5])
    sh = np.array([0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0])
    c, s = np.cos(heading)[..., None], np.sin(heading)[..., None]
    dl = length[..., None] * sl
    dw = width[..., None] * sw
    cx = x[..., None] + c * dl - s * dw
    cy = y[..., None] + s * dl + c * dw
    cz = height[..., None] * sh
    return np.stack([cx, cy, cz], axis=-1)


def project_boxes(
    corners: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray, fixed_order: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Bounding rectangles ``[x_min, y_min, w, h]`` (..., 4) px of projected 3D boxes (..., 8, 3).

    One camera (``R`` (3, 3), ``t`` (3,)) or one per box (``R`` (M, 3, 3), ``t`` (M, 3) for
    corners (M, 8, 3)). Boxes are not clipped to the image. A box with any corner at depth <= the near plane is NaN.
    Also returns the depth (...,) metres of each box's footprint centre (mean of bottom corners),
    used to order agents front to back. ``fixed_order``: :func:`to_camera`'s (the bits the same on
    every machine for the same inputs).
    """
    cam = to_camera(np.asarray(corners, dtype=np.float64), R, t, fixed_order=fixed_order)
    z = cam[..., 2]
    behind = np.any(z <= NEAR_PLANE_M, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / z
        xn, yn = cam[..., 0] * inv, cam[..., 1] * inv
        u = K[0, 0] * xn + K[0, 1] * yn + K[0, 2]
        v = K[1, 1] * yn + K[1, 2]
        x0, x1 = u.min(axis=-1), u.max(axis=-1)
        y0, y1 = v.min(axis=-1), v.max(axis=-1)
    box = np.stack([x0, y0, x1 - x0, y1 - y0], axis=-1)
    box[behind] = np.nan
    depth = z[..., :4].mean(axis=-1)
    return box, depth


def box_centers(box: np.ndarray) -> np.ndarray:
    """Centres (..., 2) px of boxes ``[x_min, y_min, w, h]`` (..., 4)."""
    return box[..., :2] + 0.5 * box[..., 2:4]


def box_feet(box: np.ndarray) -> np.ndarray:
    """Bottom-centre ("foot") points (..., 2) px of boxes (..., 4): where an agent meets the ground."""
    return np.stack([box[..., 0] + 0.5 * box[..., 2], box[..., 1] + box[..., 3]], axis=-1)
