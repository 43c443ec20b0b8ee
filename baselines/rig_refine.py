"""``RigRefine``: a learned refinement of WindowRigPose's per-window camera and target track.

WindowRigPose (``baselines.rig_pose_window``) is geometry with learned constants: each window's
rig off its boxes, its pose fitted to the context's GPS, the target smoothed and moved by the
reference's machinery through that camera, K = 6 futures from the motion candidates. RigRefine
keeps it as its starting point and learns, from the training windows' truth, what the geometry
leaves:

1. ``fit`` fits the geometric model (its config is ``base``), then casts a subsample of the
   training windows (and of the val split) into the **estimated camera's ground frame** (the
   camera at the origin, heading along +x): the target's GPS and smoothed track, the geometric
   futures, and each context agent's GPS beside its box's foot cast to the ground through the
   estimated rig (where the two disagree, the camera or the GPS is off), and the rig and the
   pose fit's GPS misfit.
2. A set network over the context agents and the target (:class:`baselines.refine_net.RefineNet`)
   returns a turn of the camera's heading, offsets of the denoised track and of each future (a
   few knots, interpolated) and the modes' log-probabilities; the boxes are drawn through the
   estimated camera in torch (:func:`baselines.refine_net.render_boxes`), so the paper's losses
   (MSE-D + MSE-P of the primary mode) reach the corrections; the other modes learn by winner
   takes all (the nearest mode's MSE-P) and the probabilities by the cross-entropy of the
   nearest mode. Every head starts at zero: the untrained network is the geometric estimate.
   **Cross-fitting over the scenes** decides how far to trust it (the fallback): the windows of
   the training and val splits are split by scene into halves, a network fitted on each half is
   scored every epoch on the other half with its corrections shrunk by 0, 1/4, 1/2 or 1 and the
   primary mode's logit raised by a bias; the final network is fitted on every window for the
   epochs, with the shrinkage and the bias, of the lowest pooled score (a shrinkage of 0: the
   geometry). A scene's windows share its camera and its errors, so no window of a scored
   scene is in the fit that scores it; the val split's 11 scenes alone (in synth-urban-static-v3
   92% of its windows are in 5 of them) would be too few to stop on.
3. ``predict`` runs the geometry and the network on each window alone; a window without a pose
   fit gets the geometric model's fallback box.

Static cameras only: on a moving camera WindowRigPose is RigPose, and ``fit`` refuses in one
line, as does a checkpoint of a static camera asked for a moving camera's windows.
"""

from __future__ import annotations

import copy
import io
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from oostraj_bench.data.samples import Inputs, WindowSet, take_windows
from oostraj_bench.evaluation.protocol import Prediction
from oostraj_bench.evaluation.reference import ANY_TYPE, TYPICAL_SIZE, _factors, smooth_tracks
from oostraj_bench.infra.atomic import write_bytes_atomic, write_text_atomic
from oostraj_bench.infra.errors import ConfigError, ModelError
from oostraj_bench.infra.progress import progress_bar

from oostraj_bench.baselines.refine_net import RefineNet, hat_basis, render_boxes
from oostraj_bench.baselines.rig_geometry import projections
from oostraj_bench.baselines.rig_pose_window import WindowRigPose
from oostraj_bench.baselines.training import TrainLog, seed_everything, select_device

#: The agent types the network tells apart (any other is the last slot).
TYPES = ("pedestrian", "vehicle", "cyclist")
#: Metres per unit of the network's position features.
POS_SCALE = 30.0
#: The paper's box scale (``evaluation.metrics.PAPER_SCALE``): a squared pixel error / 2048.
PAPER_SCALE = 2048.0
#: The shrinkages of the network's corrections and the primary mode's logit biases the
#: cross-fit chooses among (a shrinkage of 0 is the geometry itself).
SHRINKS = (0.0, 0.25, 0.5, 1.0)
BIASES = (0.0, 0.5, 1.0, 2.0, 4.0, 8.0, 1e3)
#: The default geometric model: the board's best on the static v3 tasks.
BASE = {"pose_solver": "gls-shared", "rig_check": True}


@dataclass
class Features:
    """A batch of windows in the estimated camera's ground frame (m; the camera at the origin,
    heading +x), for B windows of T observed and H future frames, K modes, N context slots.

    Attributes:
        P: (B, 3, 4) the estimated camera in that frame.
        pose: (B, 3) its world pose ``(x, y, yaw)`` m, m, rad (0 where not fitted).
        smooth: (B, T, 2) the geometric denoised track; futures (B, K, H, 2) its futures.
        den_heading: (B, T), fut_heading: (B, H) the boxes' headings, rad.
        size: (B, 3) the target type's typical box (length, width, height), m.
        prob: (B, K) the geometric modes' probabilities.
        ctx: (B, N, Fc), ctx_mask: (B, N), target: (B, Ft), camera: (B, Fk) the network's inputs.
        valid: (B,) whether the window has a pose fit.
    """

    P: np.ndarray
    pose: np.ndarray
    smooth: np.ndarray
    futures: np.ndarray
    den_heading: np.ndarray
    fut_heading: np.ndarray
    size: np.ndarray
    prob: np.ndarray
    ctx: np.ndarray
    ctx_mask: np.ndarray
    target: np.ndarray
    camera: np.ndarray
    valid: np.ndarray

    def take(self, idx: np.ndarray) -> "Features":
        return Features(**{k: v[idx] for k, v in self.__dict__.items()})


def to_local(pose: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """World points ``xy`` (B, ..., 2) m in the ground frame of cameras at ``pose`` (B, 3)."""
    shape = (len(pose),) + (1,) * (xy.ndim - 2)
    c, s = np.cos(pose[:, 2]).reshape(shape), np.sin(pose[:, 2]).reshape(shape)
    dx, dy = xy[..., 0] - pose[:, 0].reshape(shape), xy[..., 1] - pose[:, 1].reshape(shape)
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


def to_world(pose: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """The inverse of :func:`to_local`."""
    shape = (len(pose),) + (1,) * (xy.ndim - 2)
    c, s = np.cos(pose[:, 2]).reshape(shape), np.sin(pose[:, 2]).reshape(shape)
    return np.stack([c * xy[..., 0] - s * xy[..., 1] + pose[:, 0].reshape(shape),
                     s * xy[..., 0] + c * xy[..., 1] + pose[:, 1].reshape(shape)], axis=-1)


def _onehot(types: np.ndarray) -> np.ndarray:
    """(..., len(TYPES) + 1) one-hot of agent types (the last slot: any other, "" included)."""
    t = np.asarray(types).astype(str)
    out = np.zeros(t.shape + (len(TYPES) + 1,), np.float32)
    for i, kind in enumerate(TYPES):
        out[..., i] = t == kind
    out[..., -1] = ~np.isin(t, TYPES)
    return out


def _pos(v: np.ndarray) -> np.ndarray:
    return np.clip(np.nan_to_num(v / POS_SCALE), -10.0, 10.0).astype(np.float32)


def compose(yaw, den_off, fut_off, smooth, futures, den_heading, fut_heading, den_basis, fut_basis):
    """The refined track (B, T, 2), futures (B, K, H, 2) and headings (B, T), (B, H) (torch): the
    geometric ones plus the knots' offsets (``den_off`` (B, Kd, 2), ``fut_off`` (B, K, Kf, 2))
    interpolated by the bases (T, Kd), (H, Kf), all turned by ``yaw`` (B,) about the camera."""
    den = smooth + torch.einsum("tk,bkc->btc", den_basis, den_off)
    fut = futures + torch.einsum("tk,bmkc->bmtc", fut_basis, fut_off)
    c, s = torch.cos(yaw), torch.sin(yaw)

    def turn(p, cc, ss):
        return torch.stack([cc * p[..., 0] - ss * p[..., 1], ss * p[..., 0] + cc * p[..., 1]], dim=-1)

    den = turn(den, c[:, None], s[:, None])
    fut = turn(fut, c[:, None, None], s[:, None, None])
    return den, fut, den_heading + yaw[:, None], fut_heading + yaw[:, None]


class RigRefine:
    """WindowRigPose refined by a set network trained through the projection (module docstring).

    Args:
        base: the geometric model's config (WindowRigPose's keywords; default the board's
            ``pose_solver = "gls-shared"``, ``rig_check = true``); its ``modes`` is the K futures.
        max_train_windows: the windows the network learns from, a seeded subsample of the
            training and val splits in proportion where they hold more (the geometric fit reads
            every training window).
        ctx_step, target_step: every how many frames a context agent's and the target's track
            enter the network.
        den_knots, fut_knots: knots of the denoised and of each future's offsets.
        width: the network's hidden width.
        epochs: the most epochs (the cross-fit chooses how many the final network trains);
            batch_size, lr, weight_decay, grad_clip: Adam, its learning rate falling on a cosine.
        wta_weight, ce_weight: the weights of the other modes' winner-takes-all MSE-P and of the
            mode probabilities' cross-entropy in the loss.
        robust_sum: where > 0, a window's loss counts as ``c log(1 + loss / c)`` for this ``c``
            (the heavy tail of SUM tempered); 0: the paper's losses as they are.
        frame: ``camera``: the network reads the window in the estimated camera's ground frame and
            may turn the camera; ``motion``: it reads the target's track and the context in the
            target's motion frame (origin at its last denoised point, x along its motion), without
            the rig, and offsets the track and futures along and across the motion only.
        offsets: false: the camera's turn alone (an ablation); denoise: false: the geometric
            denoised track kept, only the futures refined (an ablation).
        device: ``auto`` (CUDA when present), ``cpu`` or ``cuda``.
        seed: the network's initial weights, the batch order and the cross-fit's halves (the
            geometry is deterministic).
        progress: show the training's progress bar.
    """

    #: The geometric model's fit reads the training cameras (its rig prior); the board marks it.
    reads_training_cameras = True

    def __init__(self, base: dict | None = None, max_train_windows: int = 20000, ctx_step: int = 10,
                 target_step: int = 5, den_knots: int = 6, fut_knots: int = 6, width: int = 192, epochs: int = 8,
                 batch_size: int = 256, lr: float = 1e-3, weight_decay: float = 1e-5, grad_clip: float = 1.0,
                 wta_weight: float = 0.5, ce_weight: float = 0.05, robust_sum: float = 0.0, frame: str = "camera",
                 offsets: bool = True, denoise: bool = True, device: str = "auto", seed: int = 0,
                 progress: bool = True) -> None:
        if base is not None and not isinstance(base, dict):
            raise ConfigError(f"base: expected a table of WindowRigPose's keywords, got {base!r}")
        ints = {"max_train_windows": (max_train_windows, 16), "ctx_step": (ctx_step, 1), "target_step": (target_step, 1), "den_knots": (den_knots, 1),
                "fut_knots": (fut_knots, 1), "width": (width, 8), "epochs": (epochs, 1),
                "batch_size": (batch_size, 1)}
        for name, (v, lo) in ints.items():
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ConfigError(f"{name}: expected an integer >= {lo}, got {v!r}")
        for name, v in (("lr", lr), ("grad_clip", grad_clip)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ConfigError(f"{name}: expected a number > 0, got {v!r}")
        for name, v in (("weight_decay", weight_decay), ("wta_weight", wta_weight), ("ce_weight", ce_weight),
                        ("robust_sum", robust_sum)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"{name}: expected a number >= 0, got {v!r}")
        if device not in ("auto", "cpu", "cuda"):
            raise ConfigError(f"device: expected 'auto', 'cpu' or 'cuda', got {device!r}")
        self.base_config = dict(BASE if base is None else base)
        for key in ("seed",):
            self.base_config.pop(key, None)
        try:
            self.base = WindowRigPose(**self.base_config)
        except TypeError as exc:
            raise ConfigError(f"base: {exc}") from None
        self.max_train = max_train_windows
        self.ctx_step, self.target_step = ctx_step, target_step
        self.den_knots, self.fut_knots, self.width = den_knots, fut_knots, width
        self.epochs, self.batch_size, self.lr, self.weight_decay = epochs, batch_size, float(lr), float(weight_decay)
        self.grad_clip = float(grad_clip)
        self.wta_weight, self.ce_weight = float(wta_weight), float(ce_weight)
        for name, v in (("offsets", offsets), ("denoise", denoise)):
            if not isinstance(v, bool):
                raise ConfigError(f"{name}: expected true or false, got {v!r}")
        self.robust_sum, self.offsets, self.denoise = float(robust_sum), offsets, denoise
        if frame not in ("camera", "motion"):
            raise ConfigError(f"frame: expected 'camera' or 'motion', got {frame!r}")
        self.frame = frame
        self.device, self.seed, self.progress = device, seed, progress
        self.net: RefineNet | None = None
        self.shape: dict[str, Any] = {}
        #: Added to the primary mode's logit, and the factor of every correction (both chosen by
        #: the cross-fit over the scenes).
        self.primary_bias, self.shrink = 0.0, 1.0
        self.crossfit: dict[str, Any] = {}
        self.log = TrainLog()

    # -- the geometry, cast into each camera's ground frame ---------------------------------------

    def _modes(self) -> int:
        """K: the geometric model's modes (the fewest any type's table holds)."""
        table = self.base.mode_table
        if self.base.modes == 1 or not table:
            return 1
        return min(self.base.modes, min(len(v) for v in table.values()))

    def _factors(self, types: np.ndarray, horizon: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(B, K, H) the geometric futures' motion factors, s, and (B, K) their probabilities,
        as WindowRigPose's modes (mode 0 its chosen motion)."""
        K = self._modes()
        fac = np.empty((len(types), K, horizon))
        prob = np.ones((len(types), K))
        fac[:, 0] = _factors(types, self.base.motion, horizon, dt)
        table = self.base.mode_table
        if K > 1:
            for j in range(K):
                for kind in sorted(set(types.tolist())):
                    sel = types == kind
                    row = table.get(kind, table.get(ANY_TYPE))
                    if j:
                        fac[sel, j] = _factors(types[sel], {kind: row[j][0]}, horizon, dt)
                    prob[sel, j] = row[j][1]
            prob /= prob.sum(1, keepdims=True)
        return fac, prob

    def features(self, inputs: Inputs) -> Features:
        """The windows of ``inputs`` through the geometric model, cast into its cameras' frames."""
        base = self.base
        if base.fixed_pose is not None:   # one camera for the task (as WindowRigPose's predict)
            rig = base.window_rig(inputs)
            pose = np.tile(np.asarray(base.fixed_pose, np.float64), (len(inputs.target_sensor), 1))
        else:
            pose, rig = base.window_cameras(inputs)
        valid = np.isfinite(pose).all(1)
        pose = np.where(valid[:, None], pose, 0.0)
        rig = tuple(np.broadcast_to(np.asarray(v, np.float64), (len(pose),)).copy() for v in rig)
        K = base.intrinsics(inputs)
        P = projections(np.zeros_like(pose), K, *rig)
        types = np.asarray(inputs.target_type)
        smooth_w, vel_w = smooth_tracks(inputs, base.gps, base.q)
        fac, prob = self._factors(types, inputs.horizon, inputs.dt)
        smooth = to_local(pose, smooth_w)
        vel = to_local(np.column_stack([np.zeros((len(pose), 2)), pose[:, 2]]), vel_w[:, None])[:, 0]
        futures = smooth[:, None, -1:, :] + vel[:, None, None, :] * fac[..., None]
        grad = np.gradient(smooth, inputs.dt, axis=1)
        den_heading = np.arctan2(grad[..., 1], grad[..., 0])
        fut_heading = np.broadcast_to(np.arctan2(vel[:, 1], vel[:, 0])[:, None], (len(pose), inputs.horizon)).copy()
        size = np.array([TYPICAL_SIZE.get(t, TYPICAL_SIZE["pedestrian"]) for t in types], np.float64).reshape(-1, 3)
        # the context: GPS and the box's cast foot, both in the camera's frame, and the box itself
        k = self.ctx_step
        mask = np.asarray(inputs.context_mask, bool)
        ctypes = np.where(mask, inputs.context_type, "pedestrian").astype(str)
        box = inputs.context_box.astype(np.float64)[:, :, ::k]
        gps = to_local(pose, inputs.context_sensor.astype(np.float64)[:, :, ::k])
        kinds, idx = np.unique(ctypes, return_inverse=True)
        reach = np.array([base.reach.get(t, 0.0) for t in kinds])[idx.reshape(ctypes.shape)]
        cast = base._cast(box, np.broadcast_to(reach[:, :, None], box.shape[:-1]), K, rig)
        present = (mask[:, :, None] & (box[..., 2] > 0) & (box[..., 3] > 0)).astype(np.float32)
        cast_ok = (np.isfinite(cast).all(-1) & (present > 0)).astype(np.float32)
        W, H = inputs.image_size
        boxf = np.stack([(box[..., 0] + box[..., 2] / 2) / W - 0.5, (box[..., 1] + box[..., 3]) / H - 0.5,
                         np.log(np.maximum(box[..., 3], 1.0) / 100.0) / 2.0], axis=-1) * present[..., None]
        gps_ok = np.isfinite(gps).all(-1).astype(np.float32) * mask[:, :, None]
        ctx = np.concatenate([_pos(gps) * gps_ok[..., None], _pos(cast) * cast_ok[..., None], cast_ok[..., None],
                              boxf.astype(np.float32), present[..., None]], axis=-1)
        B, N = mask.shape
        ctx = np.concatenate([ctx.reshape(B, N, -1), _onehot(ctypes) * mask[..., None]], axis=-1)
        # the target and the camera
        s = self.target_step
        raw = to_local(pose, inputs.target_sensor.astype(np.float64))
        knots = np.linspace(0, inputs.horizon - 1, self.fut_knots).round().astype(int)
        target = np.concatenate([_pos(raw[:, ::s]).reshape(B, -1), _pos(smooth[:, ::s]).reshape(B, -1),
                                 np.clip(vel / 5.0, -10, 10).astype(np.float32), _pos(futures[:, 0, knots]).reshape(B, -1),
                                 _onehot(types), prob.astype(np.float32)], axis=-1)
        misfit = base.pose_misfit(inputs, pose, rig)
        camera = np.column_stack([rig[0] / 10.0, rig[1], rig[2], np.log1p(np.clip(np.nan_to_num(misfit, nan=1e6), 0, 1e6)) / 5.0,
                                  mask.sum(1) / max(N, 1)]).astype(np.float32)
        return Features(P, pose, smooth, futures, den_heading, fut_heading, size, prob, ctx.astype(np.float32),
                        mask, target.astype(np.float32), camera, valid)

    # -- the network --------------------------------------------------------------------------

    def _build(self, feats: Features, t_obs: int, horizon: int, n_ctx: int, image_size) -> None:
        self.shape = {"t_obs": int(t_obs), "horizon": int(horizon), "n_ctx": int(n_ctx), "modes": int(feats.prob.shape[1]),
                      "ctx_features": int(feats.ctx.shape[-1]), "target_features": int(feats.target.shape[-1]),
                      "camera_features": int(feats.camera.shape[-1]), "image_size": [int(v) for v in image_size]}
        self.net = self._net()

    def _net(self) -> RefineNet:
        sh = self.shape
        return RefineNet(sh["ctx_features"], sh["target_features"], sh["camera_features"], sh["modes"],
                         self.den_knots, self.fut_knots, self.width)

    def _forward(self, f: Features, device: torch.device, dtype=torch.float32):
        """The refined boxes of ``f`` (torch): denoised (B, T, 4), futures (B, K, H, 4); the refined
        denoised track (B, T, 2) m in the geometric camera's ground frame (the world's through
        :func:`to_world` of the pose), the futures' points as drawn (B, K, H, 2) m; the mode
        logits (B, K)."""
        t = lambda a, d=dtype: torch.as_tensor(np.ascontiguousarray(a), device=device, dtype=d)   # noqa: E731
        if self.frame == "motion":
            ctx, target, camera, psi = self._motion_inputs(f)
        else:
            ctx, target, camera, psi = f.ctx, f.target, f.camera, None
        yaw, den_off, fut_off, logits = self.net(t(ctx, torch.float32), t(f.ctx_mask, torch.bool),
                                                 t(target, torch.float32), t(camera, torch.float32))
        valid = t(f.valid, torch.bool)
        zero = lambda x: torch.where(valid.reshape((-1,) + (1,) * (x.ndim - 1)), x, torch.zeros_like(x))  # noqa: E731
        yaw, den_off, fut_off, logits = (zero(v).to(dtype) for v in (yaw, den_off, fut_off, logits))
        if psi is not None:   # offsets along and across the target's motion, turned into the camera's frame
            c, s = torch.cos(t(psi)), torch.sin(t(psi))
            turn = lambda p, cc, ss: torch.stack([cc * p[..., 0] - ss * p[..., 1], ss * p[..., 0] + cc * p[..., 1]], -1)  # noqa: E731
            den_off = turn(den_off, c[:, None], s[:, None])
            fut_off = turn(fut_off, c[:, None, None], s[:, None, None])
            yaw = torch.zeros_like(yaw)
        yaw, den_off, fut_off, logits = (v * self.shrink for v in (yaw, den_off, fut_off, logits))
        if not self.offsets:   # the heading's turn alone (an ablation)
            den_off, fut_off = torch.zeros_like(den_off), torch.zeros_like(fut_off)
        if not self.denoise:   # the geometric denoised track kept (an ablation)
            den_off = torch.zeros_like(den_off)
        T, H = self.shape["t_obs"], self.shape["horizon"]
        den, fut, hd, hf = compose(yaw, den_off, fut_off, t(f.smooth), t(f.futures), t(f.den_heading),
                                   t(f.fut_heading), hat_basis(T, self.den_knots).to(device, dtype),
                                   hat_basis(H, self.fut_knots, 1.0).to(device, dtype))
        size, P, image = t(f.size), t(f.P), tuple(self.shape["image_size"])
        box_d = render_boxes(den, hd, size, P, image)
        box_f = render_boxes(fut, hf[:, None].expand(fut.shape[:-1]), size, P, image)
        logits = logits + torch.log(t(f.prob).clamp(min=1e-9))
        # the denoised track in the geometric camera's frame: the turn moves the camera, not the
        # target (its points turn about the camera only to be drawn through the turned camera)
        c, s = torch.cos(yaw)[:, None], torch.sin(yaw)[:, None]
        track = torch.stack([c * den[..., 0] + s * den[..., 1], -s * den[..., 0] + c * den[..., 1]], -1)
        return box_d, box_f, track, fut, logits

    def _motion_inputs(self, f: Features) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The network's inputs in the target's motion frame (origin at its last denoised point,
        x along its last velocity) instead of the camera's: the context (B, N, Fc), the target
        (B, Ft), no camera features (zeros), and the frame's heading (B,) rad in the camera's."""
        B, N = f.ctx_mask.shape
        psi = f.fut_heading[:, 0]
        o = f.smooth[:, -1]
        c, s = np.cos(psi), np.sin(psi)

        def move(p, scale=POS_SCALE, shift=True):   # (B, ..., 2) features -> the motion frame's
            sh = (B,) + (1,) * (p.ndim - 2)
            q = p * scale - (o.reshape(sh + (2,)) if shift else 0.0)
            out = np.stack([c.reshape(sh) * q[..., 0] + s.reshape(sh) * q[..., 1],
                            -s.reshape(sh) * q[..., 0] + c.reshape(sh) * q[..., 1]], -1)
            return np.clip(out / scale, -10, 10)

        tk = self.shape["t_obs"] // self.ctx_step + (self.shape["t_obs"] % self.ctx_step > 0)
        ctx = f.ctx.copy()
        per = ctx[..., :tk * 9].reshape(B, N, tk, 9)
        per[..., 0:2] = move(per[..., 0:2]) * f.ctx_mask[:, :, None, None]
        per[..., 2:4] = move(per[..., 2:4]) * per[..., 4:5]
        ctx[..., :tk * 9] = per.reshape(B, N, -1)
        tt = self.shape["t_obs"] // self.target_step + (self.shape["t_obs"] % self.target_step > 0)
        tg = f.target.copy()
        tg[:, :2 * tt] = move(tg[:, :2 * tt].reshape(B, tt, 2)).reshape(B, -1)
        tg[:, 2 * tt:4 * tt] = move(tg[:, 2 * tt:4 * tt].reshape(B, tt, 2)).reshape(B, -1)
        tg[:, 4 * tt:4 * tt + 2] = move(tg[:, None, 4 * tt:4 * tt + 2], 5.0, shift=False)[:, 0]
        kf = 4 * tt + 2
        tg[:, kf:kf + 2 * self.fut_knots] = move(tg[:, kf:kf + 2 * self.fut_knots].reshape(B, -1, 2)).reshape(B, -1)
        return ctx.astype(np.float32), tg.astype(np.float32), np.zeros_like(f.camera), psi

    def turns(self, f: Features) -> np.ndarray:
        """(B,) rad the network's turn of each window's camera heading (with its shrinkage; 0
        in the motion frame and where there is no pose fit): the refined camera's heading is the
        geometric one less this (the target's points turn by it about the camera)."""
        if self.frame == "motion":
            return np.zeros(len(f.valid))
        out = []
        with torch.no_grad():
            for i in range(0, len(f.valid), 2048):
                p = f.take(np.arange(i, min(i + 2048, len(f.valid))))
                t = lambda a, d=torch.float32: torch.as_tensor(np.ascontiguousarray(a), dtype=d)   # noqa: E731
                yaw = self.net(t(p.ctx), t(p.ctx_mask, torch.bool), t(p.target), t(p.camera))[0]
                out.append(np.where(p.valid, yaw.double().numpy() * self.shrink, 0.0))
        return np.concatenate(out) if out else np.zeros(0)

    @staticmethod
    def _window_sums(box_d, box_f, obs, future):
        """(B,) MSE-D and (B, K) MSE-P of every mode, the paper's /2048 scale."""
        ed = ((box_d - obs) ** 2).sum((-2, -1))                                        # (B,)
        ef = ((box_f - future[:, None]) ** 2).sum((-2, -1))                            # (B, K)
        T, H = obs.shape[1], future.shape[1]
        return ed / (T * 4 * PAPER_SCALE), (ed[:, None] + ef) / ((T + H) * 4 * PAPER_SCALE)

    def _loss(self, f: Features, obs, future, device) -> torch.Tensor:
        box_d, box_f, _, _, logits = self._forward(f, device)
        mse_d, mse_p = self._window_sums(box_d, box_f, obs, future)
        loss = mse_d + mse_p[:, 0]
        if mse_p.shape[1] > 1:
            loss = loss + self.wta_weight * mse_p[:, 1:].min(1).values
        if self.robust_sum > 0:   # a window's SUM beyond the scale counts by its logarithm
            loss = self.robust_sum * torch.log1p(loss / self.robust_sum)
        if mse_p.shape[1] > 1:
            nearest = mse_p.detach().argmin(1)
            loss = loss + self.ce_weight * torch.nn.functional.cross_entropy(logits, nearest, reduction="none")
        return loss.mean()

    def _val_scores(self, f: Features, obs: np.ndarray, future: np.ndarray, device) -> tuple[np.ndarray, np.ndarray]:
        """(B,) MSE-D and (B, K) MSE-P per mode of ``f``, and (B, K) the logits, without gradients."""
        self.net.eval()
        out_d, out_p, out_l = [], [], []
        with torch.no_grad():
            for i in range(0, len(f.valid), 1024):
                part = f.take(np.arange(i, min(i + 1024, len(f.valid))))
                box_d, box_f, _, _, logits = self._forward(part, device)
                d, p = self._window_sums(box_d, box_f, torch.as_tensor(obs[i:i + 1024], device=device),
                                         torch.as_tensor(future[i:i + 1024], device=device))
                out_d.append(d.cpu().numpy()), out_p.append(p.cpu().numpy()), out_l.append(logits.cpu().numpy())
        return np.concatenate(out_d), np.concatenate(out_p), np.concatenate(out_l)

    @staticmethod
    def _scored_sum(mse_d: np.ndarray, mse_p: np.ndarray, logits: np.ndarray, bias: float) -> float:
        """The mean SUM of the mode the single-mode metrics score (the most probable) with
        ``bias`` added to the primary mode's logit."""
        lg = logits.copy()
        lg[:, 0] += bias
        pick = lg.argmax(1)
        return float(np.mean(mse_d + mse_p[np.arange(len(pick)), pick]))

    # -- protocol -----------------------------------------------------------------------------

    def fit(self, train: WindowSet, val: WindowSet | None = None) -> None:
        """The geometric model's fit on ``train``; then the network, its epochs, its shrinkage and
        the primary mode's bias chosen by cross-fitting over the scenes (module docstring)."""
        if train.inputs.ego_sensor is not None:
            raise ModelError("RigRefine: the training windows come from a moving camera (Inputs.ego_sensor given); "
                             "this model refines a static camera's pose (use RigPose or EgoPinhole there)")
        self.base.fit(train, val)
        if self.base.moving is not None:
            raise ModelError("RigRefine: the training cameras move within a window; this model refines a static "
                             "camera's pose")
        rng = np.random.default_rng(self.seed)
        parts = [train] + ([val] if val is not None and len(val) else [])
        total = sum(len(p) for p in parts)
        feats, obs, fut, scenes = [], [], [], []
        for ws in parts:   # each split's share of the windows the network learns from
            n = len(ws)
            want = min(n, int(round(self.max_train * n / total)))
            idx = np.sort(rng.choice(n, want, replace=False)) if want < n else np.arange(n)
            f = self.features(take_windows(ws.inputs, idx))
            truth = take_windows(ws.truth, idx)
            keep = np.flatnonzero(f.valid)
            feats.append(f.take(keep))
            obs.append(np.nan_to_num(truth.box_obs.astype(np.float32)[keep]))
            fut.append(np.nan_to_num(truth.box_future.astype(np.float32)[keep]))
            scenes.append(np.asarray(truth.scene_id).astype(str)[keep])
        f = Features(**{k: np.concatenate([getattr(x, k) for x in feats]) for k in feats[0].__dict__})
        obs, fut, scenes = np.concatenate(obs), np.concatenate(fut), np.concatenate(scenes)
        uniq = np.array(sorted(set(scenes.tolist())))
        if len(f.valid) == 0 or len(uniq) < 2:
            raise ModelError("RigRefine: the network needs training windows with a pose fit from two scenes at least "
                             f"(got {len(f.valid)} windows of {len(uniq)} scenes)")
        inputs = train.inputs
        self.fit_network(f, obs, fut, scenes, inputs.target_sensor.shape[1], inputs.horizon,
                         inputs.context_mask.shape[1], inputs.image_size)

    def fit_network(self, f: Features, obs: np.ndarray, fut: np.ndarray, scenes: np.ndarray, t_obs: int,
                    horizon: int, n_ctx: int, image_size: tuple[int, int]) -> None:
        """The network on windows ``f`` with their true boxes ``obs`` (B, T, 4), ``fut`` (B, H, 4)
        px and scenes ``scenes`` (B,): two networks, each on half the scenes, scored every epoch
        on the other half at every shrinkage and bias; the (epochs, shrinkage, bias) of the lowest
        pooled score; the final network on every window for those epochs."""
        rng = np.random.default_rng([self.seed, 1])
        uniq = np.array(sorted(set(scenes.tolist())))
        self._build(f, t_obs, horizon, n_ctx, image_size)
        device = select_device(self.device)
        order = rng.permutation(len(uniq))
        fold = np.isin(scenes, uniq[order[: len(uniq) // 2]]).astype(int)
        table = np.zeros((self.epochs, len(SHRINKS), len(BIASES)))
        for k in (0, 1):   # each half of the scenes scored by a network that never saw them
            held = fold == k
            gen = seed_everything(self.seed * 2 + k + 1)
            self.net = self._net().to(device)
            fh, oh, uh = f.take(np.flatnonzero(held)), obs[held], fut[held]

            def score(epoch: int) -> None:
                for i, a in enumerate(SHRINKS):
                    self.shrink = a
                    d, p, lg = self._val_scores(fh, oh, uh, device)
                    table[epoch, i] += [self._scored_sum(d, p, lg, b) * len(d) for b in BIASES]
                self.shrink = 1.0

            self._train(f.take(np.flatnonzero(~held)), obs[~held], fut[~held], self.epochs, device, gen, score)
        table /= len(f.valid)
        e, a, b = min(np.ndindex(table.shape), key=lambda i: (round(float(table[i]), 9), i[1], i[0], -i[2]))
        self.shrink, self.primary_bias = float(SHRINKS[a]), float(BIASES[b])
        gen = seed_everything(self.seed)
        self.net = self._net().to(device)
        if self.shrink > 0:
            self.log = self._train(f, obs, fut, e + 1, device, gen)
        else:   # the network does not carry to scenes it has not seen: the geometry (the fallback)
            self.log = TrainLog(device=str(device), stopped="cross-fit chose no refinement (the geometry)")
        self.crossfit = {"scenes": int(len(uniq)), "windows": int(len(f.valid)), "epoch": int(e + 1),
                         "shrink": self.shrink, "primary_bias": self.primary_bias,
                         "geometry": float(table[0, 0].min()),
                         "best_by_shrink": {f"{s:g}": float(table[:, i].min()) for i, s in enumerate(SHRINKS)}}

    def _train(self, f, obs, fut, epochs, device, gen, after_epoch=None) -> TrainLog:
        """``epochs`` epochs of Adam (a cosine learning rate) on ``f``; ``after_epoch(epoch)``
        after each."""
        opt = torch.optim.Adam(self.net.parameters(), lr=self.lr, weight_decay=self.weight_decay)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=self.epochs)   # the folds' schedule, cut at ``epochs``
        log = TrainLog(device=str(device))
        steps = -(-len(f.valid) // self.batch_size)
        bar = progress_bar(epochs * steps, "fit RigRefine", unit="step", enabled=self.progress)
        seen, t0 = 0, time.perf_counter()
        obs_t, fut_t = torch.as_tensor(obs, device=device), torch.as_tensor(fut, device=device)
        try:
            for epoch in range(epochs):
                self.net.train()
                order = torch.randperm(len(f.valid), generator=gen).numpy()
                run, n = 0.0, 0
                for i in range(0, len(order), self.batch_size):
                    b = order[i:i + self.batch_size]
                    loss = self._loss(f.take(b), obs_t[b], fut_t[b], device)
                    opt.zero_grad(set_to_none=True)
                    loss.backward()
                    torch.nn.utils.clip_grad_norm_(self.net.parameters(), self.grad_clip)
                    opt.step()
                    run, n, seen = run + float(loss.detach()) * len(b), n + len(b), seen + len(b)
                    bar.update(1)
                    bar.set_postfix(epoch=epoch + 1, loss=f"{run / n:.4f}", refresh=False)
                sched.step()
                log.train_loss.append(run / n)
                if after_epoch is not None:
                    after_epoch(epoch)
                    self.net.train()
            log.stopped, log.best_epoch = f"all {epochs} epochs", epochs - 1
        finally:
            bar.close()
        log.seconds = time.perf_counter() - t0
        log.windows_per_s = seen / max(log.seconds, 1e-9)
        self.net.eval()
        return log

    def _check_inputs(self, inputs: Inputs) -> None:
        name = "RigRefine"
        if self.net is None:
            raise ModelError(f"{name}: predict() before fit() or load()")
        if inputs.ego_sensor is not None:
            raise ModelError(f"{name}: trained on a static camera, but these windows come from a moving one "
                             "(Inputs.ego_sensor given)")
        sh = self.shape
        T, N = inputs.target_sensor.shape[1], inputs.context_mask.shape[1]
        if (T, inputs.horizon, N) != (sh["t_obs"], sh["horizon"], sh["n_ctx"]):
            raise ModelError(f"{name}: trained for windows of {sh['t_obs']}+{sh['horizon']} frames and {sh['n_ctx']} "
                             f"context slots, got {T}+{inputs.horizon} and {N}")
        if list(inputs.image_size) != sh["image_size"]:
            raise ModelError(f"{name}: trained for {sh['image_size'][0]}x{sh['image_size'][1]} images, got "
                             f"{inputs.image_size[0]}x{inputs.image_size[1]}")

    def predict(self, inputs: Inputs) -> Prediction:
        self._check_inputs(inputs)
        f = self.features(inputs)
        if f.prob.shape[1] != self.shape["modes"]:
            raise ModelError(f"RigRefine: the network has {self.shape['modes']} modes, the geometry gives {f.prob.shape[1]}")
        device = select_device(self.device)
        self.net.to(device)
        self.net.eval()
        dens, futs, worlds, probs = [], [], [], []
        with torch.no_grad():
            for i in range(0, len(f.valid), 1024):
                part = f.take(np.arange(i, min(i + 1024, len(f.valid))))
                box_d, box_f, track, _, logits = self._forward(part, device, torch.float64)
                logits[:, 0] += self.primary_bias
                dens.append(box_d.cpu().numpy()), futs.append(box_f.cpu().numpy())
                worlds.append(to_world(part.pose, track.cpu().numpy())), probs.append(torch.softmax(logits, 1).cpu().numpy())
        fut = np.concatenate(futs).astype(np.float32)
        prob = np.concatenate(probs)
        pred = Prediction(denoised_box=np.concatenate(dens).astype(np.float32),
                          future_box=fut if fut.shape[1] > 1 else fut[:, 0],
                          future_prob=(prob / prob.sum(1, keepdims=True)).astype(np.float32) if fut.shape[1] > 1 else None,
                          denoised_world=np.concatenate(worlds).astype(np.float32))
        missing = ~f.valid
        return self.base._fallback(pred, inputs, missing) if missing.any() else pred

    def fit_report(self) -> dict[str, Any]:
        """What a record keeps of the fit: the network's training and the val SUMs behind the
        primary mode's bias (the geometry's beside it)."""
        def short(v):
            return {k: short(x) for k, x in v.items()} if isinstance(v, dict) else (float(f"{v:.6g}") if isinstance(v, float) else v)

        return {**self.log.report(), "crossfit": short(self.crossfit)}

    # -- checkpoints --------------------------------------------------------------------------

    def save(self, directory: str | Path) -> None:
        """``base/`` (the geometric model's checkpoint), ``weights.pt`` (the network's state dict)
        and ``model.json`` (the shapes, the primary bias, the training log)."""
        if self.net is None:
            raise ModelError("RigRefine: save() before fit()")
        d = Path(directory)
        (d / "base").mkdir(parents=True, exist_ok=True)
        self.base.save(d / "base")
        buf = io.BytesIO()
        torch.save({k: v.detach().cpu() for k, v in self.net.state_dict().items()}, buf)
        write_bytes_atomic(d / "weights.pt", buf.getvalue())
        state = {"camera": "static", "shape": self.shape, "base": self.base_config, "primary_bias": self.primary_bias,
                 "shrink": self.shrink, "settings": self._settings(), "log": self.log.to_json(), "crossfit": self.crossfit}
        write_text_atomic(d / "model.json", json.dumps(state, indent=1, sort_keys=True) + "\n")

    def _settings(self) -> dict[str, int]:
        return {"ctx_step": self.ctx_step, "target_step": self.target_step, "den_knots": self.den_knots,
                "fut_knots": self.fut_knots, "width": self.width, "frame": self.frame, "offsets": self.offsets,
                "denoise": self.denoise}

    def load(self, directory: str | Path) -> None:
        d = Path(directory)
        path = d / "model.json"
        try:
            st = json.loads(path.read_text(encoding="utf-8"))
            if st.get("camera") != "static":
                raise ValueError(f"camera {st.get('camera')!r}, expected 'static'")
            if st["settings"] != self._settings():
                raise ValueError(f"settings {st['settings']} in the checkpoint, {self._settings()} in the config")
            if st["base"] != self.base_config:
                raise ValueError(f"base {st['base']} in the checkpoint, {self.base_config} in the config")
            self.shape = dict(st["shape"])
            self.primary_bias, self.shrink = float(st["primary_bias"]), float(st["shrink"])
            self.crossfit = dict(st.get("crossfit", {}))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ModelError(f"{path}: not a RigRefine checkpoint ({type(exc).__name__}: {exc})") from None
        self.base.load(d / "base")
        net = self._net()
        try:
            net.load_state_dict(torch.load(d / "weights.pt", map_location="cpu", weights_only=True))
        except (OSError, RuntimeError, ValueError, KeyError, TypeError) as exc:
            raise ModelError(f"{d / 'weights.pt'}: not this RigRefine's weights ({type(exc).__name__}: "
                             f"{str(exc).splitlines()[0]})") from None
        self.net = net.eval()
