"""Windows: (scene, start frame, target agent) cut from a dataset, as model ``Inputs`` and ``Truth``.

A window observes frames ``[s, s + t_obs)`` and predicts ``[s + t_obs, s + t_obs + t_pred)``.
An eligible target exists for the whole window, stays in front of the camera with its box centre
inside the extended image plane (x in [-W, 2W], y in [-H, 2H]) (and, where ``max_box_scale`` > 0,
its box no larger than that many images; where ``max_target_range_m`` > 0, within that range of
the camera at the last observed frame) and, under the ``out-of-sight``
protocol, is not visible in any observation frame; under the ``masked`` protocol (the paper's,
on Vi-Fi and JRDB) it is visible throughout the observation and masked: the model sees only its
sensor track, as for any out-of-sight target. Context agents are visible (both modalities)
throughout the observation. Target and context choices are seeded and deterministic.

``Inputs`` carries nothing of the target's truth: no boxes, no world track, no camera, and no
readable ids: each window has an opaque ``window_id`` (a keyed hash of scene, start and target).
The harness keeps ``Truth`` separately, with the ids (``scene_id``, ``start``, ``target_id``) and
the context agents' ids.

Leak-free cutting (``WindowSpec.leak_free``, val and test only; train windows may overlap):
windows of one target never overlap in time, and an agent that is the target of a window is never
a context agent of a window whose frames overlap that window's frames (it is dropped from that
context; a candidate window whose acceptance would leave itself or a kept window with fewer than
``min_context`` context agents is not kept). Conflicting candidates are resolved by a greedy pass
over a seeded order. :func:`leak_violations` checks both properties on a cut.

Calibration history (``WindowSpec.calib_history_s`` > 0, every split): each window carries up to
``calib_max_agents`` other agents seen by the camera in the ``H`` frames before its start, sampled
every ``calib_stride`` frames (``Tc = H // calib_stride`` samples, the last ``calib_stride``
frames before the start), never the target, never a target of a val/test window overlapping
``[s - H, s + L)``, never a frame at or after ``s``.
"""

from __future__ import annotations

import hashlib
import hmac
import math
from collections import defaultdict
from dataclasses import dataclass, fields

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from oostraj_bench.camera import box_centers
from oostraj_bench.config import require
from oostraj_bench.errors import DataError
from oostraj_bench.schema import CAMERA_ROTATION
from oostraj_bench.storage import Dataset

PROTOCOLS = ("out-of-sight", "masked")
#: The splits that leak-free cutting and the calibration exclusions apply to.
HELD_OUT = ("val", "test")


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
    wide and mostly outside the image, is not a target).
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

    def __post_init__(self) -> None:
        require(self.t_obs >= 2, "windows.t_obs", "an integer >= 2", self.t_obs)
        require(self.t_pred >= 1, "windows.t_pred", "an integer >= 1", self.t_pred)
        require(self.stride >= 1, "windows.stride", "an integer >= 1", self.stride)
        require(self.max_context >= 1, "windows.max_context", "an integer >= 1", self.max_context)
        require(0 <= self.min_context <= self.max_context, "windows.min_context",
                "an integer in [0, max_context]", self.min_context)
        require(self.max_targets_per_start >= 0, "windows.max_targets_per_start", "an integer >= 0",
                self.max_targets_per_start)
        require(self.protocol in PROTOCOLS, "windows.protocol", f"one of {PROTOCOLS}", self.protocol)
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
    """

    target_sensor: np.ndarray
    target_sensor_nearest: np.ndarray
    target_type: np.ndarray
    context_sensor: np.ndarray
    context_box: np.ndarray
    context_mask: np.ndarray
    context_type: np.ndarray
    dt: float
    horizon: int
    image_size: tuple[int, int]
    window_id: np.ndarray
    calib_sensor: np.ndarray | None = None
    calib_box: np.ndarray | None = None
    calib_mask: np.ndarray | None = None
    ego_sensor: np.ndarray | None = None
    ego_odometry: np.ndarray | None = None
    ego_plan: np.ndarray | None = None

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
            None (oracle references only).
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

    box_obs: np.ndarray
    box_future: np.ndarray
    world_obs: np.ndarray
    world_future: np.ndarray
    camera_P: np.ndarray | None
    reason: np.ndarray
    noise_rms: np.ndarray
    scene_id: np.ndarray
    start: np.ndarray
    target_id: np.ndarray
    context_id: np.ndarray
    calib_id: np.ndarray | None = None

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


def _window_all(mask: np.ndarray, starts: np.ndarray, length: int) -> np.ndarray:
    """(A, S) True where ``mask`` (A, F) holds on every frame of ``[s, s + length)``."""
    cs = np.concatenate([np.zeros((mask.shape[0], 1), np.int32), np.cumsum(mask, axis=1, dtype=np.int32)], axis=1)
    return (cs[:, starts + length] - cs[:, starts]) == length


def _window_none(mask: np.ndarray, starts: np.ndarray, length: int) -> np.ndarray:
    return _window_all(~mask, starts, length)


@dataclass
class _Scene:
    scene_id: str
    agent_ids: np.ndarray      # (A,)
    agent_types: np.ndarray    # (A,)
    exists: np.ndarray         # (A, F) bool
    sensor: np.ndarray         # (A, F, 2)
    nearest: np.ndarray        # (A, F, 2)
    world: np.ndarray          # (A, F, 2)
    box: np.ndarray            # (A, F, 4)
    visible: np.ndarray        # (A, F)
    in_image: np.ndarray       # (A, F)
    occlusion: np.ndarray      # (A, F)
    occlusion_building: np.ndarray | None  # (A, F), where the dataset has buildings
    frame0: int
    t: np.ndarray              # (F,) seconds (NaN on frames without any agent)


def _col(table: pa.Table, name: str, dtype=None) -> np.ndarray:
    a = table.column(name).to_numpy(zero_copy_only=False)
    return a if dtype is None else a.astype(dtype, copy=False)


def _dense_scene(scene_id: str, tracks: pa.Table, agents: pa.Table) -> _Scene:
    agent_col = tracks.column("agent_id")
    enc = pc.dictionary_encode(agent_col).combine_chunks()
    ids = np.asarray(enc.dictionary.to_pylist(), dtype=object)
    order = np.argsort(ids, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    ai = rank[enc.indices.to_numpy()]
    ids = ids[order]
    frame = _col(tracks, "frame", np.int64)
    f0 = int(frame.min())
    fi = frame - f0
    A, F = len(ids), int(fi.max()) + 1

    def dense(cols, dtype, fill):
        out = np.full((A, F, len(cols)), fill, dtype=dtype)
        for k, c in enumerate(cols):
            out[ai, fi, k] = _col(tracks, c)
        return out

    exists = np.zeros((A, F), bool)
    exists[ai, fi] = True
    type_by_id = dict(zip(agents.column("agent_id").to_pylist(), agents.column("type").to_pylist()))
    missing = [i for i in ids if i not in type_by_id]
    if missing:
        raise DataError(f"tracks.parquet: scene {scene_id!r}: agent {missing[0]!r} is not in agents.parquet")
    return _Scene(
        scene_id=scene_id,
        agent_ids=ids,
        agent_types=np.array([type_by_id[i] for i in ids], dtype=object),
        exists=exists,
        sensor=dense(["sensor_x", "sensor_y"], np.float32, np.nan),
        nearest=dense(["sensor_nearest_x", "sensor_nearest_y"], np.float32, np.nan),
        world=dense(["world_x", "world_y"], np.float32, np.nan),
        box=dense(["box_x", "box_y", "box_w", "box_h"], np.float32, np.nan),
        visible=dense(["visible"], bool, False)[..., 0],
        in_image=dense(["in_image"], bool, False)[..., 0],
        occlusion=dense(["occlusion"], np.float32, np.nan)[..., 0],
        occlusion_building=(dense(["occlusion_building"], np.float32, np.nan)[..., 0]
                            if "occlusion_building" in tracks.column_names else None),
        frame0=f0,
        t=_frame_times(fi, _col(tracks, "t", np.float64), F),
    )


def _frame_times(fi: np.ndarray, t: np.ndarray, n_frames: int) -> np.ndarray:
    out = np.full(n_frames, np.nan)
    out[fi] = t
    return out


def dense_scenes(ds: Dataset, scene_ids: list[str], min_frames: int):
    """Yield ``(k, scene_id, scene)`` for the ``k``-th of ``scene_ids`` that has tracks over at
    least ``min_frames`` frames, as dense (agent, frame) arrays (:class:`_Scene`)."""
    scene_col = ds.tracks.column("scene_id")
    for k, scene_id in enumerate(scene_ids):
        tr = ds.tracks.filter(pc.equal(scene_col, scene_id))
        if tr.num_rows == 0:
            continue
        sc = _dense_scene(scene_id, tr, ds.agents)
        if sc.exists.shape[1] >= min_frames:
            yield k, scene_id, sc


def _camera_rows(ds: Dataset, scene_id: str) -> pa.Table | None:
    """The ``cameras`` rows of a scene, or None where the camera is unknown."""
    if ds.cameras is None:
        return None
    cams = ds.cameras.filter(pc.equal(ds.cameras.column("scene_id"), scene_id))
    return cams if cams.num_rows else None


def _per_frame(cams: pa.Table, values: np.ndarray, frame0: int, n_frames: int, fill: float) -> np.ndarray:
    """``values`` (C, ...) of the camera rows spread over the scene's frames (F, ...): a static
    camera's one row (frame -1) on every frame, a moving camera's rows on their frames, ``fill``
    elsewhere."""
    frames = _col(cams, "frame", np.int64)
    if len(frames) == 1 and frames[0] == -1:
        return np.broadcast_to(values[0], (n_frames,) + values.shape[1:])
    out = np.full((n_frames,) + values.shape[1:], fill, values.dtype)
    sel = (frames >= frame0) & (frames < frame0 + n_frames)
    out[frames[sel] - frame0] = values[sel]
    return out


def _pose(cams: pa.Table) -> tuple[np.ndarray, np.ndarray]:
    R = np.stack([_col(cams, c, np.float64) for c in CAMERA_ROTATION], axis=-1).reshape(-1, 3, 3)
    t = np.stack([_col(cams, c, np.float64) for c in ("t1", "t2", "t3")], axis=-1)
    return R, t


def _scene_cameras(ds: Dataset, scene_id: str, frame0: int, n_frames: int) -> np.ndarray | None:
    """(F, 3, 4) projection matrices of a scene's frames, or None where the camera is unknown."""
    cams = _camera_rows(ds, scene_id)
    if cams is None:
        return None
    fx, fy, cx, cy = (_col(cams, c, np.float64) for c in ("fx", "fy", "cx", "cy"))
    K = np.zeros((cams.num_rows, 3, 3))
    K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2], K[:, 2, 2] = fx, fy, cx, cy, 1.0
    R, t = _pose(cams)
    P = (K @ np.concatenate([R, t[:, :, None]], axis=2)).astype(np.float32)
    return _per_frame(cams, P, frame0, n_frames, np.nan)


def _scene_camera_centres(ds: Dataset, scene_id: str, frame0: int, n_frames: int) -> np.ndarray | None:
    """(F, 3) the camera's centre on the scene's frames, metres (NaN where unknown), or None."""
    cams = _camera_rows(ds, scene_id)
    if cams is None:
        return None
    R, t = _pose(cams)
    return _per_frame(cams, -np.einsum("cji,cj->ci", R, t), frame0, n_frames, np.nan)


@dataclass
class _Ego:
    """A moving camera's carrier signals on a scene's frames (NaN where absent)."""

    sensor: np.ndarray     # (F, 2) m
    odometry: np.ndarray   # (F, 2) m/s, rad/s
    plan: np.ndarray       # (F, T_plan, 3) forward m, left m, heading change rad


def _scene_ego(ds: Dataset, scene_id: str, frame0: int, n_frames: int) -> _Ego | None:
    """The carrier's signals of a scene (the optional ``ego_*`` cameras columns), or None where
    the dataset has none."""
    cams = _camera_rows(ds, scene_id)
    if cams is None or "ego_plan" not in cams.column_names:
        return None
    plan_col = cams.column("ego_plan").combine_chunks()
    lengths = pc.list_value_length(plan_col).to_numpy(zero_copy_only=False)
    if len(lengths) == 0 or (lengths != lengths[0]).any() or lengths[0] % 3:
        raise DataError(f"cameras.parquet: scene {scene_id!r}: column 'ego_plan': expected lists of one length, "
                        "a multiple of 3 (forward, left, heading change per planned frame)")
    plan = plan_col.flatten().to_numpy(zero_copy_only=False).astype(np.float32).reshape(len(lengths), -1, 3)
    sensor = np.stack([_col(cams, "ego_sensor_x", np.float32), _col(cams, "ego_sensor_y", np.float32)], axis=-1)
    odo = np.stack([_col(cams, "ego_speed", np.float32), _col(cams, "ego_yaw_rate", np.float32)], axis=-1)
    return _Ego(*(_per_frame(cams, v, frame0, n_frames, np.nan) for v in (sensor, odo, plan)))


def has_ego_inputs(ds: Dataset) -> bool:
    """Whether the dataset's cameras carry the carrier's own signals (``ego_*`` columns)."""
    return ds.cameras is not None and "ego_plan" in ds.cameras.column_names


def image_size(ds: Dataset) -> tuple[int, int]:
    """(width, height) pixels of the dataset's images, from ``dataset.json`` ``extra.image_size``."""
    size = ds.meta.extra.get("image_size")
    if not (isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) and v > 0 for v in size)):
        raise DataError(f"{ds.path or 'dataset'}/dataset.json: extra.image_size: expected [width, height] in pixels, got {size!r}")
    return int(size[0]), int(size[1])


@dataclass
class _Cut:
    """The windows chosen in one scene (W of them), before their arrays are gathered."""

    s: np.ndarray        # (W,) int64 first observed frame, scene-local
    target: np.ndarray   # (W,) int64 agent index
    ctx: np.ndarray      # (W, N) int64 context agent indices, -1 where the slot is empty


def _in_range(sc: _Scene, centres: np.ndarray, ends: np.ndarray, max_range: float) -> np.ndarray:
    """(A, S) whether each agent is within ``max_range`` m (on the ground) of the camera centre
    ``centres`` (F, 3) on the frames ``ends`` (S,)."""
    d = sc.world[:, ends, :].astype(np.float64) - centres[None, ends, :2]
    with np.errstate(invalid="ignore"):
        return np.hypot(d[..., 0], d[..., 1]) <= max_range


def _eligibility(sc: _Scene, spec: WindowSpec, W: int, H: int, starts: np.ndarray,
                 centres: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(eligible, ctx_ok)``, each (A, S) bool over the agents and the start frames ``starts``:
    may the agent be a window's target, may it be a context agent. ``centres`` (F, 3): the camera
    centre per frame, needed where ``spec.max_target_range_m`` > 0."""
    T, L = spec.t_obs, spec.t_obs + spec.t_pred
    centre = box_centers(sc.box)
    with np.errstate(invalid="ignore"):
        plane = (
            np.isfinite(sc.box).all(axis=-1)
            & (centre[..., 0] >= -W) & (centre[..., 0] <= 2 * W)
            & (centre[..., 1] >= -H) & (centre[..., 1] <= 2 * H)
        )
    if spec.max_box_scale > 0:
        with np.errstate(invalid="ignore"):
            plane &= (sc.box[..., 2] <= spec.max_box_scale * W) & (sc.box[..., 3] <= spec.max_box_scale * H)
    ctx_ok = _window_all(sc.exists & sc.visible & np.isfinite(sc.sensor).all(-1), starts, T)
    eligible = _window_all(sc.exists & plane, starts, L)
    if spec.protocol == "masked":
        eligible &= ctx_ok
    else:
        eligible &= _window_none(sc.visible, starts, T)
    if spec.max_target_range_m > 0:
        if centres is None:
            raise DataError(f"windows.max_target_range_m: scene {sc.scene_id!r} has no known camera to measure "
                            "a target's range from (set it to 0 for this dataset)")
        eligible &= _in_range(sc, centres, starts + T - 1, spec.max_target_range_m)
    return eligible, ctx_ok


def _start_targets(eligible: np.ndarray, si: int, spec: WindowSpec, rng: np.random.Generator) -> np.ndarray:
    """The targets considered at start ``si``: every eligible agent, or a seeded choice of
    ``max_targets_per_start`` of them (drawn from ``rng``, the start's generator)."""
    targets = np.flatnonzero(eligible[:, si])
    if spec.max_targets_per_start and targets.size > spec.max_targets_per_start:
        targets = np.sort(rng.choice(targets, spec.max_targets_per_start, replace=False))
    return targets


def _pack(rows: list[tuple[int, int, np.ndarray]], N: int) -> _Cut:
    ctx = np.full((len(rows), N), -1, np.int64)
    for i, (_, _, c) in enumerate(rows):
        ctx[i, : c.size] = c
    return _Cut(np.array([r[0] for r in rows], np.int64), np.array([r[1] for r in rows], np.int64), ctx)


def _cut_overlapping(starts: np.ndarray, eligible: np.ndarray, ctx_ok: np.ndarray, spec: WindowSpec,
                     k: int, seed: int) -> _Cut:
    """Every eligible (start, target) with enough context, windows free to overlap (the v1 cut,
    unchanged: the same generator draws in the same order)."""
    N = spec.max_context
    rows: list[tuple[int, int, np.ndarray]] = []
    for si, s in enumerate(starts):
        if not eligible[:, si].any():
            continue
        rng = np.random.default_rng([seed, k, int(s)])
        targets = _start_targets(eligible, si, spec, rng)
        cands = np.flatnonzero(ctx_ok[:, si])
        for a in targets:
            c = cands[cands != a]
            if c.size < spec.min_context:
                continue
            if c.size > N:
                c = np.sort(rng.choice(c, N, replace=False))
            rows.append((int(s), int(a), c))
    return _pack(rows, N)


def _leak_free_keep(si: np.ndarray, a: np.ndarray, ctx_ok: np.ndarray, reach: int, min_context: int,
                    rng: np.random.Generator) -> tuple[np.ndarray, dict[int, set[int]]]:
    """Choose leak-free windows among candidates ``(si[c], a[c])`` of one scene.

    Two windows overlap in time when their start indices differ by at most ``reach``. A
    candidate is kept, in a seeded greedy order, when (1) no kept window of its target overlaps
    it, (2) its context, without the targets of the kept windows overlapping it, keeps at least
    ``min_context`` agents, and (3) removing its target from the contexts of the kept windows
    overlapping it leaves each of them at least ``min_context``. The order (seeded otherwise)
    puts first, for each target, the starts of one phase (every ``reach + 1``-th start index,
    which never overlap each other: the phase that holds most of the target's candidates, ties
    seeded), so that a target's windows tile its time instead of blocking each other at random.

    Args:
        si: (C,) start indices of the candidates; a: (C,) their targets (agent indices).
        ctx_ok: (A, S) may agent be context at start index.

    Returns:
        ``(keep, forbidden)``: (C,) bool, and for each kept candidate the agents removed from
        its context (targets of overlapping kept windows).
    """
    C = len(si)
    keep = np.zeros(C, bool)
    forbidden: dict[int, set[int]] = {}
    if C == 0:
        return keep, forbidden
    period = reach + 1
    # each target's phase: the residue of most of its candidate starts (ties seeded)
    per_phase = np.zeros((ctx_ok.shape[0], period))
    np.add.at(per_phase, (a, si % period), 1.0)
    phase = np.argmax(per_phase + 0.5 * rng.random(per_phase.shape), axis=1)
    order = np.lexsort((rng.random(C), (si - phase[a]) % period != 0))
    n_ctx = ctx_ok.sum(axis=0)
    room: dict[int, int] = {}                                   # kept candidate -> context agents left
    kept_at: dict[int, list[int]] = defaultdict(list)           # start index -> kept candidates
    kept_of: dict[int, list[int]] = defaultdict(list)           # agent -> start indices of its kept windows
    for c in order.tolist():
        s, t = int(si[c]), int(a[c])
        if any(abs(x - s) <= reach for x in kept_of[t]):
            continue
        over = [w for x in range(s - reach, s + reach + 1) for w in kept_at.get(x, ())]
        mine = {int(a[w]) for w in over if ctx_ok[a[w], s]}
        left = int(n_ctx[s]) - int(ctx_ok[t, s]) - len(mine)
        if left < min_context:
            continue
        hit = [w for w in over if ctx_ok[t, si[w]] and t not in forbidden[w]]
        if any(room[w] - 1 < min_context for w in hit):
            continue
        for w in hit:
            forbidden[w].add(t)
            room[w] -= 1
        forbidden[c], room[c] = mine, left
        keep[c] = True
        kept_at[s].append(c)
        kept_of[t].append(s)
    return keep, forbidden


def _cut_leak_free(starts: np.ndarray, eligible: np.ndarray, ctx_ok: np.ndarray, spec: WindowSpec,
                   k: int, seed: int) -> _Cut:
    """The leak-free cut of one scene (see :func:`_leak_free_keep`); the kept windows' contexts are
    seeded choices among their allowed agents."""
    N, L = spec.max_context, spec.t_obs + spec.t_pred
    cand_si, cand_a = [], []
    for si, s in enumerate(starts):
        if not eligible[:, si].any():
            continue
        targets = _start_targets(eligible, si, spec, np.random.default_rng([seed, k, int(s)]))
        n_c = int(ctx_ok[:, si].sum()) - ctx_ok[targets, si].astype(int)
        targets = targets[n_c >= spec.min_context]
        cand_si.extend([si] * targets.size)
        cand_a.extend(targets.tolist())
    si_arr, a_arr = np.array(cand_si, np.int64), np.array(cand_a, np.int64)
    # starts are every ``stride`` frames (from a full history on): overlap within (L - 1) // stride
    keep, forbidden = _leak_free_keep(si_arr, a_arr, ctx_ok, (L - 1) // spec.stride, spec.min_context,
                                      np.random.default_rng([seed, k, 0x1EAF]))
    rows: list[tuple[int, int, np.ndarray]] = []
    rng_at: dict[int, np.random.Generator] = {}
    for c in np.flatnonzero(keep):       # candidates are in (start, target) order
        si, t = int(si_arr[c]), int(a_arr[c])
        allowed = ctx_ok[:, si].copy()
        allowed[t] = False
        allowed[list(forbidden[int(c)])] = False
        cidx = np.flatnonzero(allowed)
        if cidx.size > N:
            if si not in rng_at:
                rng_at[si] = np.random.default_rng([seed, k, int(starts[si]), 1])
            cidx = np.sort(rng_at[si].choice(cidx, N, replace=False))
        rows.append((int(starts[si]), t, cidx))
    return _pack(rows, N)


def _starts(n_frames: int, spec: WindowSpec, history: int) -> np.ndarray:
    """(S,) the scene-local start frames: every ``stride`` from 0 for a whole window, from
    ``history`` on (a full calibration history) where there is one."""
    starts = np.arange(0, n_frames - (spec.t_obs + spec.t_pred) + 1, spec.stride)
    return starts[starts >= history]


def _history_samples(s: int, history: int, stride: int) -> np.ndarray:
    """(Tc,) scene-local frames of the calibration samples of a window starting at ``s``: every
    ``stride`` frames, the last one ``stride`` frames before ``s``, all in ``[s - history, s)``."""
    tc = history // stride
    return s - stride * np.arange(tc, 0, -1)


def _calibration(sc: _Scene, cut: _Cut, spec: WindowSpec, history: int, excluded_cut: _Cut | None,
                 k: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The calibration history of the windows of ``cut``.

    For a window starting at ``s``: up to ``calib_max_agents`` agents, never its target, never a
    target of a window of ``excluded_cut`` (the split's val/test windows, or None) whose frames
    overlap ``[s - history, s + L)``, with at least one sample in ``[s - history, s)`` on which
    they are visible with both modalities; those with most such samples first, ties in a seeded
    order.

    Returns:
        ``(sensor (W, M, Tc, 2), box (W, M, Tc, 4), mask (W, M, Tc), agent (W, M))``: float32,
        float32, bool, int64 (-1 where the slot is empty); zeros where masked.
    """
    M, cs, L = spec.calib_max_agents, spec.calib_stride, spec.t_obs + spec.t_pred
    tc = history // cs
    nW = len(cut.s)
    sensor = np.zeros((nW, M, tc, 2), np.float32)
    box = np.zeros((nW, M, tc, 4), np.float32)
    mask = np.zeros((nW, M, tc), bool)
    agent = np.full((nW, M), -1, np.int64)
    seen = sc.exists & sc.visible & np.isfinite(sc.sensor).all(-1) & np.isfinite(sc.box).all(-1)
    for s in np.unique(cut.s).tolist():
        fr = _history_samples(s, history, cs)
        ok = seen[:, fr]                                             # (A, Tc)
        count = ok.sum(axis=1)
        usable = count > 0
        if excluded_cut is not None:
            near = (excluded_cut.s > s - history - L) & (excluded_cut.s < s + L)
            usable[excluded_cut.target[near]] = False
        u = np.random.default_rng([seed, k, s, 2]).random(len(count))
        ranked = np.lexsort((u, -count))
        ranked = ranked[usable[ranked]]
        for w in np.flatnonzero(cut.s == s):
            pick = ranked[ranked != cut.target[w]][:M]
            m = ok[pick]                                              # (m, Tc)
            agent[w, : pick.size] = pick
            mask[w, : pick.size] = m
            sensor[w, : pick.size] = np.where(m[..., None], sc.sensor[pick[:, None], fr[None, :]], 0.0)
            box[w, : pick.size] = np.where(m[..., None], sc.box[pick[:, None], fr[None, :]], 0.0)
    return sensor, box, mask, agent


def _cut_scene(ds: Dataset, split: str, sc: _Scene, spec: WindowSpec, W: int, H: int, k: int, seed: int) -> _Cut:
    history = spec.history_frames(ds.meta.hz)
    starts = _starts(sc.exists.shape[1], spec, history)
    centres = (_scene_camera_centres(ds, sc.scene_id, sc.frame0, sc.exists.shape[1])
               if spec.max_target_range_m > 0 else None)
    eligible, ctx_ok = _eligibility(sc, spec, W, H, starts, centres)
    if spec.leak_free and split in HELD_OUT:
        return _cut_leak_free(starts, eligible, ctx_ok, spec, k, seed)
    return _cut_overlapping(starts, eligible, ctx_ok, spec, k, seed)


def _check_history(ds: Dataset, spec: WindowSpec) -> int:
    history = spec.history_frames(ds.meta.hz)
    if spec.calib_history_s > 0 and history < spec.calib_stride:
        raise DataError(f"windows.calib_history_s: {spec.calib_history_s:g} s is {history} frames at "
                        f"{ds.meta.hz:g} Hz, fewer than calib_stride ({spec.calib_stride}): no calibration sample")
    return history


def _reasons_of(sc: _Scene, target: np.ndarray, s: np.ndarray, t_obs: int, max_occlusion: float) -> np.ndarray:
    """(W,) why each target is out of sight over its observation: the reason of most frames
    (``fov`` wins ties; the buildings' share of the occlusion decides: they hide at least half
    of what is hidden)."""
    fr = s[:, None] + np.arange(t_obs)[None, :]
    inimg = sc.in_image[target[:, None], fr]
    occ = np.nan_to_num(sc.occlusion[target[:, None], fr], nan=0.0)
    hidden = inimg & (occ >= max_occlusion)
    by_building = np.zeros_like(hidden)
    if sc.occlusion_building is not None:
        bld = np.nan_to_num(sc.occlusion_building[target[:, None], fr], nan=0.0)
        by_building = hidden & (bld >= 0.5 * occ)
    names = np.array(["fov", "occlusion", "building", "range"], dtype=object)
    counts = np.stack([(~inimg).sum(1), (hidden & ~by_building).sum(1), by_building.sum(1),
                       (inimg & (occ < max_occlusion)).sum(1)], axis=1)
    return names[np.argmax(2 * counts + np.array([1, 0, 0, 0]), axis=1)]


def _gather(ds: Dataset, scene_id: str, sc: _Scene, cut: _Cut, spec: WindowSpec, history: int,
            calib_excluded: _Cut | None, k: int, seed: int, max_occ: float) -> dict:
    """The arrays of the windows of ``cut`` in one scene (a dict of the Inputs/Truth columns,
    each with the W windows first), vectorised over the windows."""
    T, L = spec.t_obs, spec.t_obs + spec.t_pred
    s, a = cut.s, cut.target
    obs = s[:, None] + np.arange(T)[None, :]
    fut = s[:, None] + np.arange(T, L)[None, :]
    filled = cut.ctx >= 0
    ci = np.where(filled, cut.ctx, 0)
    cobs = obs[:, None, :]
    ts = sc.sensor[a[:, None], obs]
    wo = sc.world[a[:, None], obs]
    err = ts - wo
    P = _scene_cameras(ds, scene_id, sc.frame0, sc.exists.shape[1])
    out = {
        "ts": ts, "tn": sc.nearest[a[:, None], obs], "tt": sc.agent_types[a],
        "cs": np.where(filled[..., None, None], sc.sensor[ci[..., None], cobs], np.float32(0)),
        "cb": np.where(filled[..., None, None], sc.box[ci[..., None], cobs], np.float32(0)),
        "cm": filled, "ct": np.where(filled, sc.agent_types[ci], ""),
        "cid": np.where(filled, sc.agent_ids[ci], ""),
        "sid": np.full(len(s), scene_id, dtype=object), "st": s + sc.frame0, "tid": sc.agent_ids[a],
        "bo": sc.box[a[:, None], obs], "bf": sc.box[a[:, None], fut],
        "wo": wo, "wf": sc.world[a[:, None], fut],
        "P": None if P is None else P[s[:, None] + np.arange(L)[None, :]],
        "rs": (np.full(len(s), "masked", dtype=object) if spec.protocol == "masked"
               else _reasons_of(sc, a, s, T, max_occ)),
        "nr": np.array([float(np.sqrt(np.mean(np.sum(e * e, axis=-1)))) for e in err], dtype=np.float64),
    }
    ego = _scene_ego(ds, scene_id, sc.frame0, sc.exists.shape[1])
    if ego is not None:
        if ego.plan.shape[1] < spec.t_pred:
            raise DataError(f"cameras.parquet: scene {scene_id!r}: column 'ego_plan': plans of {ego.plan.shape[1]} "
                            f"frames, fewer than windows.t_pred = {spec.t_pred}")
        out.update({"es": ego.sensor[obs], "eo": ego.odometry[obs], "ep": ego.plan[s + T - 1, :spec.t_pred]})
    if history:
        cs_, cb_, cmask, cagent = _calibration(sc, cut, spec, history, calib_excluded, k, seed)
        out.update({"ks": cs_, "kb": cb_, "km": cmask,
                    "kid": np.where(cagent >= 0, sc.agent_ids[np.where(cagent >= 0, cagent, 0)], "")})
    return out


def build_windows(ds: Dataset, split: str, spec: WindowSpec, seed: int) -> WindowSet:
    """Cut the windows of ``split`` (train/val/test) from ``ds``.

    Deterministic in ``seed``: the same dataset, spec and seed give the same windows in the
    same order (scenes in split order, then start frame, then target id). Val and test are cut
    leak-free where ``spec.leak_free``; every split carries a calibration history where
    ``spec.calib_history_s`` > 0 (and then no window starts before a full history).
    """
    if split not in ds.meta.splits:
        raise DataError(f"dataset.json: splits: no split {split!r}")
    W, H = image_size(ds)
    history = _check_history(ds, spec)
    max_occ = float(ds.meta.config.get("visibility", {}).get("max_occlusion", 0.5))
    parts: list[dict] = []
    for k, scene_id, sc in dense_scenes(ds, ds.meta.splits[split], spec.t_obs + spec.t_pred + history):
        cut = _cut_scene(ds, split, sc, spec, W, H, k, seed)
        if len(cut.s) == 0:
            continue
        parts.append(_gather(ds, scene_id, sc, cut, spec, history,
                             cut if split in HELD_OUT else None, k, seed, max_occ))
    return _assemble(parts, spec, W, H, ds.meta.hz, ds.meta.content_hash, history, has_ego_inputs(ds))


def count_windows(ds: Dataset, split: str, spec: WindowSpec, seed: int) -> int:
    """How many windows :func:`build_windows` cuts from ``split``, without gathering their arrays."""
    if split not in ds.meta.splits:
        raise DataError(f"dataset.json: splits: no split {split!r}")
    W, H = image_size(ds)
    history = _check_history(ds, spec)
    return sum(len(_cut_scene(ds, split, sc, spec, W, H, k, seed).s)
               for k, _, sc in dense_scenes(ds, ds.meta.splits[split], spec.t_obs + spec.t_pred + history))


def check_task_windows(ds: Dataset, spec: WindowSpec, seed: int) -> int:
    """The number of test windows of ``ds`` under ``spec``; a one-line :class:`DataError` naming
    the task (``ds.meta.name``) where there is none (e.g. a leak-free spec that leaves no window
    with enough context, or windows longer than the test scenes)."""
    n = count_windows(ds, "test", spec, seed)
    if n == 0:
        kind = "leak-free " if spec.leak_free else ""
        history = spec.history_frames(ds.meta.hz)
        after = f" after {history} frames of calibration history" if history else ""
        rng = (f", targets within windows.max_target_range_m = {spec.max_target_range_m:g} m of the camera"
               if spec.max_target_range_m > 0 else "")
        raise DataError(f"task {ds.meta.name!r}: the window spec gives no {kind}test window "
                        f"({len(ds.meta.splits.get('test', []))} test scenes, windows of "
                        f"{spec.t_obs} + {spec.t_pred} frames{after}, min_context {spec.min_context}{rng})")
    return n


def _assemble(parts: list[dict], spec: WindowSpec, W: int, H: int, hz: float, key: str, history: int,
              ego: bool = False) -> WindowSet:
    """The windows' :class:`WindowSet` from the per-scene ``parts``; ``ego``: the dataset carries ego
    inputs (the ``ego_*`` fields are arrays, else None)."""
    T, Tp, N = spec.t_obs, spec.t_pred, spec.max_context
    M, tc = spec.calib_max_agents, (history // spec.calib_stride if history else 0)

    def cat(name, shape, dtype):
        rows = [p[name] for p in parts]
        if not rows:
            return np.zeros((0,) + shape, dtype)
        return np.concatenate(rows).astype(dtype, copy=False)

    Ps = [p["P"] for p in parts]
    camera_P = np.concatenate(Ps).astype(np.float32) if Ps and all(x is not None for x in Ps) else None
    scene_id, start, target_id = cat("sid", (), object), cat("st", (), np.int64), cat("tid", (), object)
    inputs = Inputs(
        target_sensor=cat("ts", (T, 2), np.float32),
        target_sensor_nearest=cat("tn", (T, 2), np.float32),
        target_type=cat("tt", (), object),
        context_sensor=cat("cs", (N, T, 2), np.float32),
        context_box=cat("cb", (N, T, 4), np.float32),
        context_mask=cat("cm", (N,), bool),
        context_type=cat("ct", (N,), object),
        dt=1.0 / hz,
        horizon=Tp,
        image_size=(W, H),
        window_id=opaque_window_ids(key, scene_id, start, target_id),
        calib_sensor=cat("ks", (M, tc, 2), np.float32) if history else None,
        calib_box=cat("kb", (M, tc, 4), np.float32) if history else None,
        calib_mask=cat("km", (M, tc), bool) if history else None,
        ego_sensor=cat("es", (T, 2), np.float32) if ego else None,
        ego_odometry=cat("eo", (T, 2), np.float32) if ego else None,
        ego_plan=cat("ep", (Tp, 3), np.float32) if ego else None,
    )
    truth = Truth(
        box_obs=cat("bo", (T, 4), np.float32),
        box_future=cat("bf", (Tp, 4), np.float32),
        world_obs=cat("wo", (T, 2), np.float32),
        world_future=cat("wf", (Tp, 2), np.float32),
        camera_P=camera_P,
        reason=cat("rs", (), object),
        noise_rms=cat("nr", (), np.float64),
        scene_id=scene_id,
        start=start,
        target_id=target_id,
        context_id=cat("cid", (N,), object),
        calib_id=cat("kid", (M,), object) if history else None,
    )
    return WindowSet(inputs, truth)


def leak_violations(ws: WindowSet, history: int = 0) -> list[str]:
    """The cross-window leaks among the windows of ``ws`` (one split), as one line each.

    Two windows of a scene overlap when their starts differ by less than ``L = T_obs + T_pred``
    frames. A violation is (1) two overlapping windows of the same target, (2) a window's target
    in the context of an overlapping window, or, where ``ws`` has a calibration history of
    ``history`` frames, (3) a window's target among the calibration agents of a window starting
    at ``s`` whose span ``[s - history, s + L)`` overlaps its frames. Empty: leak-free.
    """
    tr = ws.truth
    L = ws.inputs.target_sensor.shape[1] + int(ws.inputs.horizon)
    keys = tr.window_key
    out: list[str] = []
    # (1) consecutive windows of one target, sorted by start: any overlap shows in a consecutive pair
    tgt = np.char.add(np.char.add(tr.scene_id.astype(str), "\x00"), tr.target_id.astype(str))
    order = np.lexsort((tr.start, tgt))
    same = tgt[order][1:] == tgt[order][:-1]
    close = np.diff(tr.start[order]) < L
    for i in np.flatnonzero(same & close):
        out.append(f"windows {keys[order[i]]} and {keys[order[i + 1]]}: the same target, overlapping in time")
    # (2), (3): an agent's appearances in other windows' slots, against its own target windows
    slots = [(tr.context_id, 0, "context")]
    if history and tr.calib_id is not None:
        slots.append((tr.calib_id, history, "calibration"))
    for ids, before, what in slots:
        w, j = np.nonzero(ids != "")
        if w.size == 0:
            continue
        who = np.char.add(np.char.add(tr.scene_id[w].astype(str), "\x00"), ids[w, j].astype(str))
        codes, inv = np.unique(np.concatenate([who, tgt]), return_inverse=True)
        c_slot, c_tgt = inv[: who.size], inv[who.size:]
        span = np.int64(4 * (int(np.abs(tr.start).max()) + L + before + 1))
        key_slot = c_slot * span + (tr.start[w] + span // 2)
        srt = np.argsort(key_slot, kind="stable")
        ks = key_slot[srt]
        # slot window at s' overlaps the target window at s iff s - L < s' + L... i.e. s' in (s - L, s + L + before)
        lo = c_tgt * span + (tr.start - L + 1 + span // 2)
        hi = c_tgt * span + (tr.start + L + before - 1 + span // 2)
        left, right = np.searchsorted(ks, lo, "left"), np.searchsorted(ks, hi, "right")
        for i in np.flatnonzero(right > left):
            for m in srt[left[i]:right[i]]:
                if w[m] != i:
                    out.append(f"window {keys[i]}: its target is a {what} agent of window {keys[w[m]]}")
    return out
