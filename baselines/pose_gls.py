"""A camera's ground pose by generalised least squares, with the GPS error's correlation over time.

An agent seen by a static camera gives pairs of (ground point under its box's foot, in the
camera's frame) and (its GPS position, in the world). Their relation is one rigid 2D transform
``world = R(yaw) local + (x, y)`` plus the GPS error, and that error is far from independent: a
bias that drifts over tens of seconds (Gauss-Markov) plus a white part spread over the frames
between fixes. Treating the pairs as independent, or each agent's error as one constant bias,
misreads the drift of the bias as the agent's motion, and the motion is what fixes the heading.

So each agent's points are weighted by the inverse of their error's covariance over time,
``C[|i - j|]`` (learned from the training split's GPS errors at every frame lag, :func:`lag_covariance`)
plus an independent foot-point variance per point. The transform is linearised about the current
heading and solved in closed form (three unknowns per window, a batched solve per agent), a few
Gauss-Newton steps from a starting pose. Vectorised over windows and agents; every agent of a
group shares its time grid (missing points get an infinite variance).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Variance (m^2) given to a missing point: it then weighs nothing.
MISSING_VAR = 1e8


def lag_covariance(err: np.ndarray, clip_sigmas: float = 4.0) -> np.ndarray:
    """(T,) per-axis covariance of GPS errors ``err`` (B, T, 2) m at frame lags 0..T-1 (m^2).

    Errors beyond ``clip_sigmas`` robust standard deviations (outliers) and non-finite ones are
    left out; both axes are pooled.
    """
    e = np.asarray(err, np.float64)
    T = e.shape[1]
    sigma = 1.4826 * np.nanmedian(np.abs(e))
    ok = np.isfinite(e).all(-1) & (np.abs(np.nan_to_num(e)) < clip_sigmas * sigma).all(-1)
    ez = np.where(ok[..., None], e, 0.0)
    out = np.empty(T)
    for lag in range(T):   # T products of (B, T - lag) arrays: vectorised over windows
        n = (ok[:, :T - lag] & ok[:, lag:]).sum()
        out[lag] = (ez[:, :T - lag] * ez[:, lag:]).sum() / max(2 * n, 1)
    return out


@dataclass(frozen=True)
class LagCovariance:
    """The GPS error's covariance by frame lag: measured for lags below ``len(table)``, and beyond
    it an exponential tail ``exp(log_scale + slope * lag)`` fitted to the measured lags from
    ``tail_from`` on (the bias's Gauss-Markov decay)."""

    table: tuple[float, ...]
    log_scale: float
    slope: float

    @staticmethod
    def fit(table: np.ndarray, tail_from: int) -> "LagCovariance":
        """From a measured table (T,) m^2, its tail fitted on lags ``tail_from``..T-1."""
        lags = np.arange(min(max(tail_from, 0), len(table) - 2), len(table))
        slope, log_scale = np.polyfit(lags, np.log(np.maximum(table[lags], 1e-6)), 1)
        return LagCovariance(tuple(float(v) for v in table), float(log_scale), float(min(slope, 0.0)))

    def at(self, lags: np.ndarray) -> np.ndarray:
        """Covariance (m^2) at integer frame ``lags`` (any shape)."""
        lags = np.abs(np.asarray(lags, np.int64))
        table = np.asarray(self.table)
        n = len(table)
        return np.where(lags < n, table[np.minimum(lags, n - 1)], np.exp(self.log_scale + self.slope * lags))


@dataclass
class PointGroup:
    """Pairs of agents that share one time grid: ``local`` (B, A, n, 2) m, ground points in the
    camera's frame; ``world`` (B, A, n, 2) m, the agents' GPS positions; ``var`` (B, A, n) m^2, each
    point's independent variance (:data:`MISSING_VAR` where missing); ``frames`` (n,) the grid's
    frame numbers (for the lags)."""

    local: np.ndarray
    world: np.ndarray
    var: np.ndarray
    frames: np.ndarray
    #: (B, A, n) bool, where a point is present but cast nowhere (None: not counted).
    lost: np.ndarray | None = None


def rotate(yaw: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectors ``v`` (B, ..., 2) turned by ``yaw`` (B,) rad."""
    shape = (len(yaw),) + (1,) * (v.ndim - 2)
    c, s = np.cos(yaw).reshape(shape), np.sin(yaw).reshape(shape)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def _normal_equations(group: PointGroup, yaw: np.ndarray, cov: LagCovariance) -> tuple[np.ndarray, np.ndarray]:
    """The linearised normal equations (B, 3, 3), (B, 3) of ``(x, y, dyaw)`` about headings ``yaw`` (B,)."""
    turned = rotate(yaw, group.local)
    grad = np.stack([-turned[..., 1], turned[..., 0]], axis=-1)                 # d(R local)/dyaw
    res = group.world - turned
    Z = np.concatenate([np.ones(group.local.shape[:-1] + (1,)), grad, res], axis=-1)   # (B, A, n, 5)
    C = cov.at(group.frames[:, None] - group.frames[None, :])
    S = C[None, None] + group.var[..., None] * np.eye(len(group.frames))
    G = np.einsum("bani,banj->bij", Z, np.linalg.solve(S, Z), optimize=True)     # Z' S^-1 Z, summed over agents
    A = np.zeros((len(yaw), 3, 3))
    A[:, 0, 0] = A[:, 1, 1] = G[:, 0, 0]
    A[:, 0, 2] = A[:, 2, 0] = G[:, 0, 1]
    A[:, 1, 2] = A[:, 2, 1] = G[:, 0, 2]
    A[:, 2, 2] = G[:, 1, 1] + G[:, 2, 2]
    b = np.stack([G[:, 0, 3], G[:, 0, 4], G[:, 1, 3] + G[:, 2, 4]], axis=-1)
    return A, b


def gls_pose(groups: list[PointGroup], start: np.ndarray, cov: LagCovariance, iterations: int = 3,
             chunk: int = 128) -> np.ndarray:
    """(B, 3) ``(x, y, yaw)`` with ``world ~ R(yaw) local + (x, y)``, by ``iterations`` Gauss-Newton
    steps of generalised least squares from ``start`` (B, 3). A window whose equations are
    singular (no agent, or one that does not move) keeps its start; so does a non-finite start."""
    pose = np.array(start, np.float64, copy=True)
    B = len(pose)
    for _ in range(iterations):
        A, b = np.zeros((B, 3, 3)), np.zeros((B, 3))
        yaw = np.nan_to_num(pose[:, 2])
        for lo in range(0, B, chunk):   # bounded memory: (chunk, A, n, n) covariances at a time
            sl = slice(lo, lo + chunk)
            for g in groups:
                part = PointGroup(g.local[sl], g.world[sl], g.var[sl], g.frames)
                a_, b_ = _normal_equations(part, yaw[sl], cov)
                A[sl] += a_
                b[sl] += b_
        good = np.isfinite(pose).all(1) & _solvable(A)
        if not good.any():
            break
        sol = np.linalg.solve(A[good], b[good][..., None])[..., 0]
        pose[good] = np.column_stack([sol[:, :2], yaw[good] + sol[:, 2]])
    return pose


def shared_lag_covariance(err: np.ndarray, ok: np.ndarray, clip_sigmas: float = 4.0) -> np.ndarray:
    """(T,) per-axis covariance (m^2) at frame lags 0..T-1 of the GPS errors of two *different*
    agents of one window: the part of the error the receivers share (a scene's error field),
    from errors ``err`` (B, A, T, 2) m valid where ``ok`` (B, A, T). Outliers (beyond
    ``clip_sigmas`` robust standard deviations) are left out, both axes pooled."""
    e = np.asarray(err, np.float64)
    T = e.shape[2]
    good = ok & np.isfinite(e).all(-1)
    sigma = 1.4826 * np.median(np.abs(e[good])) if good.any() else 1.0
    good &= (np.abs(np.nan_to_num(e)) < clip_sigmas * sigma).all(-1)
    ez = np.where(good[..., None], e, 0.0)
    total, count = ez.sum(1), good.sum(1).astype(np.float64)                   # over agents: (B, T, 2), (B, T)
    out = np.empty(T)
    for lag in range(T):   # T products of (B, A, T - lag) arrays: vectorised over windows and agents
        same = (ez[:, :, :T - lag] * ez[:, :, lag:]).sum()
        n_same = (good[:, :, :T - lag] & good[:, :, lag:]).sum()
        pairs = (total[:, :T - lag] * total[:, lag:]).sum()
        n_pairs = (count[:, :T - lag] * count[:, lag:]).sum()
        out[lag] = (pairs - same) / max(2.0 * (n_pairs - n_same), 1.0)
    return out


def nearest_psd(C: np.ndarray) -> np.ndarray:
    """The symmetric positive semi-definite matrix nearest (Frobenius) to a symmetric ``C``
    (G, G): its negative eigenvalues set to zero (``C`` itself where it has none). A covariance
    read off a measured table by lag (and its fitted tail beyond it) need not be a valid
    covariance on a grid: calib-v3's shared GPS table, nearly flat over 100 frames, has
    eigenvalues down to -0.12 m^2 on a window's grid with its calibration history; an error common to 24
    agents scales such a direction by 24^2, and the joint matrix stops being a covariance (a
    negative chi-square, a pose tens of metres off)."""
    w, V = np.linalg.eigh(0.5 * (C + C.T))
    if w.min() >= 0.0:
        return C
    return (V * np.maximum(w, 0.0)) @ V.T


def _shared_normal_equations(groups: list[PointGroup], yaw: np.ndarray, own: LagCovariance,
                             shared: LagCovariance) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_normal_equations` with every agent's GPS error the sum of its own (``own``, by
    lag) and one error shared by every agent of the window (``shared``, by lag on the groups'
    common time axis). The joint covariance ``S = blockdiag(S_a) + U C U'`` (``S_a``: an agent's
    own covariance and its points' variances; ``U``: each point's time on the union grid; ``C``:
    the shared covariance on it) is inverted by the Woodbury identity, so an agent's block and the
    grid are solved, never the whole (sum of points)^2 system. Also (B,) ``r' S^-1 r``, the
    residuals' Mahalanobis square about headings ``yaw`` before the pose is fitted."""
    grid = np.unique(np.concatenate([g.frames for g in groups]))
    C = nearest_psd(shared.at(grid[:, None] - grid[None, :]))                      # (G, G)
    B, G = len(yaw), len(grid)
    zsz = np.zeros((B, 5, 5))
    Y = np.zeros((B, G, 5))          # U' S^-1 Z
    Q = np.zeros((B, G, G))          # U' S^-1 U
    for g in groups:
        turned = rotate(yaw, g.local)
        grad = np.stack([-turned[..., 1], turned[..., 0]], axis=-1)
        Z = np.concatenate([np.ones(g.local.shape[:-1] + (1,)), grad, g.world - turned], axis=-1)   # (B, A, n, 5)
        n = len(g.frames)
        S = nearest_psd(own.at(g.frames[:, None] - g.frames[None, :]))[None, None] + g.var[..., None] * np.eye(n)
        Sinv = np.linalg.inv(S)                                                     # (B, A, n, n)
        W = Sinv @ Z
        zsz += np.einsum("bani,banj->bij", Z, W, optimize=True)
        at = np.searchsorted(grid, g.frames)
        Y[:, at] += W.sum(1)
        Q[:, at[:, None], at[None, :]] += Sinv.sum(1)
    # Z' S^-1 Z - Y' (C^-1 + Q)^-1 Y, with (C^-1 + Q)^-1 = C (I + Q C)^-1 (C need not be invertible)
    X = np.linalg.solve(np.eye(G)[None] + Q @ C[None], Y)
    Gm = zsz - np.einsum("bgi,gh,bhj->bij", Y, C, X, optimize=True)
    A = np.zeros((B, 3, 3))
    A[:, 0, 0] = A[:, 1, 1] = Gm[:, 0, 0]
    A[:, 0, 2] = A[:, 2, 0] = Gm[:, 0, 1]
    A[:, 1, 2] = A[:, 2, 1] = Gm[:, 0, 2]
    A[:, 2, 2] = Gm[:, 1, 1] + Gm[:, 2, 2]
    b = np.stack([Gm[:, 0, 3], Gm[:, 0, 4], Gm[:, 1, 3] + Gm[:, 2, 4]], axis=-1)
    return A, b, Gm[:, 3, 3] + Gm[:, 4, 4]


def _solvable(A: np.ndarray) -> np.ndarray:
    """(B,) bool: where the normal equations ``A`` (B, 3, 3) are not singular (scaled determinant)."""
    scale = np.maximum(np.abs(np.einsum("bii->bi", A)).max(-1), 1e-300)
    return np.abs(np.linalg.det(A / scale[:, None, None])) > 1e-12


def _shared_system(groups: list[PointGroup], yaw: np.ndarray, own: LagCovariance, shared: LagCovariance,
                   chunk: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_shared_normal_equations` of every window, ``chunk`` windows at a time (bounded memory)."""
    B = len(yaw)
    A, b, c = np.zeros((B, 3, 3)), np.zeros((B, 3)), np.zeros(B)
    for lo in range(0, B, chunk):
        sl = slice(lo, lo + chunk)
        A[sl], b[sl], c[sl] = _shared_normal_equations(
            [PointGroup(g.local[sl], g.world[sl], g.var[sl], g.frames) for g in groups], yaw[sl], own, shared)
    return A, b, c


def shared_chi2(groups: list[PointGroup], pose: np.ndarray, own: LagCovariance, shared: LagCovariance,
                chunk: int = 256) -> np.ndarray:
    """(B,) how badly the points fit the poses ``pose`` (B, 3) at their best: the Mahalanobis
    square (chi-square, about twice the number of points where the model holds) of the
    residuals under :func:`gls_pose_shared`'s covariance, the pose's own three unknowns fitted
    out (linearised about its heading). NaN where the pose is."""
    pose = np.asarray(pose, np.float64)
    A, b, c = _shared_system(groups, np.nan_to_num(pose[:, 2]), own, shared, chunk)
    good = _solvable(A)
    fit = np.zeros(len(A))
    fit[good] = np.einsum("bi,bi->b", b[good], np.linalg.solve(A[good], b[good][..., None])[..., 0])
    return np.where(good & np.isfinite(pose).all(1), c - fit, np.nan)


def shared_pose_covariance(groups: list[PointGroup], pose: np.ndarray, own: LagCovariance, shared: LagCovariance,
                           chunk: int = 256) -> np.ndarray:
    """(B, 3, 3) the covariance of ``(x, y, yaw)`` (m^2, m rad, rad^2) that
    :func:`gls_pose_shared`'s model gives the poses ``pose`` (B, 3): the inverse of its normal
    equations about their headings (the Cramer-Rao bound where the covariances are right). NaN
    where the equations are singular or the pose is."""
    pose = np.asarray(pose, np.float64)
    A, _, _ = _shared_system(groups, np.nan_to_num(pose[:, 2]), own, shared, chunk)
    good = _solvable(A) & np.isfinite(pose).all(1)
    out = np.full((len(pose), 3, 3), np.nan)
    out[good] = np.linalg.inv(A[good])
    return out


def gls_pose_shared(groups: list[PointGroup], start: np.ndarray, own: LagCovariance, shared: LagCovariance,
                    iterations: int = 3, chunk: int = 256) -> np.ndarray:
    """:func:`gls_pose` where the agents' GPS errors share a part (a scene's error field): (B, 3)
    ``(x, y, yaw)`` by ``iterations`` Gauss-Newton steps from ``start`` (B, 3), each agent's error
    covariance ``own`` by lag plus ``shared``, common to every agent of a window, by lag on the
    groups' frames (one time axis: a calibration history's frames before the window's are
    negative). The shared part cannot move the pose as a whole (it is the position's own
    ambiguity), but its drift over the window, the same in every agent, no longer reads as their
    motion. A singular window keeps its start, as in :func:`gls_pose`."""
    pose = np.array(start, np.float64, copy=True)
    B = len(pose)
    for _ in range(iterations):
        yaw = np.nan_to_num(pose[:, 2])
        A, b, _ = _shared_system(groups, yaw, own, shared, chunk)
        good = np.isfinite(pose).all(1) & _solvable(A)
        if not good.any():
            break
        sol = np.linalg.solve(A[good], b[good][..., None])[..., 0]
        pose[good] = np.column_stack([sol[:, :2], yaw[good] + sol[:, 2]])
    return pose
