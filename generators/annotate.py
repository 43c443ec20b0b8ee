"""The steps that turn one recorded scene into its tables, in the order
:func:`generators.scene_tables.scene_tables` runs them:

1. the world frame (:func:`transformed`, where the task draws a transform per scene);
2. the camera on every row it sees (:func:`static_view`, :func:`ego_view`): the rows, the pose
   per row and the ``cameras`` columns (:func:`cameras_columns`);
3. the 3D boxes projected into the image (:func:`project`);
4. the buildings and how much of each box they hide (:func:`building_occlusion`);
5. visibility (:func:`generators.visibility.visibility`);
6. sensor noise per agent (:func:`sensor_readings`);
7. the carrier's own signals (:func:`ego_signals`, ego inputs only);
8. the table columns (:func:`tracks_columns`, :func:`agents_columns`).

Each step draws from a random stream of its own (a generator seeded from the scene seed and a tag),
so that no step's draws depend on another's. Units: metres, seconds, radians, pixels.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable

import numpy as np

from oostraj_bench.geometry.camera import box_corners, project_boxes
from oostraj_bench.geometry.noise import (GpsNoiseConfig, OdometryNoiseConfig, shared_gps_field, simulate_ego_odometry,
                                          simulate_gps, simulate_odometry)
from oostraj_bench.data.schema import cameras_columns

from oostraj_bench.generators.buildings import (BuildingsConfig, blocked_fraction, distance_to_buildings, drop_containing,
                                  place_buildings)
from oostraj_bench.generators.camera_rig import CameraConfig, ego_poses, pole_camera
from oostraj_bench.generators.ego_plan import plans as ego_plans, true_odometry
from oostraj_bench.generators.recorded import RecordedTracks
from oostraj_bench.generators.scene_draws import WorldTransform

#: Seed-sequence tags of the per-scene streams, next to the scene seed: ``default_rng([seed, tag])``
#: (the agents' sensor noise uses ``[seed, agent index]``; the static pole draws from ``default_rng(seed)``).
BUILDINGS_STREAM = 1
EGO_GPS_STREAM = 3
EGO_ODOMETRY_STREAM = 4
SHARED_GPS_STREAM = 5
PHONE_STREAM = 6


@dataclass(frozen=True)
class CameraView:
    """The camera on the rows of a recorded scene it annotates.

    Attributes:
        rows: (M,) int indices into the scene's rows: every row for a static camera; for a moving
            one, the other agents' rows on the carrier's frames.
        R: world-to-camera rotation, (3, 3) for one camera or (M, 3, 3) per row.
        t: world-to-camera translation (metres), (3,) or (M, 3).
        centre: the camera centre (metres), (3,) or (M, 3).
        cameras: the schema columns of ``cameras.parquet`` (one row, frame -1, for a static camera;
            one row per carrier frame for a moving one).
        carrier: the carrier's agent index (-1 for a static camera).
        own: (M_all,) bool, the carrier's rows of the scene (None for a static camera).
        K: the intrinsics (3, 3) px of the scene's camera.
    """

    rows: np.ndarray
    R: np.ndarray
    t: np.ndarray
    centre: np.ndarray
    cameras: dict[str, np.ndarray]
    carrier: int = -1
    own: np.ndarray | None = None
    K: np.ndarray | None = None


def transformed(rec: RecordedTracks, world: WorldTransform) -> RecordedTracks:
    """``rec`` with every position (M,), heading (M,) and junction (J, 2) in ``world``'s frame."""
    x, y = world.xy(rec.x, rec.y)
    jx, jy = world.xy(rec.junctions[:, 0], rec.junctions[:, 1])
    ahead = rec.carrier_path_ahead
    if ahead is not None:
        ax, ay = world.xy(ahead[:, 0], ahead[:, 1])
        ahead = np.stack([ax, ay], axis=-1).reshape(-1, 2)
    return dataclasses.replace(rec, x=x, y=y, heading=world.heading(rec.heading),
                               junctions=np.stack([jx, jy], axis=-1).reshape(-1, 2), carrier_path_ahead=ahead)


def static_view(n_rows: int, pose: np.ndarray, cam: CameraConfig, scene_id: str) -> CameraView:
    """A pole camera at ``pose`` ``(x, y, yaw)`` (3,) (metres, radians, the scene's frame) on all
    ``n_rows`` rows of the scene."""
    c = pole_camera(pose, cam)
    cameras = cameras_columns(scene_id, np.array([-1]), c.K, c.R[None], c.t[None], c.width, c.height)
    return CameraView(rows=np.arange(n_rows), R=c.R, t=c.t, centre=c.center, cameras=cameras, K=c.K)


def ego_view(rec: RecordedTracks, carrier: int, cam: CameraConfig, scene_id: str) -> CameraView:
    """A camera on agent ``carrier``: one pose per frame it is recorded in, on the other agents'
    rows of those frames (the scene is cut to them)."""
    own = rec.row_agent == carrier
    frames = rec.row_frame[own]
    Re, te = ego_poses(rec.x[own], rec.y[own], rec.heading[own], cam)
    slot = np.full(rec.n_frames, -1)
    slot[frames] = np.arange(len(frames))
    rows = np.flatnonzero(~own & (slot[rec.row_frame] >= 0))
    R, t = Re[slot[rec.row_frame[rows]]], te[slot[rec.row_frame[rows]]]
    cameras = cameras_columns(scene_id, frames, cam.K, Re, te, cam.width, cam.height)
    return CameraView(rows=rows, R=R, t=t, centre=-np.einsum("mji,mj->mi", R, t), cameras=cameras,
                      carrier=carrier, own=own, K=cam.K)


def project(rec: RecordedTracks, rows: np.ndarray, K: np.ndarray, R: np.ndarray,
            t: np.ndarray, fixed_order: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 3D boxes of ``rows`` (M,) and their projections: corners (M, 8, 3) metres, image boxes
    ``[x_min, y_min, w, h]`` (M, 4) px (NaN where a corner is behind the camera) and the depth (M,)
    metres of each footprint centre (:func:`oostraj_bench.geometry.camera.project_boxes`, with its
    ``fixed_order``)."""
    a = rec.row_agent[rows]
    corners = box_corners(rec.x[rows], rec.y[rows], rec.heading[rows], rec.length[a], rec.width[a], rec.height[a])
    box, depth = project_boxes(corners, K, R, t, fixed_order=fixed_order)
    return corners, box, depth


def building_occlusion(junctions: np.ndarray, corners: np.ndarray, box: np.ndarray, centre: np.ndarray,
                       cfg: BuildingsConfig, seed: int, pole: bool,
                       world: WorldTransform | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """The scene's buildings (B, 5) on the blocks between ``junctions`` (J, 2) metres, from a stream
    of their own, and the fraction (M,) of each box (``corners`` (M, 8, 3)) they hide from the
    camera at ``centre`` ((3,), or (M, 3) per row); 0 where the box is not in front of the camera
    (``box`` (M, 4) NaN). ``pole``: a static camera, whose corner is kept open (a building on it
    is dropped). None and no buildings where they are disabled.

    ``world``: the scene's world transform, where ``corners`` and ``centre`` are in its frame and
    ``junctions`` in the grid's: the buildings stand (and are returned) in the grid's frame, and
    the sight lines are moved back into it to be tested (a rigid motion keeps every crossing)."""
    if not cfg.enabled:
        return np.zeros((0, 5)), None
    buildings = place_buildings(junctions, cfg, np.random.default_rng([seed, BUILDINGS_STREAM]))
    if world is not None:
        corners, centre = world.inverse_points(corners), world.inverse_points(centre)
    if pole:
        buildings = drop_containing(buildings, centre[:2])
    ok = np.isfinite(box).all(axis=1)
    points = np.concatenate([corners, corners.mean(axis=1, keepdims=True)], axis=1)   # (M, 9, 3)
    blocked = np.zeros(len(box))
    org = centre if centre.ndim == 1 else centre[ok]
    blocked[ok] = blocked_fraction(org, points[ok], buildings)
    return buildings, blocked


def stored_buildings(buildings: np.ndarray, world: WorldTransform | None) -> np.ndarray:
    """The buildings as ``dataset.json`` stores them: (B, 5) ``[x_min, y_min, x_max, y_max,
    height]`` boxes in the grid's frame without a world transform; with one, their footprints in
    the scene's frame, (B, 9) ``[x1, y1, x2, y2, x3, y3, x4, y4, height]`` (corners counter-clockwise)."""
    if world is None or not len(buildings):
        return buildings
    b = np.asarray(buildings, np.float64)
    xs = b[:, [0, 2, 2, 0]]
    ys = b[:, [1, 1, 3, 3]]
    x, y = world.xy(xs, ys)
    return np.concatenate([np.stack([x, y], axis=-1).reshape(len(b), 8), b[:, 4:5]], axis=1)


def near_buildings(buildings: np.ndarray, within_m: float,
                   world: WorldTransform | None = None) -> Callable[[np.ndarray], np.ndarray] | None:
    """The test "within ``within_m`` metres of one of ``buildings`` (B, 5, the grid's frame)" on
    positions (N, 2) -> (N,) bool, as :func:`oostraj_bench.geometry.noise.simulate_gps` takes it
    (positions in ``world``'s frame where given); None without buildings or
    multipath (``within_m`` = 0)."""
    if not len(buildings) or within_m <= 0:
        return None
    if world is None:
        return lambda p: distance_to_buildings(p, buildings) <= within_m
    return lambda p: distance_to_buildings(world.inverse_points(p), buildings) <= within_m


def phone_carriers(agent_type: np.ndarray, share: float, seed: int) -> np.ndarray:
    """(A,) bool: which of a scene's agents (their types (A,)) carry a receiver: every vehicle, and
    a seeded ``share`` of the pedestrians (one uniform draw per agent index, a stream of its own)."""
    if share >= 1.0:
        return np.ones(len(agent_type), bool)
    u = np.random.default_rng([seed, PHONE_STREAM]).random(len(agent_type))
    return (np.asarray(agent_type) != "pedestrian") | (u < share)


def sensor_readings(agent: np.ndarray, tt: np.ndarray, xy: np.ndarray, sensor: str, gps: GpsNoiseConfig,
                    odometry: OdometryNoiseConfig, seed: int,
                    near: Callable[[np.ndarray], np.ndarray] | None,
                    carries: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Each agent's noisy sensor track on its rows: ``agent`` (M,) agent indices (rows sorted by
    agent, then frame), ``tt`` (M,) seconds, ``xy`` (M, 2) true positions (metres). Returns the
    reading (M, 2) and its nearest-fix resampling (M, 2) (both the track itself for odometry,
    which reports at the frame rate). One stream per agent (``default_rng([seed, agent])``); GPS
    fixes where ``near`` (:func:`near_buildings`) holds get multipath outliers; the scene's shared
    GPS error (a stream of its own) is added to every fix. ``carries`` (A,) bool by agent index
    (:func:`phone_carriers`): an agent without a receiver reads NaN (GPS only)."""
    out = np.empty((len(agent), 2))
    nearest = np.empty((len(agent), 2))
    bounds = np.flatnonzero(np.diff(agent)) + 1
    starts = np.concatenate([[0], bounds])
    ends = np.concatenate([bounds, [len(agent)]])
    shared = None
    if sensor == "gps" and len(tt):
        shared = shared_gps_field(gps, float(tt.min()), float(tt.max()),
                                  np.random.default_rng([seed, SHARED_GPS_STREAM]))
    for i0, i1 in zip(starts, ends):  # one noise draw per agent
        if i1 <= i0:
            continue
        if sensor == "gps" and carries is not None and not carries[int(agent[i0])]:
            out[i0:i1] = nearest[i0:i1] = np.nan
            continue
        agent_rng = np.random.default_rng([seed, int(agent[i0])])
        if sensor == "gps":
            out[i0:i1], nearest[i0:i1] = simulate_gps(tt[i0:i1], xy[i0:i1], gps, agent_rng, near, shared)
        else:
            out[i0:i1] = nearest[i0:i1] = simulate_odometry(tt[i0:i1], xy[i0:i1], odometry, agent_rng)
    return out, nearest


def ego_signals(rec: RecordedTracks, own: np.ndarray, gps: GpsNoiseConfig, odometry: OdometryNoiseConfig,
                dt: float, t_pred: int, accel_mps2: float, seed: int, ego: int) -> dict[str, np.ndarray]:
    """The carrier's own signals on its frames (its rows ``own`` (M,) of ``rec``, frame period
    ``dt`` s): noisy GPS (F, 2) metres (the agents' model, a stream of its own), noisy odometry
    speed (F,) m/s and yaw rate (F,) rad/s, and the traffic-free plan (F, 4 * t_pred) of the next
    ``t_pred`` frames made on each frame, accelerating at ``accel_mps2`` (:mod:`generators.ego_plan`)."""
    x, y, heading = rec.x[own], rec.y[own], rec.heading[own]
    frames = rec.row_frame[own]
    tt = frames.astype(np.float64) * dt
    fix, _ = simulate_gps(tt, np.stack([x, y], axis=-1), gps, np.random.default_rng([seed, EGO_GPS_STREAM, ego]))
    speed, yaw_rate = true_odometry(x, y, heading, dt)
    odo = simulate_ego_odometry(speed, yaw_rate, dt, odometry,
                                np.random.default_rng([seed, EGO_ODOMETRY_STREAM, ego]))
    desired = None
    if rec.carrier_desired_speed is not None:
        desired = np.asarray(rec.carrier_desired_speed, np.float64)[frames]
    plan = ego_plans(x, y, heading, speed, desired, rec.carrier_path_ahead, t_pred, dt, accel_mps2)
    return {"ego_sensor_x": fix[:, 0], "ego_sensor_y": fix[:, 1], "ego_speed": odo[:, 0], "ego_yaw_rate": odo[:, 1],
            "ego_plan": plan.reshape(len(x), -1).astype(np.float32)}


def tracks_columns(rec: RecordedTracks, rows: np.ndarray, scene_id: str, tt: np.ndarray, sensor: np.ndarray,
                   nearest: np.ndarray, box: np.ndarray, in_image: np.ndarray, visible: np.ndarray,
                   occlusion: np.ndarray, blocked: np.ndarray | None) -> dict[str, np.ndarray]:
    """Schema columns of ``tracks.parquet`` for ``rows`` (M,) of ``rec``: times ``tt`` (M,) s, the
    sensor reading and its nearest-fix resampling (M, 2) metres, the image box (M, 4) px,
    visibility flags (M,) and occlusion (M,); ``occlusion_building`` (float32, NaN out of the
    image) where buildings are enabled (``blocked`` (M,) not None)."""
    a = rec.row_agent[rows]
    tracks = {
        "scene_id": np.full(len(a), scene_id, dtype=object), "agent_id": rec.agent_id[a], "frame": rec.row_frame[rows],
        "t": tt, "world_x": rec.x[rows], "world_y": rec.y[rows], "heading": rec.heading[rows],
        "sensor_x": sensor[:, 0], "sensor_y": sensor[:, 1],
        "sensor_nearest_x": nearest[:, 0], "sensor_nearest_y": nearest[:, 1],
        "box_x": box[:, 0], "box_y": box[:, 1], "box_w": box[:, 2], "box_h": box[:, 3],
        "visible": visible, "in_image": in_image, "occlusion": occlusion,
    }
    if blocked is not None:
        tracks["occlusion_building"] = np.where(in_image, blocked, np.nan).astype(np.float32)
    return tracks


def agents_columns(rec: RecordedTracks, rows: np.ndarray, scene_id: str, carrier: int,
                   keep_absent: bool) -> dict[str, np.ndarray]:
    """Schema columns of ``agents.parquet``: every agent of ``rec`` but the carrier (agent index,
    -1 for none), and only those with a row among ``rows`` (M,) unless ``keep_absent`` (a static
    camera keeps every recorded agent)."""
    keep = np.zeros(len(rec.agent_id), bool)
    keep[rec.row_agent[rows]] = True
    keep |= keep_absent
    if carrier >= 0:
        keep[carrier] = False
    return {"scene_id": np.full(int(keep.sum()), scene_id, dtype=object), "agent_id": rec.agent_id[keep],
            "type": rec.agent_type[keep], "length": rec.length[keep], "width": rec.width[keep],
            "height": rec.height[keep]}
