"""``RigPose``: this project's own per-window model: the camera rig learned from the training
cameras, the pose fitted per window to the context, and the true-camera reference's machinery
on top of that estimated camera.

The gap between the geometric baselines and the true-camera reference is almost all camera
(CalibratedPinhole with the true camera scored 1.92 on static-v1, with its own camera 12.10,
the reference 1.14). So the camera is estimated with everything the task allows:

1. ``fit`` reads the **rig** off the training windows' true cameras (their projection matrices
   are part of the training truth, as the target's boxes are): the intrinsics, the mount height,
   the pitch and the roll, as medians (a static task's poles share them; only the place and the
   heading change). It learns what the reference is told: the GPS error, split into a white part
   and a bias that lasts the window (the training sensor tracks against their truth, at lags of
   one fix and more), the fix interval, the process noise and the motion model of the future per
   agent type (the reference's own selection on the training split), and how far beyond a box's
   foot point each type's footprint centre lies along the ray (a box's bottom edge is its nearest
   corner).
2. ``predict`` fits the three parameters that remain per window, the camera's ground position and
   heading ``(x, y, yaw)``, on the ground, in metres: each seen box's foot point is cast onto the
   ground through the rig and moved along its ray by its type's reach, and aligned to the agents'
   smoothed GPS tracks by a 2D rigid transform that knows each agent's GPS error is mostly one
   bias over the window (:func:`bias_aware_align`): the heading comes from the agents' own
   motion (which the bias does not touch) as much as from where they stand relative to each
   other (which it does), each weighted by its variance; the position from the agents' means.
   Huber weights (GPS outliers) are iterated. Calibration-history agents (``-calib``) join as
   agents of their own.
3. The target is then treated as the reference treats it, through the estimated camera: RTS
   smoothing of its sensor track, its type's motion model, a typical-size 3D box
   (:func:`oostraj_bench.evaluation.reference.predict_with_cameras`).

On a fixed-camera task (every training camera within ``fixed_pose_m`` and ``fixed_pose_deg``
of their median) that one pose is every window's camera: the per-window fit is not needed where
the camera never moves, which is the paper's regime, made explicit.

On a moving-camera task (training cameras that move within a window) the rig is the camera's
mount on the ego, read off the training cameras against the ego's own signals, each window's path
is the ego's, and the target is smoothed, moved and drawn as above through the per-frame cameras
(:mod:`baselines.rig_pose_ego`). Without the ego's signals in the inputs, ``fit`` refuses in one line.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from oostraj_bench.data.samples import Inputs, WindowSet, take_windows
from oostraj_bench.evaluation.reference import (ANY_TYPE, CANDIDATES, Motion, choose_motion, motions, predict_with_cameras, process_noise,
                                             smooth_by_type)
from oostraj_bench.evaluation.protocol import Prediction
from oostraj_bench.geometry.camera import box_feet, intrinsics_matrix
from oostraj_bench.geometry.noise import GpsNoiseConfig
from oostraj_bench.infra.errors import ConfigError, ModelError

from oostraj_bench.baselines.constant import fallback_boxes
from oostraj_bench.baselines.ego_geometry import type_boxes
from oostraj_bench.baselines.ego_pinhole import check_ego_inputs
from oostraj_bench.baselines.kalman import fix_interval
from oostraj_bench.baselines.pose_gls import (MISSING_VAR, LagCovariance, PointGroup, gls_pose, gls_pose_shared, lag_covariance,
                                             rotate, shared_chi2, shared_lag_covariance)
from oostraj_bench.baselines.rig_geometry import bias_aware_align, decompose_cameras, ground_feet, projections
from oostraj_bench.baselines.rig_pose_ego import fit_moving, moving_boxes, moving_from_state, moving_state


#: How :class:`RigPose` fits a window's pose (see its ``pose_solver``).
POSE_SOLVERS = ("gls", "align", "gls-shared")


def _modes(sums: dict[str, float], k: int) -> list[tuple[Motion, float]]:
    """The ``k`` candidates of lowest mean training SUM (keys ``position``, ``velocity``,
    ``damped:TAU`` of :class:`~oostraj_bench.evaluation.reference.MotionChoice`), best first (ties in
    the candidates' order), with probabilities ``exp(-(SUM - best) / best)``, normalised."""
    order = {(m.model if m.tau_s is None else f"{m.model}:{m.tau_s:g}"): i for i, m in enumerate(CANDIDATES)}
    keys = sorted(sums, key=lambda key: (sums[key], order.get(key, len(order))))[:k]
    best = max(sums[keys[0]], 1e-12)
    w = np.exp(-(np.array([sums[key] for key in keys]) - best) / best)
    w = w / w.sum()
    out = []
    for key, p in zip(keys, w):
        model, _, tau = key.partition(":")
        out.append((Motion(model, float(tau) if tau else None), float(p)))
    return out


class RigPose:
    """The rig from the training cameras, the pose per window, the reference's machinery on top.

    Args:
        frame_step: context frames used in the pose fit, every ``frame_step``-th.
        max_range_m: foot points cast further than this are left out of the fit.
        huber_m: the robust loss's scale on the ground residuals (GPS outliers), m.
        align_iterations: alignments (the first unweighted, then with Huber weights).
        white_scales: candidates for how much more the agents' own motion varies than the white
            GPS noise says (the bias drifts within a window, and a fix's error is spread over
            the frames it is interpolated to); the one with the lowest training SUM is kept.
        modes: K futures per window (1: one). Mode 0 is the type's chosen motion model; the
            others the next best of the reference's candidates (constant position, constant
            velocity, damped velocities) by mean training SUM, with probabilities falling with
            that SUM (``exp(-(SUM_k - SUM_0) / SUM_0)``, normalised), so the most probable mode,
            the one the single-mode metrics score, is the chosen one.
        fixed_pose_m, fixed_pose_deg: where every training camera stands within this distance and
            heading of their median (a fixed-camera task: one pole for every scene, one world
            frame), that median pose is every window's camera, the per-window fit unused; on a
            task with a camera per scene the training poses spread far wider and each window's
            pose is fitted. What the paper's networks do implicitly on Vi-Fi, done explicitly.
        use_fixed_pose: false: fit every window's pose even where the training cameras are one.
        pose_solver: ``gls`` (default): the alignment's pose refined by generalised least squares
            with the GPS error's covariance over time, learned from the training split
            (:mod:`baselines.pose_gls`: the bias drifts over a window, most of all over a 30 s
            calibration history, and its drift is not the agent's motion); ``align``: the
            alignment alone; ``gls-shared``: ``gls`` with the part of the GPS error that every
            agent of a scene shares (an error field: its covariance by lag learned between
            different agents of a training window, through its true camera) in one joint
            system (:func:`baselines.pose_gls.gls_pose_shared`): its drift over a window, the
            same in every agent, is then not read as their motion, which is what sets the heading.
        gls_iterations: Gauss-Newton steps of the ``gls`` refinement.
        calib_stride: frames between a calibration history's samples (the task's
            ``windows.calib_stride``; 5, the default of every task here), for their lags.
    """

    #: ``fit`` reads the training windows' true cameras (the rig): the harness gives them, the
    #: board marks the rows (:data:`oostraj_bench.evaluation.fitting.READS_TRAINING_CAMERAS`).
    reads_training_cameras = True

    def __init__(self, frame_step: int = 5, max_range_m: float = 80.0, huber_m: float = 3.0,
                 align_iterations: int = 6, white_scales: tuple[float, ...] = (1.0, 2.0, 4.0),
                 modes: int = 6, fixed_pose_m: float = 0.5, fixed_pose_deg: float = 1.0,
                 use_fixed_pose: bool = True, pose_solver: str = "gls", gls_iterations: int = 3,
                 calib_stride: int = 5) -> None:
        for name, v, lo in (("frame_step", frame_step, 1), ("align_iterations", align_iterations, 1),
                            ("modes", modes, 1), ("gls_iterations", gls_iterations, 1), ("calib_stride", calib_stride, 1)):
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ConfigError(f"{name}: expected an integer >= {lo}, got {v!r}")
        for name, v in (("max_range_m", max_range_m), ("huber_m", huber_m), ("fixed_pose_m", fixed_pose_m),
                        ("fixed_pose_deg", fixed_pose_deg)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ConfigError(f"{name}: expected a number > 0, got {v!r}")
        if (not isinstance(white_scales, (list, tuple)) or not white_scales
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0
                           for v in white_scales)):
            raise ConfigError(f"white_scales: expected a non-empty list of numbers > 0, got {white_scales!r}")
        if modes > len(CANDIDATES):
            raise ConfigError(f"modes: expected at most {len(CANDIDATES)} (the motion candidates), got {modes!r}")
        self.modes = modes
        if pose_solver not in POSE_SOLVERS:
            raise ConfigError(f"pose_solver: expected one of {POSE_SOLVERS}, got {pose_solver!r}")
        self.pose_solver, self.gls_iterations, self.calib_stride = pose_solver, gls_iterations, calib_stride
        #: The GPS error's covariance by frame lag (learned; None: no ``gls`` refinement).
        self.gps_cov: LagCovariance | None = None
        #: ``gls-shared``: (each agent's own part, the part every agent of a window shares), by lag.
        self.gps_shared: tuple[LagCovariance, LagCovariance] | None = None
        #: Per agent type, the per-axis variance (m^2) of a foot point cast onto the ground.
        self.foot_var: dict[str, float] = {}
        self.mode_table: dict[str, list[tuple[Motion, float]]] = {}
        self.white_scales = tuple(float(v) for v in white_scales)
        self.white_scale = 1.0
        self.white_scale_sums: dict[str, float] = {}
        self.frame_step, self.max_range_m = frame_step, float(max_range_m)
        self.huber_m, self.align_iterations = float(huber_m), align_iterations
        self.K: np.ndarray | None = None
        self.height_m = self.pitch = self.roll = 0.0
        self.rig_spread: dict[str, float] = {}
        #: The training rigs differ from scene to scene (a v3 task): the reach is learned through
        #: each training window's own true camera, not the median rig.
        self.rig_varies = False
        self.gps: GpsNoiseConfig | None = None
        self.var_white = self.var_bias = 1.0
        self.q: dict[str, float] = {}
        self.motion: dict = {}
        self.reach: dict[str, float] = {}
        if not isinstance(use_fixed_pose, bool):
            raise ConfigError(f"use_fixed_pose: expected true or false, got {use_fixed_pose!r}")
        self.fixed_pose_m, self.fixed_pose_deg = float(fixed_pose_m), float(fixed_pose_deg)
        self.use_fixed_pose = use_fixed_pose
        #: The one camera pose ``(x, y, yaw)`` of a fixed-camera task (None: a pose per window).
        self.fixed_pose: tuple[float, float, float] | None = None
        #: The mount and timing of a moving-camera task (:class:`baselines.rig_pose_ego.MovingRig`;
        #: None on a static camera).
        self.moving = None
        #: Per agent type (and ``ANY_TYPE``), the training split's mean target box (4,) px: the
        #: prediction of a window whose context gives no pose (the same alone and in any batch).
        self.fallback_box: dict[str, np.ndarray] = {}

    # --- fit ---------------------------------------------------------------------------------

    def fit(self, train: WindowSet, val: WindowSet | None = None) -> None:
        """Learn the rig from the training cameras, the noise, motion and reach from the training tracks."""
        P = train.truth.camera_P
        if P is None:
            raise ValueError("RigPose: the training split has no cameras to learn the rig from")
        P = np.asarray(P, np.float64)
        moving = not np.allclose(P[:, :1], P, rtol=1e-5, atol=1e-3)
        T = train.inputs.target_sensor.shape[1]
        self.fallback_box = fallback_boxes(train, "RigPose")
        cams = decompose_cameras(P[:, :T].reshape(-1, 3, 4) if moving else P[:, 0])
        med = {k: float(np.median(v)) for k, v in cams.items()}
        self.K = np.array([[med["fx"], 0.0, med["cx"]], [0.0, med["fy"], med["cy"]], [0.0, 0.0, 1.0]])
        self.height_m, self.pitch, self.roll = med["z"], med["pitch"], med["roll"]
        self.rig_spread = {k: float(np.percentile(np.abs(cams[k] - med[k]), 90))
                           for k in ("fx", "fy", "cx", "cy", "z", "pitch", "roll")}
        self.rig_varies = (self.rig_spread["fx"] > 0.5 or self.rig_spread["z"] > 0.01
                           or self.rig_spread["pitch"] > 1e-3 or self.rig_spread["roll"] > 1e-3)
        self.fixed_pose = None if moving else self._fixed_pose(cams)
        dt = train.inputs.dt
        every = fix_interval(train.inputs.target_sensor_nearest.astype(np.float64))
        self.var_white, self.var_bias = self._learn_noise(train, every)
        self.gps = GpsNoiseConfig(rate_hz=1.0 / (every * dt), sigma_white_m=math.sqrt(self.var_white),
                                  sigma_bias_m=math.sqrt(self.var_bias))
        self.q = process_noise(train, dt)
        if moving:
            self._fit_moving(train)
            return
        self.moving = None
        choice = choose_motion(train, self.gps, self.q)
        self.motion = motions(choice)
        self.mode_table = {kind: _modes(c.sums, self.modes) for kind, c in choice.items()}
        self.reach, self.foot_var = self._learn_reach(train, cams)
        table = lag_covariance(train.inputs.target_sensor - train.truth.world_obs)
        self.gps_cov = LagCovariance.fit(table, every)
        self.gps_shared = self._learn_shared(train, cams, table, every) if self.pose_solver == "gls-shared" else None
        self.white_scale, self.white_scale_sums = self._learn_white_scale(train)

    def _fit_moving(self, train: WindowSet) -> None:
        """The moving-camera fit (:func:`baselines.rig_pose_ego.fit_moving`): the mount, the plan's
        timing, each type's motion and the modes, by training SUM through the estimated cameras."""
        self.moving = fit_moving(train, self.K, self.gps, self.q, self.fallback_box)
        sums = self.moving.sums[self.moving.timing]
        self.mode_table = {kind: _modes(v, self.modes) for kind, v in sums.items()}
        self.motion = {kind: v[0][0] for kind, v in self.mode_table.items()}
        self.reach, self.white_scale, self.white_scale_sums = {}, 1.0, {}

    def _fixed_pose(self, cams: dict[str, np.ndarray]) -> tuple[float, float, float] | None:
        """The training cameras' median pose where every one stands within ``fixed_pose_m`` and
        ``fixed_pose_deg`` of it (one camera for the task), else None."""
        x, y = (float(np.median(cams[k])) for k in ("x", "y"))
        yaw = float(np.arctan2(np.median(np.sin(cams["yaw"])), np.median(np.cos(cams["yaw"]))))
        dist = np.hypot(cams["x"] - x, cams["y"] - y)
        turn = np.degrees(np.abs((cams["yaw"] - yaw + np.pi) % (2 * np.pi) - np.pi))
        if self.use_fixed_pose and dist.max() <= self.fixed_pose_m and turn.max() <= self.fixed_pose_deg:
            return (x, y, yaw)
        return None

    def _learn_white_scale(self, train: WindowSet) -> tuple[float, dict[str, float]]:
        """The candidate of ``white_scales`` with the lowest mean training SUM, and every
        candidate's (ties to the smaller)."""
        from oostraj_bench.evaluation.metrics import mse_d, mse_p
        from oostraj_bench.evaluation.scoring import scored_future

        t = train.truth
        sums = {}
        for v in self.white_scales:
            self.white_scale = v
            p = self.predict(train.inputs)
            sums[f"{v:g}"] = float(np.mean(mse_d(p.denoised_box, t.box_obs)
                                           + mse_p(p.denoised_box, scored_future(p), t.box_obs, t.box_future)))
        best = min(self.white_scales, key=lambda v: (sums[f"{v:g}"], v))
        return best, sums

    @staticmethod
    def _learn_noise(train: WindowSet, every: int) -> tuple[float, float]:
        """(white, bias) variances m^2 per axis of the training targets' GPS error: the bias is what
        the errors one fix apart still share (their covariance, outliers aside), the white part the
        rest of the robust total."""
        res = (train.inputs.target_sensor - train.truth.world_obs).astype(np.float64)        # (B, T, 2)
        ok = np.isfinite(res).all(-1)
        flat = res[ok]
        if flat.size == 0:
            raise ValueError("RigPose: the training split has no world truth to learn the GPS noise from")
        total = float(np.mean((1.4826 * np.median(np.abs(flat - np.median(flat, axis=0)), axis=0)) ** 2))
        a, b = res[:, :-every], res[:, every:]
        keep = ok[:, :-every] & ok[:, every:]
        keep &= (np.abs(a) < 3 * math.sqrt(total)).all(-1) & (np.abs(b) < 3 * math.sqrt(total)).all(-1)  # outliers aside
        bias = float(np.clip(np.mean((a * b)[keep]), 0.0, total)) if keep.any() else 0.0       # covariance one fix apart
        return max(total - bias, 1e-4), bias

    def _learn_shared(self, train: WindowSet, cams: dict[str, np.ndarray], total: np.ndarray,
                      every: int) -> tuple[LagCovariance, LagCovariance]:
        """(own, shared) covariances by frame lag of the GPS error: the shared part between two
        different context agents of a training window (their boxes cast onto the ground through
        the window's true camera, moved by their type's reach: the agents' positions, to the
        foot point's few decimetres), the own part what remains of the targets' total ``total``
        (T,) m^2 (:func:`baselines.pose_gls.lag_covariance`), at least a tenth of it."""
        inputs = train.inputs
        box = inputs.context_box.astype(np.float64)
        mask = np.asarray(inputs.context_mask, bool)
        kinds, idx = np.unique(np.where(mask, inputs.context_type, "pedestrian").astype(str), return_inverse=True)
        reach = np.array([self.reach.get(t, 0.0) for t in kinds])[idx.reshape(mask.shape)]
        K = intrinsics_matrix(cams["fx"], cams["fy"], cams["cx"], cams["cy"])
        local = self._cast(box, np.broadcast_to(reach[..., None], box.shape[:-1]), K,
                           (cams["z"], cams["pitch"], cams["roll"]))
        world = rotate(cams["yaw"], local) + np.stack([cams["x"], cams["y"]], -1)[:, None, None]
        ok = mask[:, :, None] & (box[..., 2] > 0) & (box[..., 3] > 0) & np.isfinite(world).all(-1)
        shared = np.maximum(shared_lag_covariance(inputs.context_sensor.astype(np.float64) - world, ok), 0.0)
        shared = np.minimum(shared, 0.9 * total)
        return LagCovariance.fit(total - shared, every), LagCovariance.fit(shared, every)

    def _learn_reach(self, train: WindowSet, cams: dict[str, np.ndarray]) -> tuple[dict[str, float], dict[str, float]]:
        """Per agent type, how far beyond the box's foot point (cast onto the ground through the
        true camera) the footprint centre lies along the ray, m: a box's bottom edge is its
        nearest corner, not its centre. Median over the training targets' true boxes and tracks.
        And per type the per-axis variance (m^2, robust) of the foot point so moved about the
        true footprint centre (the ``gls`` refinement's independent part)."""
        feet = box_feet(train.truth.box_obs.astype(np.float64))[:, ::self.frame_step]          # (B, T', 2)
        true = train.truth.world_obs.astype(np.float64)[:, ::self.frame_step]
        if self.rig_varies:
            K = intrinsics_matrix(cams["fx"], cams["fy"], cams["cx"], cams["cy"])
            local = ground_feet(feet, K, cams["z"], cams["pitch"], cams["roll"], 1e9)
        else:
            local = ground_feet(feet, self.K, self.height_m, self.pitch, self.roll, 1e9)
        ray = rotate(cams["yaw"], local)
        foot = ray + np.stack([cams["x"], cams["y"]], -1)[:, None]
        along = ((true - foot) * ray).sum(-1) / np.maximum(np.linalg.norm(ray, axis=-1), 1e-9)
        out, var = {}, {}
        unit = ray / np.maximum(np.linalg.norm(ray, axis=-1, keepdims=True), 1e-9)
        for kind in sorted(set(train.inputs.target_type.tolist())):
            sel = train.inputs.target_type == kind
            a = along[sel]
            a = a[np.isfinite(a) & (np.abs(a) < 10)]
            out[kind] = float(np.median(a)) if a.size else 0.0
            miss = (foot[sel] + out[kind] * unit[sel] - true[sel]).reshape(-1, 2)
            miss = miss[np.isfinite(miss).all(-1)]
            sd = 1.4826 * float(np.median(np.abs(miss))) if miss.size else 1.0
            var[kind] = max(sd, 0.05) ** 2
        return out, var

    # --- predict -----------------------------------------------------------------------------

    def _smooth(self, sensor: np.ndarray, types: np.ndarray, dt: float) -> np.ndarray:
        """RTS-smoothed tracks (M, T, 2) of sensor tracks (M, T, 2) of ``types`` (M,)."""
        every = max(1, int(round(1.0 / (self.gps.rate_hz * dt))))
        fallback = float(np.mean(list(self.q.values()))) if self.q else 1.0
        return smooth_by_type(sensor, types, dt, every, self.var_white + self.var_bias, self.q, fallback)[0]

    def window_rig(self, inputs: Inputs) -> tuple:
        """Each window's rig ``(height_m, pitch, roll)`` (m, rad, rad): here the learned rig's
        scalars for every window; a subclass may give one per window, each (B,)."""
        return self.height_m, self.pitch, self.roll

    def _pairs(self, inputs: Inputs, rig: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The fit's points: feet on the ground in the camera's frame (B, P, 2) m (moved by their
        type's reach), the agents' smoothed GPS (B, P, 2) m, weights (B, P) and agent indices (P,):
        the context slots' every ``frame_step``-th frame, then the calibration history's agents."""
        B, N, T, _ = inputs.context_sensor.shape
        k = self.frame_step
        mask = np.asarray(inputs.context_mask, bool)
        types = np.where(mask, inputs.context_type, "pedestrian").reshape(-1)
        xy = self._smooth(np.nan_to_num(inputs.context_sensor.astype(np.float64)).reshape(B * N, T, 2), types,
                          inputs.dt).reshape(B, N, T, 2)[:, :, ::k]
        box = inputs.context_box.astype(np.float64)[:, :, ::k]
        Tk = box.shape[2]
        w = (mask[:, :, None] & (box[..., 2] > 0) & (box[..., 3] > 0)).astype(np.float64)
        reach = np.broadcast_to(np.array([self.reach.get(t, 0.0) for t in types]).reshape(B, N, 1), (B, N, Tk))
        feet, world, weight = box_feet(box).reshape(B, -1, 2), xy.reshape(B, -1, 2), w.reshape(B, -1)
        reach, agent = reach.reshape(B, -1), np.repeat(np.arange(N), Tk)
        if inputs.calib_sensor is not None:
            M, Tc = inputs.calib_mask.shape[1:]
            feet = np.concatenate([feet, box_feet(inputs.calib_box.astype(np.float64)).reshape(B, -1, 2)], axis=1)
            world = np.concatenate([world, inputs.calib_sensor.astype(np.float64).reshape(B, -1, 2)], axis=1)
            weight = np.concatenate([weight, np.asarray(inputs.calib_mask, np.float64).reshape(B, -1)], axis=1)
            reach = np.concatenate([reach, np.full((B, M * Tc), self.reach.get("pedestrian", 0.0))], axis=1)
            agent = np.concatenate([agent, N + np.repeat(np.arange(M), Tc)])
        local = ground_feet(feet, self.intrinsics(inputs), *rig, self.max_range_m)
        norm = np.maximum(np.linalg.norm(np.nan_to_num(local), axis=-1, keepdims=True), 1e-9)
        return local + reach[..., None] * np.nan_to_num(local) / norm, world, weight, agent

    def intrinsics(self, inputs: Inputs) -> np.ndarray:
        """The intrinsics of each window's camera: the given ones (B, 3, 3) where the task gives
        them (``inputs.camera_K``), else the learned rig's (3, 3)."""
        if inputs.camera_K is None:
            return self.K
        return np.asarray(inputs.camera_K, np.float64)

    def window_cameras(self, inputs: Inputs) -> tuple[np.ndarray, tuple]:
        """Each window's camera on a static task: its pose (B, 3) ``(x, y, yaw)`` (:meth:`fit_poses`)
        and rig (:meth:`window_rig`); a subclass may choose among rigs by how the pose fits."""
        rig = self.window_rig(inputs)
        return self.fit_poses(inputs, rig), rig

    def gls_covariances(self) -> tuple[LagCovariance, LagCovariance]:
        """(each agent's own, the shared) GPS error covariance by lag of the pose fit's model:
        the learned split with ``gls-shared``, else the whole error each agent's own."""
        if self.gps_shared is not None:
            return self.gps_shared
        return self.gps_cov, LagCovariance((0.0,), -700.0, 0.0)

    def pose_misfit(self, inputs: Inputs, pose: np.ndarray, rig: tuple) -> np.ndarray:
        """(B,) how badly each window's context fits the camera of pose ``pose`` (B, 3) on rig
        ``rig``: the chi-square of the GPS residuals (:func:`baselines.pose_gls.shared_chi2`,
        each agent's own error and the shared one; with no shared covariance learned, all of it
        each agent's own) plus 2 for every context point that this rig casts nowhere (beyond
        ``max_range_m`` or above the horizon) and another rig might, so that rigs are compared
        on the same points."""
        groups = self._gls_groups(inputs, rig)
        chi2 = shared_chi2(groups, pose, *self.gls_covariances())
        lost = sum(g.lost.reshape(len(pose), -1).sum(1) for g in groups if g.lost is not None)
        return chi2 + 2.0 * lost

    def fit_poses(self, inputs: Inputs, rig: tuple | None = None) -> np.ndarray:
        """(B, 3) ``(x, y, yaw)`` of each window's camera, m, m, rad (NaN where the context gives no
        fit), on the rig ``rig`` (default :meth:`window_rig`)."""
        rig = self.window_rig(inputs) if rig is None else rig
        local, world, w0, agent = self._pairs(inputs, rig)
        every = max(1, int(round(1.0 / (self.gps.rate_hz * inputs.dt))))
        per_fix = max(every / self.frame_step, 1.0)
        white = self.var_white * self.white_scale
        pose = bias_aware_align(local, world, w0, agent, white, self.var_bias, per_fix)
        A = int(agent.max()) + 1
        onehot = (agent[None, :] == np.arange(A)[:, None]).astype(np.float64)               # (A, P)
        for _ in range(self.align_iterations - 1):
            e = np.nan_to_num(rotate(pose[:, 2], local) + pose[:, None, :2] - world)         # (B, P, 2)
            # an agent's bias is not an outlier: the residual is taken about its agent's mean
            wa = np.maximum(w0 @ onehot.T, 1e-12)                                             # (B, A)
            mean = np.einsum("ap,bpk->bak", onehot, w0[..., None] * e, optimize=True) / wa[..., None]
            dev = np.linalg.norm(e - mean[:, agent], axis=-1)
            w = w0 * np.minimum(1.0, self.huber_m / np.maximum(dev, 1e-9))
            nxt = bias_aware_align(local, world, w, agent, white, self.var_bias, per_fix)
            pose = np.where(np.isfinite(nxt).all(1, keepdims=True), nxt, pose)
        if self.pose_solver == "gls" and self.gps_cov is not None:
            pose = gls_pose(self._gls_groups(inputs, rig), pose, self.gps_cov, self.gls_iterations)
        elif self.pose_solver == "gls-shared" and self.gps_shared is not None:
            pose = gls_pose_shared(self._gls_groups(inputs, rig), pose, *self.gps_shared, self.gls_iterations)
        return pose

    def _cast(self, box: np.ndarray, reach: np.ndarray, K: np.ndarray, rig: tuple) -> np.ndarray:
        """Foot points of boxes (B, ..., 4) px on the ground in the camera's frame (B, ..., 2) m,
        moved ``reach`` (B, ...) m further along their rays (NaN above the horizon or out of
        range), through intrinsics ``K`` (3, 3) or (B, 3, 3) and the rig ``rig``."""
        local = ground_feet(box_feet(box), K, *rig, self.max_range_m)
        norm = np.maximum(np.linalg.norm(np.nan_to_num(local), axis=-1, keepdims=True), 1e-9)
        return local + reach[..., None] * local / norm

    def _gls_groups(self, inputs: Inputs, rig: tuple) -> list[PointGroup]:
        """The ``gls`` refinement's points: the context agents on every ``frame_step``-th frame and
        the calibration history's agents on their samples (frames before the window's: negative),
        the GPS as measured (the learned covariance is the raw GPS error's)."""
        k = self.frame_step
        mask = np.asarray(inputs.context_mask, bool)
        types = np.where(mask, inputs.context_type, "pedestrian")
        box = inputs.context_box.astype(np.float64)[:, :, ::k]
        world = inputs.context_sensor.astype(np.float64)[:, :, ::k]
        kinds, idx = np.unique(types.astype(str), return_inverse=True)
        idx = idx.reshape(types.shape)
        reach = np.array([self.reach.get(t, 0.0) for t in kinds])[idx][..., None]
        var = np.array([self.foot_var.get(t, self.foot_var.get("pedestrian", 0.25)) for t in kinds])[idx][..., None]
        K = self.intrinsics(inputs)
        local = self._cast(box, np.broadcast_to(reach, box.shape[:-1]), K, rig)
        ok = (mask[:, :, None] & (box[..., 2] > 0) & (box[..., 3] > 0) & np.isfinite(local).all(-1)
              & np.isfinite(world).all(-1))
        seen = mask[:, :, None] & (box[..., 2] > 0) & (box[..., 3] > 0) & np.isfinite(world).all(-1)
        groups = [PointGroup(np.nan_to_num(local), np.nan_to_num(world), np.where(ok, var, MISSING_VAR),
                             np.arange(0, inputs.context_sensor.shape[2], k), seen & ~ok)]
        if inputs.calib_sensor is not None:
            cbox = inputs.calib_box.astype(np.float64)
            cworld = inputs.calib_sensor.astype(np.float64)
            clocal = self._cast(cbox, np.full(cbox.shape[:-1], self.reach.get("pedestrian", 0.0)), K, rig)
            cok = np.asarray(inputs.calib_mask, bool) & np.isfinite(clocal).all(-1) & np.isfinite(cworld).all(-1)
            cvar = self.foot_var.get("pedestrian", 0.25)
            cseen = np.asarray(inputs.calib_mask, bool) & np.isfinite(cworld).all(-1)
            groups.append(PointGroup(np.nan_to_num(clocal), np.nan_to_num(cworld), np.where(cok, cvar, MISSING_VAR),
                                     (np.arange(cbox.shape[2]) - cbox.shape[2]) * self.calib_stride, cseen & ~cok))
        return groups

    # --- checkpoints: what fit learned, as JSON -------------------------------------------------

    def save(self, directory: str | Path) -> None:
        """Write what :meth:`fit` learned into ``directory/model.json`` (a few kB)."""
        if self.K is None or self.gps is None:
            raise ModelError("RigPose: save() before fit()")
        state = {"K": self.K.tolist(), "height_m": self.height_m, "pitch": self.pitch, "roll": self.roll,
                 "rig_spread": self.rig_spread, "var_white": self.var_white, "var_bias": self.var_bias,
                 "rate_hz": self.gps.rate_hz, "q": self.q, "reach": self.reach, "white_scale": self.white_scale,
                 "white_scale_sums": self.white_scale_sums, "fixed_pose": self.fixed_pose,
                 "moving": None if self.moving is None else moving_state(self.moving),
                 "gps_cov": None if self.gps_cov is None else dataclasses.asdict(self.gps_cov),
                 "gps_shared": None if self.gps_shared is None else [dataclasses.asdict(c) for c in self.gps_shared],
                 "foot_var": self.foot_var,
                 "fallback_box": {k: v.tolist() for k, v in self.fallback_box.items()},
                 "motion": {k: m.as_dict() for k, m in self.motion.items()},
                 "mode_table": {k: [[m.as_dict(), p] for m, p in v] for k, v in self.mode_table.items()}}
        (Path(directory) / "model.json").write_text(json.dumps(state, indent=1, sort_keys=True) + "\n", encoding="utf-8")

    def load(self, directory: str | Path) -> None:
        """Read a checkpoint written by :meth:`save`; a missing or malformed file is one :class:`ModelError` line."""
        path = Path(directory) / "model.json"
        try:
            st = json.loads(path.read_text(encoding="utf-8"))
            self.K = np.array(st["K"], np.float64).reshape(3, 3)
            self.height_m, self.pitch, self.roll = float(st["height_m"]), float(st["pitch"]), float(st["roll"])
            self.rig_spread = {str(k): float(v) for k, v in st["rig_spread"].items()}
            self.var_white, self.var_bias = float(st["var_white"]), float(st["var_bias"])
            self.gps = GpsNoiseConfig(rate_hz=float(st["rate_hz"]), sigma_white_m=math.sqrt(self.var_white),
                                      sigma_bias_m=math.sqrt(self.var_bias))
            self.q = {str(k): float(v) for k, v in st["q"].items()}
            self.reach = {str(k): float(v) for k, v in st["reach"].items()}
            self.white_scale = float(st["white_scale"])
            self.white_scale_sums = {str(k): float(v) for k, v in st["white_scale_sums"].items()}
            fixed = st.get("fixed_pose")   # absent from checkpoints written before it existed
            self.fixed_pose = None if fixed is None else tuple(float(v) for v in fixed)
            moving = st.get("moving")   # absent from checkpoints written before it existed
            cov = st.get("gps_cov")      # likewise: such a checkpoint predicts without the gls step
            self.gps_cov = None if cov is None else LagCovariance(tuple(float(v) for v in cov["table"]),
                                                                  float(cov["log_scale"]), float(cov["slope"]))
            shared = st.get("gps_shared")   # absent from checkpoints written before it existed
            self.gps_shared = None if shared is None else tuple(
                LagCovariance(tuple(float(v) for v in c["table"]), float(c["log_scale"]), float(c["slope"])) for c in shared)
            if self.pose_solver == "gls-shared" and self.gps_shared is None:
                raise ValueError("pose_solver 'gls-shared' in the config, but no shared GPS covariance in the checkpoint")
            self.foot_var = {str(k): float(v) for k, v in st.get("foot_var", {}).items()}
            # absent from checkpoints written before it existed: such a one refuses a window without a pose
            self.fallback_box = {str(k): np.array(v, np.float64).reshape(4)
                                 for k, v in st.get("fallback_box", {}).items()}
            self.moving = None if moving is None else moving_from_state(moving, self.K)
            self.motion = {str(k): Motion(v["model"], v["tau_s"]) for k, v in st["motion"].items()}
            self.mode_table = {str(k): [(Motion(m["model"], m["tau_s"]), float(p)) for m, p in v]
                               for k, v in st["mode_table"].items()}
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            raise ModelError(f"{path}: not a RigPose checkpoint ({type(exc).__name__}: {exc})") from None

    def predict(self, inputs: Inputs) -> Prediction:
        if self.K is None or self.gps is None:
            raise ModelError("RigPose: predict() before fit()")
        if self.moving is not None:
            return self._predict_moving(inputs)
        if self.fixed_pose is not None:   # one camera for the task: its training pose
            rig = self.window_rig(inputs)
            pose = np.tile(np.asarray(self.fixed_pose, np.float64), (len(inputs.target_sensor), 1))
        else:
            pose, rig = self.window_cameras(inputs)
        missing = ~np.isfinite(pose).all(1)
        pose[missing] = 0.0   # no context fit: any camera here; its boxes are replaced below
        pred = self._predict_static(inputs, pose, rig)
        return self._fallback(pred, inputs, missing) if missing.any() else pred

    def _fallback(self, pred: Prediction, inputs: Inputs, missing: np.ndarray) -> Prediction:
        """``pred`` with the windows ``missing`` (B,) bool (no context fit) given the training mean
        box of their type on every frame and mode: what each window gets depends on it alone."""
        if not self.fallback_box:
            raise ModelError("RigPose: this checkpoint has no fallback box for a window without a context fit "
                             "(written before it existed): fit the model again")
        box = type_boxes(inputs.target_type[missing], self.fallback_box).reshape(-1, 1, 4)
        den, fut = pred.denoised_box.copy(), pred.future_box.copy()
        den[missing] = box
        fut[missing] = box[:, None] if fut.ndim == 4 else box
        return dataclasses.replace(pred, denoised_box=den, future_box=fut)

    def _predict_static(self, inputs: Inputs, pose: np.ndarray, rig: tuple) -> Prediction:
        """The boxes through the cameras of the poses ``pose`` (B, 3) ``(x, y, yaw)`` (m, m, rad)
        on the rig ``rig`` (:meth:`window_rig`)."""
        P = projections(pose, self.intrinsics(inputs), *rig)
        L = inputs.target_sensor.shape[1] + inputs.horizon
        P = np.broadcast_to(P[:, None], (len(P), L, 3, 4))
        pred = predict_with_cameras(inputs, P, self.gps, self.q, self.motion)
        if self.modes == 1 or not self.mode_table:
            return pred
        types = inputs.target_type
        table = {kind: self.mode_table.get(kind, self.mode_table.get(ANY_TYPE)) for kind in sorted(set(types.tolist()))}
        k = min(len(v) for v in table.values())
        futures, probs = [], np.zeros((len(types), k))
        for j in range(k):
            motion = {kind: v[j][0] for kind, v in table.items()}
            futures.append(pred.future_box if j == 0 else
                           predict_with_cameras(inputs, P, self.gps, self.q, motion).future_box)
            for kind, v in table.items():
                probs[types == kind, j] = v[j][1]
        return Prediction(denoised_box=pred.denoised_box, future_box=np.stack(futures, axis=1),
                          future_prob=probs / probs.sum(1, keepdims=True), denoised_world=pred.denoised_world)

    def _moving_boxes(self, inputs: Inputs, R: np.ndarray, t: np.ndarray, motions: list) -> tuple:
        """:func:`baselines.rig_pose_ego.moving_boxes` through the learned intrinsics, or, where the
        task gives each window's (``inputs.camera_K``), through each window's own: windows of one
        camera at a time."""
        if inputs.camera_K is None:
            return moving_boxes(inputs, R, t, self.K, self.gps, self.q, motions, self.moving.smoother,
                                self.fallback_box or None)
        keys, group = np.unique(np.asarray(inputs.camera_K, np.float64).reshape(len(R), 9), axis=0, return_inverse=True)
        den = smooth = None
        futures: list[np.ndarray] = []
        for g, key in enumerate(keys):
            idx = np.flatnonzero(group.reshape(-1) == g)
            d, f, sm = moving_boxes(take_windows(inputs, idx), R[idx], t[idx], key.reshape(3, 3), self.gps, self.q,
                                    motions, self.moving.smoother, self.fallback_box or None)
            if den is None:
                den, smooth = np.empty((len(R),) + d.shape[1:]), np.empty((len(R),) + sm.shape[1:])
                futures = [np.empty((len(R),) + x.shape[1:]) for x in f]
            den[idx], smooth[idx] = d, sm
            for out, x in zip(futures, f):
                out[idx] = x
        return den, futures, smooth

    def _predict_moving(self, inputs: Inputs) -> Prediction:
        """A moving camera's prediction: the per-frame cameras of each window's path, the target's
        boxes for each of the modes' motions (:func:`baselines.rig_pose_ego.moving_boxes`)."""
        check_ego_inputs(inputs, "RigPose")
        R, t = self.moving.cameras(inputs)
        types = inputs.target_type
        table = {kind: self.mode_table.get(kind, self.mode_table.get(ANY_TYPE)) for kind in sorted(set(types.tolist()))}
        k = min(len(v) for v in table.values()) if self.modes > 1 else 1
        motions = [{kind: v[j][0] for kind, v in table.items()} for j in range(k)]
        den, futures, smooth = self._moving_boxes(inputs, R, t, motions)
        if k == 1:
            return Prediction(denoised_box=den, future_box=futures[0], denoised_world=smooth)
        probs = np.zeros((len(types), k))
        for kind, v in table.items():
            probs[types == kind] = [p for _, p in v[:k]]
        return Prediction(denoised_box=den, future_box=np.stack(futures, axis=1),
                          future_prob=probs / probs.sum(1, keepdims=True), denoised_world=smooth)
