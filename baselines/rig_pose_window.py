"""``WindowRigPose``: RigPose with each window's own rig, read off its pedestrians' boxes
(:mod:`baselines.window_rig`), instead of the training cameras' median.

``fit`` learns, before RigPose's own fit, what the window rig needs from the training truth: the
pedestrians' head height as the boxes show it (through each training window's true camera), the
spread of a box's log height about it, and the training rigs' mean and standard deviation (the
prior a window's boxes are weighed against). ``predict`` fits each window's rig
(:func:`baselines.window_rig.window_rigs`) and then its pose on that rig, as RigPose does. On a
task whose rig is one for every scene the prior is tight and the estimate stays on it; on a
moving camera RigPose's own path is used (the rig on the ego is learned from the training
cameras there).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from oostraj_bench.data.samples import Inputs, WindowSet
from oostraj_bench.infra.errors import ConfigError, ModelError

from oostraj_bench.baselines.rig_geometry import decompose_cameras
from oostraj_bench.baselines.rig_pose import RigPose
from oostraj_bench.baselines.window_rig import RigPrior, learn_prior, window_rigs

#: The agent types whose boxes carry the rig (one size each in SUMO; a vehicle's box varies more
#: with its heading: its spread, learned, weighs it less).
RIG_TYPES = ("pedestrian", "vehicle")


class WindowRigPose(RigPose):
    """RigPose on each window's own rig (module docstring). Config: RigPose's, and

    Args:
        rig_step: every how many frames a context box joins the rig fit (1: every frame).
        rig_check: the boxes' fit has more than one minimum where few boxes tell, and a wrong one
            (a mount of 0.7 m for 6.2 m) turns the pose by tens of degrees: with this on, each
            window's rig is chosen among the fit from the first-order start, the fit from the
            prior's mean and the prior's mean itself by how well the pose it gives fits the
            agents' GPS (:meth:`~baselines.rig_pose.RigPose.pose_misfit`), the first unless
            another fits better by more than ``rig_margin`` (chi-square).
        rig_margin: see ``rig_check``.
        seed: accepted and unused (the model is deterministic, as RigPose); named so that the
            harness does not pass it on to RigPose's keywords.
        **kwargs: RigPose's config.
    """

    def __init__(self, rig_step: int = 2, seed: int = 0, rig_check: bool = False, rig_margin: float = 6.0,
                 **kwargs) -> None:
        super().__init__(**kwargs)
        if isinstance(rig_step, bool) or not isinstance(rig_step, int) or rig_step < 1:
            raise ConfigError(f"rig_step: expected an integer >= 1, got {rig_step!r}")
        if not isinstance(rig_check, bool):
            raise ConfigError(f"rig_check: expected true or false, got {rig_check!r}")
        if isinstance(rig_margin, bool) or not isinstance(rig_margin, (int, float)) or not rig_margin >= 0:
            raise ConfigError(f"rig_margin: expected a number >= 0, got {rig_margin!r}")
        self.rig_step, self.rig_check, self.rig_margin = rig_step, rig_check, float(rig_margin)
        #: Per rig type, its head height and footprint extent along the ray (m) as the boxes show
        #: them, and a box's log-height spread about them.
        self.head_m: dict[str, tuple[float, float, float]] = {}
        self.prior: RigPrior | None = None
        #: During ``fit`` only: the window rigs already fitted, by (inputs, start), so that the
        #: training predictions of RigPose's ``white_scales`` (which the rigs do not depend on)
        #: fit each window's rigs once. None outside ``fit``.
        self._rig_memo: dict | None = None

    def _rig_boxes(self, inputs: Inputs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The context boxes (B, P, 4) px of every ``rig_step``-th frame, their weights (B, P)
        (1: a present box of a rig type) and types (B, P)."""
        B, N, T, _ = inputs.context_box.shape
        box = inputs.context_box.astype(np.float64)[:, :, ::self.rig_step]
        Tk = box.shape[2]
        types = np.broadcast_to(np.asarray(inputs.context_type, dtype=object)[:, :, None], (B, N, Tk)).reshape(B, -1)
        present = np.broadcast_to(np.asarray(inputs.context_mask, bool)[:, :, None], (B, N, Tk)).reshape(B, -1)
        box = box.reshape(B, -1, 4)
        w = present & (box[..., 2] > 0) & (box[..., 3] > 1) & np.isin(types, RIG_TYPES)
        return box, w.astype(np.float64), types

    def fit(self, train: WindowSet, val: WindowSet | None = None) -> None:
        """Learn the window rig's head heights and prior from the training truth, then RigPose's fit."""
        P = train.truth.camera_P
        if P is None:
            raise ValueError("WindowRigPose: the training split has no cameras to learn the rig from")
        if train.inputs.camera_K is None:
            raise ModelError("WindowRigPose: the task gives no intrinsics (Inputs.camera_K): the window rig needs them")
        cams = decompose_cameras(np.asarray(P, np.float64)[:, 0])
        rigs = np.column_stack([cams["z"], cams["pitch"], cams["roll"]])
        box, w, types = self._rig_boxes(train.inputs)
        self.head_m, self.prior = learn_prior(box, w, np.asarray(train.inputs.camera_K, np.float64), rigs, types,
                                              RIG_TYPES)
        self._rig_memo = {}
        try:
            super().fit(train, val)
        finally:
            self._rig_memo = None

    def _fits_rigs(self, inputs: Inputs) -> bool:
        return not (self.moving is not None or self.fixed_pose is not None or self.prior is None
                    or inputs.camera_K is None)

    def window_rig(self, inputs: Inputs, start: np.ndarray | None = None) -> tuple:
        """Each window's rig, (B,) each: fitted to its boxes on a static camera (from ``start``
        (B, 3), default the first-order rig), RigPose's learned one on a moving camera, on a fixed
        one, or without the intrinsics."""
        if not self._fits_rigs(inputs):
            return super().window_rig(inputs)
        key = (id(inputs), None if start is None else np.asarray(start, np.float64).tobytes())
        if self._rig_memo is not None and key in self._rig_memo and self._rig_memo[key][0] is inputs:
            return tuple(v.copy() for v in self._rig_memo[key][1])
        box, w, types = self._rig_boxes(inputs)
        head, extent, sigma = np.zeros(types.shape), np.zeros(types.shape), np.ones(types.shape)
        for kind, (h, e, sg) in self.head_m.items():
            head[types == kind], extent[types == kind], sigma[types == kind] = h, e, sg
        w = np.where(head > 0, w, 0.0)
        rig, _ = window_rigs(box, w, np.asarray(inputs.camera_K, np.float64), head, self.prior, extent, sigma,
                             start=start)
        if self._rig_memo is not None:   # the inputs kept with it: their id is not reused while it lives
            self._rig_memo[key] = (inputs, (rig[:, 0].copy(), rig[:, 1].copy(), rig[:, 2].copy()))
        return rig[:, 0], rig[:, 1], rig[:, 2]

    def window_cameras(self, inputs: Inputs) -> tuple[np.ndarray, tuple]:
        """Each window's pose and rig; with ``rig_check``, the rig among three candidates whose
        pose fits the GPS best (see the class's ``rig_check``)."""
        if not (self.rig_check and self._fits_rigs(inputs)):
            return super().window_cameras(inputs)
        B = len(inputs.target_sensor)
        mean = np.broadcast_to(np.asarray(self.prior.mean, np.float64), (B, 3))
        rig = tuple(np.array(v, np.float64) for v in self.window_rig(inputs))
        pose = self.fit_poses(inputs, rig)
        best = self.pose_misfit(inputs, pose, rig)
        best = np.where(np.isfinite(best), best, np.inf)
        for other in (tuple(np.array(v, np.float64) for v in self.window_rig(inputs, start=mean.copy())),
                      tuple(np.array(v) for v in mean.T)):
            p = self.fit_poses(inputs, other)
            score = self.pose_misfit(inputs, p, other)
            take = np.isfinite(score) & (score < best - self.rig_margin)
            if take.any():
                pose[take] = p[take]
                for mine, theirs in zip(rig, other):
                    mine[take] = theirs[take]
                best = np.where(take, score, best)
        return pose, rig

    def save(self, directory: str | Path) -> None:
        super().save(directory)
        if self.prior is None:
            raise ModelError("WindowRigPose: save() before fit()")
        state = {"head_m": {k: list(v) for k, v in self.head_m.items()}, "rig_step": self.rig_step, "prior": {"mean": list(self.prior.mean),
                 "sd": list(self.prior.sd), "sigma_log_h": self.prior.sigma_log_h}}
        (Path(directory) / "window_rig.json").write_text(json.dumps(state, indent=1, sort_keys=True) + "\n",
                                                          encoding="utf-8")

    def load(self, directory: str | Path) -> None:
        super().load(directory)
        path = Path(directory) / "window_rig.json"
        try:
            st = json.loads(path.read_text(encoding="utf-8"))
            self.head_m = {str(k): (float(v[0]), float(v[1]), float(v[2])) for k, v in st["head_m"].items()}
            p = st["prior"]
            self.prior = RigPrior(tuple(float(v) for v in p["mean"]), tuple(float(v) for v in p["sd"]),
                                  float(p["sigma_log_h"]))
            if int(st["rig_step"]) != self.rig_step:
                raise ValueError(f"rig_step {st['rig_step']} in the checkpoint, {self.rig_step} in the config")
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ModelError(f"{path}: not a WindowRigPose checkpoint ({type(exc).__name__}: {exc})") from None
