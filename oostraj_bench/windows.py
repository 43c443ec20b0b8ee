"""Windows: (scene, start frame, target agent) cut from a dataset, as model ``Inputs`` and ``Truth``.

A window observes frames ``[s, s + t_obs)`` and predicts ``[s + t_obs, s + t_obs + t_pred)``.
An eligible target exists for the whole window, stays in front of the camera with its box centre
inside the extended image plane (x in [-W, 2W], y in [-H, 2H]) and, under the ``out-of-sight``
protocol, is not visible in any observation frame; under the ``masked`` protocol (the paper's,
on Vi-Fi and JRDB) it is visible throughout the observation and masked: the model sees only its
sensor track, as for any out-of-sight target. Context agents are visible (both modalities)
throughout the observation. Target and context choices are seeded and deterministic.

``Inputs`` carries nothing of the target's truth: no boxes, no world track, no camera. The
harness keeps ``Truth`` separately.
"""

from __future__ import annotations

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


@dataclass(frozen=True)
class WindowSpec:
    """How windows are cut. Frames are counted at the dataset's rate.

    ``max_targets_per_start`` = 0 keeps every eligible target of a start frame; a positive value
    keeps a seeded choice of at most that many.
    """

    t_obs: int = 100
    t_pred: int = 100
    stride: int = 50
    max_context: int = 8
    min_context: int = 2
    max_targets_per_start: int = 0
    protocol: str = "out-of-sight"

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


@dataclass
class Inputs:
    """What a model may see, batched (B windows, N context slots). Float arrays are float32.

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
        scene_id, start, target_id: (B,) bookkeeping ids of each window.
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
    scene_id: np.ndarray
    start: np.ndarray
    target_id: np.ndarray

    def __len__(self) -> int:
        return int(self.target_sensor.shape[0])

    @property
    def window_id(self) -> np.ndarray:
        """(B,) ``"scene:start:target"`` keys, unique within a task split."""
        return window_ids(self.scene_id, self.start, self.target_id)


@dataclass
class Truth:
    """What the harness holds back: the target's truth and the labels used for strata.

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
    """

    box_obs: np.ndarray
    box_future: np.ndarray
    world_obs: np.ndarray
    world_future: np.ndarray
    camera_P: np.ndarray | None
    reason: np.ndarray
    noise_rms: np.ndarray


@dataclass
class WindowSet:
    """Windows with their truth: what ``fit`` receives, and what the harness scores against."""

    inputs: Inputs
    truth: Truth

    def __len__(self) -> int:
        return len(self.inputs)

    def subset(self, idx: np.ndarray) -> "WindowSet":
        """The windows at integer or boolean index ``idx``."""
        return WindowSet(_take(self.inputs, idx), _take(self.truth, idx))


def window_ids(scene_id: np.ndarray, start: np.ndarray, target_id: np.ndarray) -> np.ndarray:
    """(B,) string keys ``"scene:start:target"``."""
    return np.array([f"{a}:{int(b)}:{c}" for a, b, c in zip(scene_id, start, target_id)], dtype=object)


def _take(obj, idx):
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


def _scene_cameras(ds: Dataset, scene_id: str, frame0: int, n_frames: int) -> np.ndarray | None:
    """(F, 3, 4) projection matrices of a scene's frames, or None where the camera is unknown."""
    if ds.cameras is None:
        return None
    cams = ds.cameras.filter(pc.equal(ds.cameras.column("scene_id"), scene_id))
    if cams.num_rows == 0:
        return None
    fx, fy, cx, cy = (_col(cams, c, np.float64) for c in ("fx", "fy", "cx", "cy"))
    K = np.zeros((cams.num_rows, 3, 3))
    K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2], K[:, 2, 2] = fx, fy, cx, cy, 1.0
    R = np.stack([_col(cams, c, np.float64) for c in CAMERA_ROTATION], axis=-1).reshape(-1, 3, 3)
    t = np.stack([_col(cams, c, np.float64) for c in ("t1", "t2", "t3")], axis=-1)
    P = (K @ np.concatenate([R, t[:, :, None]], axis=2)).astype(np.float32)
    frames = _col(cams, "frame", np.int64)
    if len(frames) == 1 and frames[0] == -1:
        return np.broadcast_to(P[0], (n_frames, 3, 4))
    out = np.full((n_frames, 3, 4), np.nan, np.float32)
    sel = (frames >= frame0) & (frames < frame0 + n_frames)
    out[frames[sel] - frame0] = P[sel]
    return out


def image_size(ds: Dataset) -> tuple[int, int]:
    """(width, height) pixels of the dataset's images, from ``dataset.json`` ``extra.image_size``."""
    size = ds.meta.extra.get("image_size")
    if not (isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) and v > 0 for v in size)):
        raise DataError(f"{ds.path or 'dataset'}/dataset.json: extra.image_size: expected [width, height] in pixels, got {size!r}")
    return int(size[0]), int(size[1])


def _reasons(sc: _Scene, a: int, s: int, t_obs: int, max_occlusion: float) -> str:
    inimg = sc.in_image[a, s:s + t_obs]
    occ = np.nan_to_num(sc.occlusion[a, s:s + t_obs], nan=0.0)
    hidden = inimg & (occ >= max_occlusion)
    by_building = np.zeros_like(hidden)
    if sc.occlusion_building is not None:
        # The buildings' share of the occlusion decides: they hide at least half of what is hidden.
        bld = np.nan_to_num(sc.occlusion_building[a, s:s + t_obs], nan=0.0)
        by_building = hidden & (bld >= 0.5 * occ)
    counts = {
        "fov": int((~inimg).sum()),
        "occlusion": int((hidden & ~by_building).sum()),
        "building": int(by_building.sum()),
        "range": int((inimg & (occ < max_occlusion)).sum()),
    }
    return max(counts, key=lambda k: (counts[k], k == "fov"))


def build_windows(ds: Dataset, split: str, spec: WindowSpec, seed: int) -> WindowSet:
    """Cut the windows of ``split`` (train/val/test) from ``ds``.

    Deterministic in ``seed``: the same dataset, spec and seed give the same windows in the
    same order (scenes in split order, then start frame, then target id).
    """
    if split not in ds.meta.splits:
        raise DataError(f"dataset.json: splits: no split {split!r}")
    W, H = image_size(ds)
    max_occ = float(ds.meta.config.get("visibility", {}).get("max_occlusion", 0.5))
    T, Tp, N = spec.t_obs, spec.t_pred, spec.max_context
    L = T + Tp
    parts: list[dict[str, list]] = []
    for k, scene_id, sc in dense_scenes(ds, ds.meta.splits[split], L):
        A, F = sc.exists.shape
        P = _scene_cameras(ds, scene_id, sc.frame0, F)
        starts = np.arange(0, F - L + 1, spec.stride)
        centre = box_centers(sc.box)
        with np.errstate(invalid="ignore"):
            plane = (
                np.isfinite(sc.box).all(axis=-1)
                & (centre[..., 0] >= -W) & (centre[..., 0] <= 2 * W)
                & (centre[..., 1] >= -H) & (centre[..., 1] <= 2 * H)
            )
        ctx_ok = _window_all(sc.exists & sc.visible & np.isfinite(sc.sensor).all(-1), starts, T)
        eligible = _window_all(sc.exists & plane, starts, L)
        if spec.protocol == "masked":
            eligible &= ctx_ok
        else:
            eligible &= _window_none(sc.visible, starts, T)
        out: dict[str, list] = {n: [] for n in (
            "ts", "tn", "tt", "cs", "cb", "cm", "ct", "sid", "st", "tid", "bo", "bf", "wo", "wf", "P", "rs", "nr")}
        for si, s in enumerate(starts):
            targets = np.flatnonzero(eligible[:, si])
            if targets.size == 0:
                continue
            rng = np.random.default_rng([seed, k, int(s)])
            if spec.max_targets_per_start and targets.size > spec.max_targets_per_start:
                targets = np.sort(rng.choice(targets, spec.max_targets_per_start, replace=False))
            cands = np.flatnonzero(ctx_ok[:, si])
            for a in targets:
                c = cands[cands != a]
                if c.size < spec.min_context:
                    continue
                if c.size > N:
                    c = np.sort(rng.choice(c, N, replace=False))
                cs = np.zeros((N, T, 2), np.float32)
                cb = np.zeros((N, T, 4), np.float32)
                cm = np.zeros(N, bool)
                ct = np.full(N, "", dtype=object)
                cs[: c.size] = sc.sensor[c, s:s + T]
                cb[: c.size] = sc.box[c, s:s + T]
                cm[: c.size] = True
                ct[: c.size] = sc.agent_types[c]
                o = out
                o["ts"].append(sc.sensor[a, s:s + T])
                o["tn"].append(sc.nearest[a, s:s + T])
                o["tt"].append(sc.agent_types[a])
                o["cs"].append(cs); o["cb"].append(cb); o["cm"].append(cm); o["ct"].append(ct)
                o["sid"].append(scene_id); o["st"].append(int(s) + sc.frame0); o["tid"].append(sc.agent_ids[a])
                o["bo"].append(sc.box[a, s:s + T]); o["bf"].append(sc.box[a, s + T:s + L])
                o["wo"].append(sc.world[a, s:s + T]); o["wf"].append(sc.world[a, s + T:s + L])
                o["P"].append(None if P is None else P[s:s + L])
                o["rs"].append("masked" if spec.protocol == "masked" else _reasons(sc, a, s, T, max_occ))
                err = sc.sensor[a, s:s + T] - sc.world[a, s:s + T]
                o["nr"].append(float(np.sqrt(np.mean(np.sum(err * err, axis=-1)))))
        parts.append(out)
    return _assemble(parts, spec, W, H, 1.0 / ds.meta.hz)


def _assemble(parts: list[dict[str, list]], spec: WindowSpec, W: int, H: int, dt: float) -> WindowSet:
    T, Tp, N = spec.t_obs, spec.t_pred, spec.max_context

    def cat(key, shape, dtype):
        rows = [r for p in parts for r in p[key]]
        if not rows:
            return np.zeros((0,) + shape, dtype)
        return np.stack(rows).astype(dtype, copy=False)

    def strs(key):
        return np.array([r for p in parts for r in p[key]], dtype=object)

    Ps = [r for p in parts for r in p["P"]]
    camera_P = None
    if Ps and all(x is not None for x in Ps):
        camera_P = np.stack(Ps).astype(np.float32)
    inputs = Inputs(
        target_sensor=cat("ts", (T, 2), np.float32),
        target_sensor_nearest=cat("tn", (T, 2), np.float32),
        target_type=strs("tt"),
        context_sensor=cat("cs", (N, T, 2), np.float32),
        context_box=cat("cb", (N, T, 4), np.float32),
        context_mask=cat("cm", (N,), bool),
        context_type=cat("ct", (N,), object),
        dt=float(dt),
        horizon=Tp,
        image_size=(W, H),
        scene_id=strs("sid"),
        start=np.array([r for p in parts for r in p["st"]], dtype=np.int64),
        target_id=strs("tid"),
    )
    truth = Truth(
        box_obs=cat("bo", (T, 4), np.float32),
        box_future=cat("bf", (Tp, 4), np.float32),
        world_obs=cat("wo", (T, 2), np.float32),
        world_future=cat("wf", (Tp, 2), np.float32),
        camera_P=camera_P,
        reason=strs("rs"),
        noise_rms=np.array([r for p in parts for r in p["nr"]], dtype=np.float64),
    )
    return WindowSet(inputs, truth)
