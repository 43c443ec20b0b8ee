"""The window samples: how windows are cut (:class:`WindowSpec`), what a model sees of a window
(:class:`Inputs`) and what the harness keeps (:class:`Truth`), together a :class:`WindowSet`.

A window observes frames ``[s, s + t_obs)`` and predicts ``[s + t_obs, s + t_obs + t_pred)``.
``Inputs`` carries nothing of the target's truth: no boxes, no world track, no camera, and no
readable ids: each window has an opaque ``window_id`` (a keyed hash of scene, start and target).
The harness keeps ``Truth`` separately, with the ids (``scene_id``, ``start``, ``target_id``) and
the context agents' ids. This module imports numpy only (and the config checks): the models'
side of the protocol, with no Parquet.
"""

from __future__ import annotations

import hashlib
import hmac
import math
from dataclasses import dataclass, fields

import numpy as np

from oostraj_bench.infra.arrays import NDArrayBool, NDArrayFloat, NDArrayFloat32, NDArrayInt, NDArrayObject
from oostraj_bench.infra.config import from_dict, require

#: The window protocols: the target is out of sight over the observation, or visible and masked.
WINDOW_PROTOCOLS = ("out-of-sight", "masked")


@dataclass(frozen=True)
class WindowSpec:
    """How windows are cut. Frames are counted at the dataset's rate.

    ``max_targets_per_start`` = 0 keeps every eligible target of a start frame; a positive value
    keeps a seeded choice of at most that many. ``leak_free`` applies to val and test only.
    ``calib_history_s`` = 0 gives no calibration history; otherwise ``round(calib_history_s * hz)``
    frames before each window, sampled every ``calib_stride`` frames, for up to
    ``calib_max_agents`` agents. ``max_target_range_m`` > 0: a target is at most that far (on the
    ground, metres) from the camera at the last observed frame (needs the camera).
    ``max_box_scale`` > 0: a target's box is at most that many image widths wide and image heights
    high on every frame of the window (an agent beside the camera, its box thousands of pixels
    wide and mostly outside the image, is not a target). ``intrinsics``: give models the camera's
    intrinsics at the last observed frame (``Inputs.camera_K``: a calibrated camera whose pose is
    unknown; needs the camera).
    """

    t_obs: int = 100
    t_pred: int = 100
    stride: int = 50
    max_context: int = 8
    min_context: int = 2
    max_targets_per_start: int = 0
    protocol: str = "out-of-sight"
    leak_free: bool = False
    calib_history_s: float = 0.0
    calib_max_agents: int = 16
    calib_stride: int = 5
    max_target_range_m: float = 0.0
    max_box_scale: float = 0.0
    intrinsics: bool = False

    def __post_init__(self) -> None:
        require(self.t_obs >= 2, "windows.t_obs", "an integer >= 2", self.t_obs)
        require(self.t_pred >= 1, "windows.t_pred", "an integer >= 1", self.t_pred)
        require(self.stride >= 1, "windows.stride", "an integer >= 1", self.stride)
        require(self.max_context >= 1, "windows.max_context", "an integer >= 1", self.max_context)
        require(0 <= self.min_context <= self.max_context, "windows.min_context",
                "an integer in [0, max_context]", self.min_context)
        require(self.max_targets_per_start >= 0, "windows.max_targets_per_start", "an integer >= 0",
                self.max_targets_per_start)
        require(self.protocol in WINDOW_PROTOCOLS, "windows.protocol", f"one of {WINDOW_PROTOCOLS}", self.protocol)
        require(isinstance(self.leak_free, bool), "windows.leak_free", "true or false", self.leak_free)
        require(math.isfinite(self.calib_history_s) and self.calib_history_s >= 0, "windows.calib_history_s",
                "a finite number of seconds >= 0", self.calib_history_s)
        require(self.calib_max_agents >= 1, "windows.calib_max_agents", "an integer >= 1", self.calib_max_agents)
        require(self.calib_stride >= 1, "windows.calib_stride", "an integer >= 1", self.calib_stride)
        r = self.max_target_range_m
        require(isinstance(r, (int, float)) and not isinstance(r, bool) and math.isfinite(r) and r >= 0,
                "windows.max_target_range_m", "a distance >= 0 m (0: no bound)", r)
        b = self.max_box_scale
        require(isinstance(b, (int, float)) and not isinstance(b, bool) and math.isfinite(b) and b >= 0,
                "windows.max_box_scale", "a scale >= 0 (0: no bound)", b)
        require(isinstance(self.intrinsics, bool), "windows.intrinsics", "true or false", self.intrinsics)

    def history_frames(self, hz: float) -> int:
        """H, the calibration history in frames at ``hz`` (0 without calibration history)."""
        return int(round(self.calib_history_s * hz))


@dataclass
class Inputs:
    """What a model may see, batched (B windows, N context slots, M calibration slots of Tc
    samples). Float arrays are float32.

    Attributes:
        target_sensor: (B, T_obs, 2) the target's sensor track, linearly resampled, metres.
        target_sensor_nearest: (B, T_obs, 2) the same, nearest-sample resampled, metres.
        target_type: (B,) agent type of the target (the kind of device that reports it).
        context_sensor: (B, N, T_obs, 2) sensor tracks of the in-view agents, metres.
        context_box: (B, N, T_obs, 4) their boxes ``[x_min, y_min, w, h]``, pixels.
        context_mask: (B, N) bool, True where a context slot holds an agent.
        context_type: (B, N) agent types of the context slots ("" where empty).
        dt: seconds between frames.
        horizon: T_pred, the number of future frames to predict.
        image_size: (width, height) pixels.
        window_id: (B,) opaque ids (16 hex digits, :func:`opaque_window_ids`), unique within a split.
        calib_sensor: (B, M, Tc, 2) sensor positions of the calibration agents on the history
            samples, metres (0 where ``calib_mask`` is False); None without calibration history.
        calib_box: (B, M, Tc, 4) their boxes, pixels (0 where masked); None likewise.
        calib_mask: (B, M, Tc) bool, True where the agent is visible with both modalities on
            that sample; None likewise.
        ego_sensor: (B, T_obs, 2) the camera vehicle's noisy GPS over the observation (the
            agents' GPS model), metres; None where the camera is static or unknown, or the task
            gives no ego inputs.
        ego_odometry: (B, T_obs, 2) its measured speed (m/s) and yaw rate (rad/s), with the
            task's odometry noise; None likewise.
        ego_plan: (B, T_pred, 3) its traffic-free plan, made at the last observed frame without
            knowledge of the other agents: the planned pose ``k + 1`` frames later as forward
            (m), left (m) and heading change (rad) in its body frame at the last observed frame
            (never its realised motion, which stays in the truth); None likewise. The camera's
            mount on the vehicle is fixed per task and not given.
        camera_K: (B, 3, 3) the intrinsics of the window's camera at its last observed frame,
            pixels (a calibrated camera: its pose is never given); None where the task's window
            spec does not give them (``windows.intrinsics``).
    """

    target_sensor: NDArrayFloat32
    target_sensor_nearest: NDArrayFloat32
    target_type: NDArrayObject
    context_sensor: NDArrayFloat32
    context_box: NDArrayFloat32
    context_mask: NDArrayBool
    context_type: NDArrayObject
    dt: float
    horizon: int
    image_size: tuple[int, int]
    window_id: NDArrayObject
    calib_sensor: NDArrayFloat32 | None = None
    calib_box: NDArrayFloat32 | None = None
    calib_mask: NDArrayBool | None = None
    ego_sensor: NDArrayFloat32 | None = None
    ego_odometry: NDArrayFloat32 | None = None
    ego_plan: NDArrayFloat32 | None = None
    camera_K: NDArrayFloat32 | None = None

    def __len__(self) -> int:
        return int(self.target_sensor.shape[0])


@dataclass
class Truth:
    """What the harness holds back: the target's truth, the windows' ids and the labels used for
    strata.

    Attributes:
        box_obs: (B, T_obs, 4) true boxes over the observation, pixels.
        box_future: (B, T_pred, 4) true boxes over the prediction window, pixels.
        world_obs: (B, T_obs, 2) true footprint centre, metres (NaN where unknown).
        world_future: (B, T_pred, 2) the same over the prediction window.
        camera_P: (B, T_obs + T_pred, 3, 4) projection matrices where the camera is known, else
            None (for the true-camera reference only).
        reason: (B,) why the target is out of sight: ``fov``, ``range``, ``occlusion`` (by other
            agents), ``building``, ``masked``.
        noise_rms: (B,) RMS sensor error over the observation, metres (NaN where unknown).
        scene_id: (B,) the scene of each window.
        start: (B,) int64, its first observed frame (the dataset's frame numbers).
        target_id: (B,) its target agent.
        context_id: (B, N) the agents in its context slots ("" where empty).
        calib_id: (B, M) the agents in its calibration slots ("" where empty), or None without
            calibration history.
    """

    box_obs: NDArrayFloat32
    box_future: NDArrayFloat32
    world_obs: NDArrayFloat32
    world_future: NDArrayFloat32
    camera_P: NDArrayFloat32 | None
    reason: NDArrayObject
    noise_rms: NDArrayFloat
    scene_id: NDArrayObject
    start: NDArrayInt
    target_id: NDArrayObject
    context_id: NDArrayObject
    calib_id: NDArrayObject | None = None

    @property
    def window_key(self) -> np.ndarray:
        """(B,) readable ``"scene:start:target"`` keys, unique within a task split."""
        return window_keys(self.scene_id, self.start, self.target_id)


@dataclass
class WindowSet:
    """Windows with their truth: what ``fit`` receives, and what the harness scores against."""

    inputs: Inputs
    truth: Truth

    def __len__(self) -> int:
        return len(self.inputs)

    def subset(self, idx: np.ndarray) -> "WindowSet":
        """The windows at integer or boolean index ``idx``."""
        return WindowSet(take_windows(self.inputs, idx), take_windows(self.truth, idx))


def window_keys(scene_id: np.ndarray, start: np.ndarray, target_id: np.ndarray) -> np.ndarray:
    """(B,) readable string keys ``"scene:start:target"``."""
    return np.array([f"{a}:{int(b)}:{c}" for a, b, c in zip(scene_id, start, target_id)], dtype=object)


def opaque_window_ids(key: str, scene_id: np.ndarray, start: np.ndarray, target_id: np.ndarray) -> np.ndarray:
    """(B,) opaque window ids: the first 16 hex digits of HMAC-SHA256, keyed by ``key`` (the
    dataset's content hash), over ``"scene:start:target"``. Obfuscation, not secrecy: whoever
    holds the content hash and guesses the ids can recompute them."""
    mac = hmac.new(str(key).encode(), digestmod=hashlib.sha256)

    def one(k: str) -> str:
        h = mac.copy()
        h.update(k.encode())
        return h.hexdigest()[:16]

    return np.array([one(k) for k in window_keys(scene_id, start, target_id)], dtype=object)


def take_windows(obj, idx):
    """The windows at index ``idx`` of an :class:`Inputs` or :class:`Truth` (per-window arrays
    indexed, scalars and None fields kept)."""
    kw = {}
    for f in fields(obj):
        v = getattr(obj, f.name)
        kw[f.name] = v[idx] if isinstance(v, np.ndarray) and v.ndim >= 1 else v
    return type(obj)(**kw)


def window_spec(config: dict, where: str = "windows") -> WindowSpec:
    """The :class:`WindowSpec` of a task config's ``[windows]`` table (its defaults where absent)."""
    return from_dict(WindowSpec, config.get("windows", {}), where)
