"""The true-camera reference: shown on boards beside the submissions, never one of them.

It is given the **true camera** of each window (and nothing else of the truth) and smooths the
target's sensor track with a constant-velocity Kalman filter and Rauch-Tung-Striebel smoother,
tuned to the task's true GPS noise (measurement variance ``sigma_white^2 + sigma_bias^2`` per
axis, one fix per ``1 / rate_hz`` s) and to the process noise measured on the training split's
true tracks. The smoothed track is projected through the true camera as a 3D box of the agent
type's typical size, heading along the velocity. The future follows a :class:`Motion` model
chosen per agent type on the training split (:func:`choose_motion`): constant position,
constant velocity, or a velocity that decays with a time constant, whichever gives the
reference's lowest training SUM. It is a reference, not a bound: a submission may beat it
(better box sizes, better motion models). Vectorised over windows: every window shares dt and
noise, so the gains are computed once.

Where receivers near each other share part of their GPS error (``[noise.gps] shared_sigma_m``,
the v3 tasks), the family also holds a **differential** member (:func:`context_offset`): through
the true camera each context agent's box says where it stands, its GPS less that is its error,
and the median over the context agents of their median errors over the observation estimates
the part the target shares with them; the target's track is corrected by it before smoothing.
Whether a type uses it is chosen on val like the rest.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from oostraj_bench.evaluation import metrics as M
from oostraj_bench.geometry.camera import box_corners
from oostraj_bench.evaluation.protocol import Prediction
from oostraj_bench.geometry.noise import GpsNoiseConfig
from oostraj_bench.data.samples import Inputs, Truth, WindowSet

#: The reference's name in records and on boards.
REFERENCE_NAME = "True-camera reference (true camera + tuned smoother; a reference, not a bound)"
#: Its ``model`` in records: the dotted path of :func:`reference_predict`.
REFERENCE_MODEL = "oostraj_bench.evaluation.reference:reference_predict"

#: Typical 3D box (length, width, height) m by agent type.
TYPICAL_SIZE = {"pedestrian": (0.3, 0.5, 1.75), "vehicle": (4.5, 1.8, 1.5), "cyclist": (1.8, 0.6, 1.7)}

#: How much nearer the camera a box's foot (bottom centre) lies than its footprint centre, m, by
#: type: ``(L + W) / pi``, the mean over headings of its nearest edge's lead along the line of sight.
_FOOT_REACH = {kind: (size[0] + size[1]) / np.pi for kind, size in TYPICAL_SIZE.items()}

#: Time constants (s) of the damped-velocity candidates.
DAMPING_TAUS_S = (0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0, 24.0, 32.0)

#: The key of :func:`choose_motion`'s result used for an agent type unseen in training.
ANY_TYPE = "*"


@dataclass(frozen=True)
class Motion:
    """A model of the future: the last position moved along the last velocity by ``factor(t)``.

    Attributes:
        model: ``position`` (factor 0), ``velocity`` (factor t) or ``damped`` (the velocity
            decays as ``exp(-t / tau_s)``, so the factor is ``tau_s * (1 - exp(-t / tau_s))``).
        tau_s: the damping time constant, seconds (``damped`` only, else None).
    """

    model: str
    tau_s: float | None = None

    def __post_init__(self) -> None:
        if self.model not in ("position", "velocity", "damped"):
            raise ValueError(f"motion model: expected position, velocity or damped, got {self.model!r}")
        if (self.model == "damped") != (self.tau_s is not None) or (self.tau_s is not None and not self.tau_s > 0):
            raise ValueError(f"motion {self.model!r}: tau_s must be > 0 for damped and None otherwise, "
                             f"got {self.tau_s!r}")

    def factor(self, t: np.ndarray) -> np.ndarray:
        """(...) seconds by which the last velocity (m/s) moves the last position at times ``t`` (...) s."""
        t = np.asarray(t, np.float64)
        if self.model == "position":
            return np.zeros_like(t)
        if self.model == "velocity":
            return t
        return self.tau_s * -np.expm1(-t / self.tau_s)

    def as_dict(self) -> dict[str, Any]:
        return {"model": self.model, "tau_s": self.tau_s}


#: Every candidate, simplest first (a tie goes to the simpler model).
CANDIDATES = (Motion("position"), Motion("velocity")) + tuple(Motion("damped", t) for t in DAMPING_TAUS_S)

#: The motion of :func:`reference_predict` where no motion is chosen.
CONSTANT_VELOCITY = Motion("velocity")


@dataclass(frozen=True)
class MotionChoice:
    """The motion model chosen for one agent type, and what it scored on the training split.

    Attributes:
        motion: the chosen model.
        train_sum: the reference's mean training SUM with it (the paper's MSE-D + MSE-P).
        n_windows: training windows of the type.
        sums: mean training SUM of every candidate, keyed ``position``, ``velocity``,
            ``damped:TAU`` (the record keeps them, so the choice can be checked).
    """

    motion: Motion
    train_sum: float
    n_windows: int
    sums: dict[str, float]

    def as_dict(self) -> dict[str, Any]:
        return {**self.motion.as_dict(), "train_sum": self.train_sum, "n_windows": self.n_windows,
                "candidates": dict(self.sums)}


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
    size = np.array([TYPICAL_SIZE.get(t, TYPICAL_SIZE["pedestrian"]) for t in types]).reshape(-1, 3)  # (B, 3)
    heading = np.arctan2(vel[..., 1], vel[..., 0])
    corners = box_corners(xy[..., 0], xy[..., 1], heading, size[:, None, 0], size[:, None, 1], size[:, None, 2])
    B, T = xy.shape[:2]
    # P = K [R | t] maps [X, 1] to homogeneous pixels whose last coordinate is the depth.
    M3 = P[..., :3].astype(np.float64).reshape(-1, 3, 3)
    p4 = P[..., 3].astype(np.float64).reshape(-1, 3)
    cam = np.einsum("mij,mpj->mpi", M3, corners.reshape(-1, 8, 3)) + p4[:, None, :]
    z = cam[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u, v = cam[..., 0] / z, cam[..., 1] / z
    box = np.stack([u.min(-1), v.min(-1), u.max(-1) - u.min(-1), v.max(-1) - v.min(-1)], axis=-1)
    behind = (z <= 0.1).any(axis=-1)
    box[behind] = np.nan
    return box.reshape(B, T, 4)


def _kept_finite(box: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """``box`` (B, T, 4) px with values behind the camera set to 0 and all clipped near the image."""
    W, H = image_size
    box[~np.isfinite(box)] = 0.0
    np.clip(box, [-W, -H, 0, 0], [2 * W, 2 * H, 3 * W, 3 * H], out=box)
    return box


def smooth_tracks(inputs: Inputs, gps: GpsNoiseConfig, q: dict[str, float],
                  offset: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The RTS-smoothed sensor tracks (B, T_obs, 2) m and their last filtered velocity (B, 2) m/s.

    ``gps`` is the task's GPS noise config (its ``sigma_white_m``, ``sigma_bias_m``,
    ``shared_sigma_m``, ``rate_hz``); ``q`` the process noise per agent type (:func:`process_noise`;
    1.0 for a type not in it). ``offset`` (B, 2) m: an estimate of each window's shared GPS error
    (:func:`context_offset`; NaN where there is none), taken off the tracks first; the
    measurement variance then counts, instead of the shared error, the estimate's own (about
    another receiver's bias).
    """
    dt = inputs.dt
    white, bias, shared = float(gps.sigma_white_m) ** 2, float(gps.sigma_bias_m) ** 2, float(gps.shared_sigma_m) ** 2
    every = max(1, int(round(1.0 / (float(gps.rate_hz) * dt))))
    z = inputs.target_sensor.astype(np.float64)
    if offset is None:
        return smooth_by_type(z, inputs.target_type, dt, every, white + bias + shared, q)
    has = np.isfinite(offset).all(axis=-1)
    smooth, vel = np.empty_like(z), np.empty((len(z), 2))
    for sel, shift, r in ((has, offset, white + 2.0 * bias), (~has, None, white + bias + shared)):
        if sel.any():
            zz = z[sel] - (shift[sel][:, None, :] if shift is not None else 0.0)
            smooth[sel], vel[sel] = smooth_by_type(zz, inputs.target_type[sel], dt, every, r, q)
    return smooth, vel


def context_offset(inputs: Inputs, P: np.ndarray) -> np.ndarray:
    """(B, 2) m: the GPS error each window's target shares with its context agents, estimated
    through the window's cameras ``P`` (B, T_obs, 3, 4) (the true ones for the reference): each
    context agent's box foot (bottom centre) meets the ground through its frame's camera, moved
    away from the camera by its type's foot reach (the nearest edge of a box is not its centre);
    its GPS less that point is its error; the median over its observed frames, then the median
    over the window's context agents. NaN where a window has no context agent with a box and a
    fix on a common frame."""
    from oostraj_bench.geometry.camera import box_feet

    B, N, T = inputs.context_sensor.shape[:3]
    Pm = np.asarray(P, np.float64)[:, :T]
    Hm = Pm[..., [0, 1, 3]]                                                   # ground plane z = 0
    ok_h = np.abs(np.linalg.det(Hm)) > 1e-12
    Hinv = np.where(ok_h[..., None, None], np.linalg.inv(np.where(ok_h[..., None, None], Hm, np.eye(3))), np.nan)
    centre = -np.einsum("btij,btj->bti", np.linalg.inv(np.where(ok_h[..., None, None], Pm[..., :3], np.eye(3))),
                        Pm[..., 3])[..., :2]                                  # (B, T, 2) camera centre
    feet = box_feet(inputs.context_box.astype(np.float64))                    # (B, N, T, 2)
    hom = np.concatenate([feet, np.ones(feet.shape[:-1] + (1,))], axis=-1)
    g = np.einsum("btij,bntj->bnti", Hinv, hom)
    with np.errstate(divide="ignore", invalid="ignore"):
        ground = g[..., :2] / g[..., 2:3]
        sight = ground - centre[:, None]
        dist = np.linalg.norm(sight, axis=-1, keepdims=True)
        reach = np.array([_FOOT_REACH.get(k, _FOOT_REACH["pedestrian"]) for k in np.asarray(inputs.context_type).ravel()])
        ground = ground + reach.reshape(B, N, 1, 1) * sight / dist
    err = inputs.context_sensor.astype(np.float64) - ground
    ok = (inputs.context_mask[:, :, None] & np.isfinite(err).all(-1) & (g[..., 2] > 0))[..., None]
    err = np.where(ok, err, np.nan)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        per_agent = np.nanmedian(err, axis=2)                                  # (B, N, 2)
        return np.nanmedian(per_agent, axis=1)                                 # (B, 2)


def smooth_by_type(z: np.ndarray, types: np.ndarray, dt: float, every: int, r: float, q: dict[str, float],
                   default_q: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """:func:`rts_smooth` of tracks ``z`` (B, T, 2) m, each with its type's process noise ``q``
    (``default_q`` for a type not in it): smoothed tracks (B, T, 2) and last velocities (B, 2)."""
    smooth = np.empty_like(z)
    vel = np.empty((len(z), 2))
    for kind in sorted(set(types.tolist())):
        sel = types == kind
        smooth[sel], vel[sel] = rts_smooth(z[sel], dt, every, r, q.get(kind, default_q))
    return smooth, vel


def _future_boxes(inputs: Inputs, smooth: np.ndarray, vel: np.ndarray, factor: np.ndarray,
                  P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Future positions (B, T_pred, 2) m moved by ``factor`` (B, T_pred) s along ``vel`` (B, 2), and
    their boxes (B, T_pred, 4) px through the future cameras ``P`` (B, T_pred, 3, 4), heading
    along the last velocity whatever the motion model."""
    future = smooth[:, -1:, :] + vel[:, None, :] * factor[..., None]
    heading = np.broadcast_to(vel[:, None, :], future.shape)
    return future, _kept_finite(_boxes(future, heading, inputs.target_type, P), inputs.image_size)


def _factors(types: np.ndarray, motion: dict[str, Motion] | None, horizon: int, dt: float) -> np.ndarray:
    """(B, T_pred) motion factors (s) per window from its type's model (``ANY_TYPE`` for others)."""
    t = np.arange(1, horizon + 1) * dt
    out = np.empty((len(types), horizon))
    for kind in sorted(set(types.tolist())):
        m = CONSTANT_VELOCITY if motion is None else motion.get(kind, motion.get(ANY_TYPE, CONSTANT_VELOCITY))
        out[types == kind] = m.factor(t)
    return out


def reference_predict(inputs: Inputs, truth: Truth, gps: GpsNoiseConfig, q: dict[str, float],
                      motion: dict[str, Motion] | None = None, differential: frozenset[str] = frozenset()) -> Prediction:
    """The reference's prediction for windows with known cameras (``truth.camera_P`` not None).

    ``motion`` maps agent types (and :data:`ANY_TYPE`) to their :class:`Motion`
    (:func:`choose_motion`); None: constant velocity for all. ``differential``: the agent types
    whose track is corrected by the context's shared GPS error first (:func:`context_offset`).
    """
    if truth.camera_P is None:
        raise ValueError("the true-camera reference needs the true camera")
    return predict_with_cameras(inputs, truth.camera_P, gps, q, motion, differential)


def differential_offset(inputs: Inputs, P: np.ndarray, differential: frozenset[str] | bool) -> np.ndarray | None:
    """:func:`context_offset` for the windows whose target type is in ``differential`` (every
    window for True), NaN for the others; None where no window uses it."""
    types = inputs.target_type
    use = np.ones(len(types), bool) if differential is True else np.isin(types, sorted(differential or ()))
    if not use.any():
        return None
    off = context_offset(inputs, P)
    off[~use] = np.nan
    return off


def predict_with_cameras(inputs: Inputs, P: np.ndarray, gps: GpsNoiseConfig, q: dict[str, float],
                         motion: dict[str, Motion] | None = None,
                         differential: frozenset[str] = frozenset()) -> Prediction:
    """The reference's smoothing, motion and box rendering through the cameras ``P`` (B, T_obs +
    T_pred, 3, 4) of each window: the true ones for the reference, or a model's estimates (a
    submission may reuse the reference's machinery with cameras of its own). ``differential``:
    as :func:`reference_predict`'s."""
    T = inputs.target_sensor.shape[1]
    smooth, vel = smooth_tracks(inputs, gps, q, differential_offset(inputs, P[:, :T], differential))
    den = _kept_finite(_boxes(smooth, np.gradient(smooth, inputs.dt, axis=1), inputs.target_type, P[:, :T]),
                       inputs.image_size)
    factor = _factors(inputs.target_type, motion, inputs.horizon, inputs.dt)
    _, fut = _future_boxes(inputs, smooth, vel, factor, P[:, T:])
    return Prediction(denoised_box=den, future_box=fut, denoised_world=smooth)


def _candidate_key(m: Motion) -> str:
    return m.model if m.tau_s is None else f"{m.model}:{m.tau_s:g}"


def choose_motion(train: WindowSet, gps: GpsNoiseConfig, q: dict[str, float],
                  candidates: tuple[Motion, ...] = CANDIDATES, differential: bool = False) -> dict[str, MotionChoice]:
    """Per agent type of the training targets, the candidate with the reference's lowest mean
    training SUM (MSE-D + MSE-P against the training truth, through the training windows' true
    cameras); :data:`ANY_TYPE` holds the choice over all training windows, for types unseen in
    training. Ties go to the earlier (simpler) candidate. Only ``train`` is read.
    ``differential``: every track corrected by the context's shared GPS error first.
    """
    if train.truth.camera_P is None:
        raise ValueError("the true-camera reference needs the training windows' true cameras to choose its motion")
    if len(train) == 0:
        raise ValueError("the true-camera reference needs training windows to choose its motion model")
    inputs, truth = train.inputs, train.truth
    T = inputs.target_sensor.shape[1]
    P = truth.camera_P
    smooth, vel = smooth_tracks(inputs, gps, q, differential_offset(inputs, P[:, :T], differential))
    den = _kept_finite(_boxes(smooth, np.gradient(smooth, inputs.dt, axis=1), inputs.target_type, P[:, :T]),
                       inputs.image_size)
    box_obs, box_future = truth.box_obs.astype(np.float64), truth.box_future.astype(np.float64)
    mse_d = M.mse_d(den, box_obs)
    t = np.arange(1, inputs.horizon + 1) * inputs.dt
    sums = np.empty((len(candidates), len(train)))
    for c, m in enumerate(candidates):
        _, fut = _future_boxes(inputs, smooth, vel, np.broadcast_to(m.factor(t), (len(train), len(t))), P[:, T:])
        sums[c] = mse_d + M.mse_p(den, fut, box_obs, box_future)
    types = inputs.target_type
    groups = {kind: types == kind for kind in sorted(set(types.tolist()))}
    groups[ANY_TYPE] = np.ones(len(train), bool)
    out = {}
    for kind, sel in groups.items():
        mean = sums[:, sel].mean(axis=1)
        best = int(np.argmin(mean))  # the first of equal minima: the simpler model
        out[kind] = MotionChoice(candidates[best], float(mean[best]), int(sel.sum()),
                                 {_candidate_key(m): float(v) for m, v in zip(candidates, mean)})
    return out


#: The smoother's process-noise scales the reference tries per agent type, each with every motion
#: candidate (a smoother that trusts the GPS more or less than the training tracks' own motion says).
Q_SCALES = (0.25, 1.0, 4.0)


@dataclass(frozen=True)
class ReferenceChoice:
    """The reference's family member for one agent type: a process-noise scale, a motion and
    whether the track is corrected by the context's shared GPS error (``differential``), chosen
    by the lowest mean SUM on ``split`` (``choice.train_sum`` is that split's SUM)."""

    q_scale: float
    choice: MotionChoice
    split: str
    differential: bool = False

    def as_dict(self) -> dict[str, Any]:
        return {**self.choice.motion.as_dict(), "q_scale": self.q_scale, "differential": self.differential,
                "chosen_on": self.split,
                f"{self.split}_sum": self.choice.train_sum, "n_windows": self.choice.n_windows,
                "candidates": dict(self.choice.sums)}


def choose_reference(train: WindowSet, val: WindowSet | None, gps: GpsNoiseConfig, q: dict[str, float],
                     scales: tuple[float, ...] = Q_SCALES) -> dict[str, ReferenceChoice]:
    """Per agent type (and :data:`ANY_TYPE`), the process-noise scale of ``scales``, the motion
    candidate and, where receivers share part of their GPS error (``gps.shared_sigma_m`` > 0),
    the differential correction or none, with the reference's lowest mean SUM on the val split
    through its true cameras (the training split where there is no val split with cameras); ties
    to the plain track, the first scale and the simpler candidate."""
    on_val = val is not None and len(val) > 0 and val.truth.camera_P is not None
    pick, split = (val, "val") if on_val else (train, "train")
    best: dict[str, ReferenceChoice] = {}
    for differential in (False, True) if float(gps.shared_sigma_m) > 0 else (False,):
        for scale in scales:
            chosen = choose_motion(pick, gps, {kind: v * scale for kind, v in q.items()}, differential=differential)
            for kind, c in chosen.items():
                if kind not in best or c.train_sum < best[kind].choice.train_sum:
                    best[kind] = ReferenceChoice(float(scale), c, split, differential)
    return best


def motions(choice: dict[str, MotionChoice]) -> dict[str, Motion]:
    """The :class:`Motion` per type of a :func:`choose_motion` result, for :func:`reference_predict`."""
    return {kind: c.motion for kind, c in choice.items()}
