"""The camera vehicle's own signals: its true odometry and its traffic-free plan.

A vehicle knows where it means to drive. At every frame ``e`` the carrier of a moving camera
makes a plan for the next ``n`` frames **without knowledge of the other agents**: it follows its
route's centreline (the path it drives: in these tasks it never leaves its route's lanes) with a
free-road speed profile that starts at its speed at ``e`` and approaches its desired speed (its
lane's limit times its own speed factor) as the free-road term of the IDM does,
``dv/dt = a (1 - (v / v_des)^4)``. The plan ignores traffic, queues and signals: it is never the
realised, reactive motion (an ego braking for a cut-in would reveal the cut-in), whose poses stay
in the truth. A plan is given in the vehicle's body frame at ``e`` (forward m, left m, heading
change rad), so that it says nothing about where the vehicle is in the world.

Pure functions of arrays, vectorised over frames.
"""

from __future__ import annotations

import numpy as np

#: Spacing (m) of the resampled route the plans are read from.
PATH_STEP_M = 0.5
#: How far (m) a route is continued straight on past its last known point.
STRAIGHT_ON_M = 2000.0
#: The IDM's free-road exponent.
IDM_DELTA = 4.0


def true_odometry(x: np.ndarray, y: np.ndarray, heading: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Speed (F,) m/s and yaw rate (F,) rad/s of a track of positions (F,) m and headings (F,) rad
    sampled every ``dt`` s (central differences, one-sided at the ends)."""
    if len(x) < 2:
        return np.zeros(len(x)), np.zeros(len(x))
    speed = np.hypot(np.gradient(x, dt), np.gradient(y, dt))
    return speed, np.gradient(np.unwrap(heading), dt)


def route(x: np.ndarray, y: np.ndarray, ahead: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """The carrier's route: its driven track (F,) m followed by ``ahead`` (P, 2) m (the points of
    its route past the track's end that lie ahead of it), then straight on for
    :data:`STRAIGHT_ON_M`; returns the cumulative arc length (F,) m of the track's frames and the
    route resampled every :data:`PATH_STEP_M` as (G, 2) m."""
    pts = np.stack([x, y], axis=-1).astype(np.float64)
    step = np.hypot(*np.diff(pts, axis=0).T) if len(pts) > 1 else np.zeros(0)
    s_track = np.concatenate([[0.0], np.cumsum(step)])
    last = pts[-1]
    moved = np.flatnonzero(step > 1e-3)
    direction = pts[moved[-1] + 1] - pts[moved[-1]] if moved.size else np.array([1.0, 0.0])
    direction = direction / np.linalg.norm(direction)
    extra = np.zeros((0, 2))
    if ahead is not None and len(ahead):
        a = np.asarray(ahead, np.float64).reshape(-1, 2)
        front = np.flatnonzero((a - last) @ direction > 0.5)
        if front.size:
            extra = a[front[0]:]
    tail = extra[-1] if len(extra) else last
    if len(extra) >= 2 and np.linalg.norm(extra[-1] - extra[-2]) > 1e-6:
        direction = (extra[-1] - extra[-2]) / np.linalg.norm(extra[-1] - extra[-2])
    full = np.concatenate([pts, extra, (tail + STRAIGHT_ON_M * direction)[None]])
    seg = np.hypot(*np.diff(full, axis=0).T)
    s_full = np.concatenate([[0.0], np.cumsum(seg)])
    keep = np.concatenate([[True], seg > 1e-6])
    s_full, full = s_full[keep], full[keep]
    grid = np.arange(0.0, s_full[-1], PATH_STEP_M)
    path = np.stack([np.interp(grid, s_full, full[:, 0]), np.interp(grid, s_full, full[:, 1])], axis=-1)
    return s_track, path


def free_road_distance(v0: np.ndarray, v_des: np.ndarray, n: int, dt: float, accel: float) -> np.ndarray:
    """Distance (E, n) m covered after 1..n steps of ``dt`` s from speeds ``v0`` (E,) m/s under the
    IDM's free-road acceleration ``accel * (1 - (v / v_des)^4)`` (trapezoidal steps; a desired
    speed that is not finite and > 0 holds the speed)."""
    v = np.asarray(v0, np.float64).copy()
    vd = np.asarray(v_des, np.float64)
    hold = ~(np.isfinite(vd) & (vd > 0))
    vd = np.where(hold, 1.0, vd)
    out = np.empty((len(v), n))
    d = np.zeros(len(v))
    for k in range(n):   # n steps, vectorised over the E plans
        a = np.where(hold, 0.0, accel * (1.0 - (v / vd) ** IDM_DELTA))
        nxt = np.maximum(v + a * dt, 0.0)
        d = d + 0.5 * (v + nxt) * dt
        v = nxt
        out[:, k] = d
    return out


def plans(x: np.ndarray, y: np.ndarray, heading: np.ndarray, speed: np.ndarray, desired: np.ndarray | None,
          ahead: np.ndarray | None, n: int, dt: float, accel: float) -> np.ndarray:
    """The plan (F, n, 3) the carrier makes on each of its F frames, for the next ``n`` frames.

    Args:
        x, y, heading: (F,) its true footprint centre (m) and heading (rad) on consecutive frames.
        speed: (F,) its true speed, m/s.
        desired: (F,) its desired speed, m/s (NaN or None: it holds its speed).
        ahead: (P, 2) m, its route past the last frame (None: straight on).
        n: frames planned; dt: seconds per frame; accel: the plan's acceleration scale, m/s^2.

    Returns:
        (F, n, 3) float64: forward (m), left (m) and heading change (rad) of the planned pose
        ``k + 1`` frames later, in the body frame of the true pose at the planning frame.
    """
    s_track, path = route(x, y, ahead)
    des = np.full(len(x), np.nan) if desired is None else np.asarray(desired, np.float64)
    dist = free_road_distance(speed, des, n, dt, accel)                       # (F, n)
    s = np.minimum(s_track[:, None] + dist, PATH_STEP_M * (len(path) - 1))
    pos = s / PATH_STEP_M
    i0 = np.clip(np.floor(pos).astype(np.int64), 0, len(path) - 2)
    w = (pos - i0)[..., None]
    xy = path[i0] * (1 - w) + path[i0 + 1] * w                                # (F, n, 2)
    d = path[1:] - path[:-1]
    seg_heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    h = seg_heading[i0]
    rel = xy - np.stack([x, y], axis=-1)[:, None, :]
    c, sn = np.cos(heading)[:, None], np.sin(heading)[:, None]
    fwd = c * rel[..., 0] + sn * rel[..., 1]
    left = -sn * rel[..., 0] + c * rel[..., 1]
    dyaw = np.angle(np.exp(1j * (h - heading[:, None])))
    return np.stack([fwd, left, dyaw], axis=-1)
