"""Dense scenes: a scene's Parquet rows as (agent, frame) arrays, with its cameras and the camera
vehicle's signals per frame, built once per scene for the window cutter
(:mod:`~oostraj_bench.data.windows`) and the exporters."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from oostraj_bench.data.schema import CAMERA_ROTATION
from oostraj_bench.data.storage import Dataset
from oostraj_bench.geometry.camera import intrinsics_matrix
from oostraj_bench.infra.errors import DataError


@dataclass
class SceneEgo:
    """A moving camera's carrier signals on a scene's frames (NaN where absent)."""

    sensor: np.ndarray     # (F, 2) m
    odometry: np.ndarray   # (F, 2) m/s, rad/s
    plan: np.ndarray       # (F, T_plan, 3) forward m, left m, heading change rad


@dataclass
class DenseScene:
    """One scene as dense arrays over its A agents (sorted by id) and F frames (from ``frame0``),
    with its camera on each frame where the dataset knows it (``camera_P``, ``camera_centre``:
    None otherwise) and the camera vehicle's signals where the dataset carries them (``ego``)."""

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
    camera_P: np.ndarray | None = None       # (F, 3, 4) float32 projection matrices (NaN where unknown)
    camera_centre: np.ndarray | None = None  # (F, 3) m, the camera's centre (NaN where unknown)
    ego: SceneEgo | None = None
    camera_K: np.ndarray | None = None       # (F, 3, 3) float32 intrinsics (NaN where unknown)

    @property
    def n_frames(self) -> int:
        """F, the scene's frames."""
        return self.exists.shape[1]


def _col(table: pa.Table, name: str, dtype=None) -> np.ndarray:
    a = table.column(name).to_numpy(zero_copy_only=False)
    return a if dtype is None else a.astype(dtype, copy=False)


def _dense_scene(scene_id: str, tracks: pa.Table, agents: pa.Table) -> DenseScene:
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
    return DenseScene(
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
    least ``min_frames`` frames, as dense (agent, frame) arrays (:class:`DenseScene`)."""
    scene_col = ds.tracks.column("scene_id")
    for k, scene_id in enumerate(scene_ids):
        tr = ds.tracks.filter(pc.equal(scene_col, scene_id))
        if tr.num_rows == 0:
            continue
        sc = _dense_scene(scene_id, tr, ds.agents)
        if sc.n_frames >= min_frames:
            yield k, scene_id, with_cameras(sc, _camera_rows(ds, scene_id))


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


def _intrinsics(cams: pa.Table) -> np.ndarray:
    """(C, 3, 3) float64 intrinsics of the camera rows."""
    return intrinsics_matrix(*(_col(cams, c, np.float64) for c in ("fx", "fy", "cx", "cy")))


def _projections(cams: pa.Table, frame0: int, n_frames: int) -> np.ndarray:
    """(F, 3, 4) float32 projection matrices of a scene's frames from its camera rows."""
    K = _intrinsics(cams)
    R, t = _pose(cams)
    P = (K @ np.concatenate([R, t[:, :, None]], axis=2)).astype(np.float32)
    return _per_frame(cams, P, frame0, n_frames, np.nan)


def _centres(cams: pa.Table, frame0: int, n_frames: int) -> np.ndarray:
    """(F, 3) the camera's centre on the scene's frames, metres (NaN where unknown)."""
    R, t = _pose(cams)
    return _per_frame(cams, -np.einsum("cji,cj->ci", R, t), frame0, n_frames, np.nan)


def _ego(cams: pa.Table, scene_id: str, frame0: int, n_frames: int) -> SceneEgo | None:
    """The carrier's signals of a scene (the optional ``ego_*`` cameras columns), or None where
    the dataset has none."""
    if "ego_plan" not in cams.column_names:
        return None
    plan_col = cams.column("ego_plan").combine_chunks()
    lengths = pc.list_value_length(plan_col).to_numpy(zero_copy_only=False)
    if len(lengths) == 0 or (lengths != lengths[0]).any() or lengths[0] % 3:
        raise DataError(f"cameras.parquet: scene {scene_id!r}: column 'ego_plan': expected lists of one length, "
                        "a multiple of 3 (forward, left, heading change per planned frame)")
    plan = plan_col.flatten().to_numpy(zero_copy_only=False).astype(np.float32).reshape(len(lengths), -1, 3)
    sensor = np.stack([_col(cams, "ego_sensor_x", np.float32), _col(cams, "ego_sensor_y", np.float32)], axis=-1)
    odo = np.stack([_col(cams, "ego_speed", np.float32), _col(cams, "ego_yaw_rate", np.float32)], axis=-1)
    return SceneEgo(*(_per_frame(cams, v, frame0, n_frames, np.nan) for v in (sensor, odo, plan)))


def with_cameras(sc: DenseScene, cams: pa.Table | None) -> DenseScene:
    """``sc`` with its camera arrays and ego signals from its ``cameras`` rows ``cams`` (None: the
    camera is unknown, and so are they)."""
    if cams is None:
        return sc
    F = sc.n_frames
    sc.camera_P = _projections(cams, sc.frame0, F)
    sc.camera_K = _per_frame(cams, _intrinsics(cams).astype(np.float32), sc.frame0, F, np.nan)
    sc.camera_centre = _centres(cams, sc.frame0, F)
    sc.ego = _ego(cams, sc.scene_id, sc.frame0, F)
    return sc


def has_ego_inputs(ds: Dataset) -> bool:
    """Whether the dataset's cameras carry the carrier's own signals (``ego_*`` columns)."""
    return ds.cameras is not None and "ego_plan" in ds.cameras.column_names

