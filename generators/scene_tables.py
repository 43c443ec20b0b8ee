"""One scene, recorded and annotated: the simulator's recording (its scene source), the camera
(a drawn or seeded pole, or a vehicle carrying it), boxes, visibility and sensor noise, as
schema tables (:func:`run_scene`)."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pyarrow as pa

from oostraj_bench.infra.names import synthetic_scene_id
from oostraj_bench.infra.errors import GenerationError, OostrajError
from oostraj_bench.data.float_grid import on_grid, round_to
from oostraj_bench.data.schema import table_from_columns


from oostraj_bench.generators.annotate import (CameraView, agents_columns, building_occlusion, ego_signals, ego_view,
                                              near_buildings, phone_carriers, project, sensor_readings, static_view,
                                              stored_buildings, tracks_columns, transformed)
from oostraj_bench.generators.camera_rig import CameraConfig, grid_junctions, junction_pole, with_rig
from oostraj_bench.generators.recorded import RecordedTracks
from oostraj_bench.generators.scene_draws import SceneDraw, scene_seed
from oostraj_bench.generators.visibility import visibility
from oostraj_bench.generators.task_config import GenerationConfig



def choose_ego(rec: RecordedTracks) -> int:
    """The carrier of an ego camera: of the vehicles recorded in at least 90% as many frames as
    the longest-recorded one, the one that travels farthest (lowest index on ties)."""
    n = len(rec.agent_id)
    frames = np.bincount(rec.row_agent, minlength=n)
    frames = np.where(rec.agent_type == "vehicle", frames, 0)
    if frames.max(initial=0) == 0:
        raise GenerationError("camera: no vehicle to mount an ego camera on")
    same = rec.row_agent[1:] == rec.row_agent[:-1]
    step = np.hypot(np.diff(rec.x), np.diff(rec.y)) * same
    path = np.bincount(rec.row_agent[1:], weights=step, minlength=n)
    path = np.where(frames >= 0.9 * frames.max(), path, -1.0)
    return int(np.argmax(path))


def carrier_index(rec: RecordedTracks, cam: CameraConfig, scene_id: str, seed: int) -> int:
    """The agent index of a moving camera's carrier: ``camera.carrier`` by id where set, else the
    source's own carrier (``rec.carrier``), else :func:`choose_ego`."""
    if cam.carrier:
        hit = np.flatnonzero(rec.agent_id == cam.carrier)
        if hit.size == 0:
            raise GenerationError(f"camera.carrier: no agent {cam.carrier!r} in scene {scene_id} (seed {seed}); "
                                  "the SUMO source adds 'veh:carrier' where sumo.carrier_s > 0")
        if rec.agent_type[hit[0]] != "vehicle":
            raise GenerationError(f"camera.carrier: agent {cam.carrier!r} of scene {scene_id} is a "
                                  f"{rec.agent_type[hit[0]]}, not a vehicle")
        return int(hit[0])
    return int(rec.carrier) if rec.carrier >= 0 else choose_ego(rec)


def ego_columns(rec: RecordedTracks, own: np.ndarray, cfg: GenerationConfig, seed: int, ego: int) -> dict[str, np.ndarray]:
    """The optional ``cameras`` columns of the carrier's own signals on its frames (the rows
    ``own`` (M,) of ``rec``): noisy GPS (the agents' model, a stream of its own), noisy odometry
    (speed, yaw rate) and the traffic-free plan of the task's ``t_pred`` frames made on each
    frame (:func:`generators.annotate.ego_signals`, :mod:`generators.ego_plan`)."""
    return ego_signals(rec, own, cfg.gps, cfg.odometry, cfg.step_s, cfg.windows.t_pred,
                       cfg.camera.ego_plan_accel_mps2, seed, ego)


def _drawn_pole(junctions: np.ndarray, cfg: GenerationConfig, draw: SceneDraw) -> np.ndarray:
    """The draw's pole (3,), once the scene's network (its ``junctions`` (J, 2), grid frame) is
    checked to be the grid the pole was drawn on."""
    want = grid_junctions(cfg.sumo.grid_number, cfg.sumo.grid_length)
    got = np.asarray(junctions, dtype=np.float64).reshape(-1, 2)
    if got.shape != want.shape or not np.allclose(got, want, atol=0.05):
        raise GenerationError(f"camera: the network's {len(got)} junctions are not the {len(want)} of the grid "
                              f"the pole was placed on (camera.placement = {cfg.camera.placement!r})")
    return np.asarray(draw.pole, dtype=np.float64)


def camera_view(rec: RecordedTracks, grid: np.ndarray, cfg: GenerationConfig, scene_id: str, seed: int,
                ego: int | None, draw: SceneDraw | None) -> CameraView:
    """The scene's camera on the rows it annotates (``rec`` in the scene's frame; ``grid`` (J, 2)
    the junctions in the grid's own frame). Static: the draw's pole where it has one, else a
    seeded junction corner (``default_rng(seed)``), moved by the draw's world transform. Moving:
    on agent ``ego``, else the carrier :func:`carrier_index` picks; with ``camera.ego_inputs``
    its own signals join the ``cameras`` columns (:func:`ego_columns`)."""
    cam = with_rig(cfg.camera, draw.rig if draw is not None else None)
    world = draw.world if draw is not None else None
    if cam.mode == "static":
        drawn = draw is not None and draw.pole is not None
        if drawn and draw.map_index >= 0:   # the map's network, as drawn on (the same netgenerate call)
            pole = np.asarray(draw.pole, dtype=np.float64)
        elif drawn:
            pole = _drawn_pole(grid, cfg, draw)
        else:
            pole = junction_pole(grid, cam, np.random.default_rng(seed))
        return static_view(len(rec.row_agent), pole if world is None else world.pose(pole), cam, scene_id)
    view = ego_view(rec, carrier_index(rec, cam, scene_id, seed) if ego is None else ego, cam, scene_id)
    if not cam.ego_inputs:
        return view
    return dataclasses.replace(view, cameras={**view.cameras, **ego_columns(rec, view.own, cfg, seed, view.carrier)})


def scene_tables(rec: RecordedTracks, cfg: GenerationConfig, scene_id: str, seed: int,
                 ego: int | None = None, draw: SceneDraw | None = None) -> dict[str, Any]:
    """Camera, buildings, boxes, visibility and sensor noise for one recorded scene
    (the steps of :mod:`generators.annotate`).

    Returns schema columns for ``agents``, ``tracks`` and ``cameras``, and ``buildings`` (B, 5).
    With an ego camera the carrier vehicle (``ego``, or :func:`carrier_index`) leaves the agents,
    and the scene is cut to the frames it is recorded in. ``draw``: the scene's pole (grid frame)
    and world transform, where the task draws them up front; every position, heading and the
    camera are then in the transformed frame (boxes do not change). On the exact grid
    (``task.float_grid_exact``) the boxes are those of the camera as stored (K, R and t on the
    grid), projected in a fixed order of operations.
    """
    grid = rec.junctions
    world = draw.world if draw is not None else None
    if world is not None:
        rec = transformed(rec, world)
    view = camera_view(rec, grid, cfg, scene_id, seed, ego, draw)
    rows, cam = view.rows, cfg.camera
    if cfg.task.float_grid_exact:   # the boxes of the camera as stored, in a fixed order of operations
        K, R, t = round_to(view.K, "px"), round_to(view.R, "rotation"), round_to(view.t, "m")
        corners, box, depth = project(rec, rows, K, R, t, fixed_order=True)
    else:
        corners, box, depth = project(rec, rows, view.K, view.R, view.t)
    buildings, blocked = building_occlusion(grid if world is not None else rec.junctions, corners, box, view.centre,
                                            cfg.buildings, seed, pole=cam.mode == "static", world=world)
    frame = rec.row_frame[rows]
    in_image, visible, occ = visibility(box, depth, frame, cam.width, cam.height, cfg.visibility, blocked)
    tt = frame.astype(np.float64) * cfg.step_s
    xy = np.stack([rec.x[rows], rec.y[rows]], axis=-1)
    carries = phone_carriers(rec.agent_type, cfg.gps.phone_share, seed)
    sensor, nearest = sensor_readings(rec.row_agent[rows], tt, xy, cfg.sensor, cfg.gps, cfg.odometry, seed,
                                      near_buildings(buildings, cfg.gps.multipath_near_m, world), carries)
    return {"agents": agents_columns(rec, rows, scene_id, view.carrier, keep_absent=cam.mode == "static"),
            "tracks": tracks_columns(rec, rows, scene_id, tt, sensor, nearest, box, in_image, visible, occ, blocked),
            "cameras": view.cameras, "buildings": stored_buildings(buildings, world)}


def scene_draw(cfg: GenerationConfig, index: int) -> SceneDraw:
    """Scene ``index``'s draw: from ``cfg.scenes`` where :func:`generate` made them, else the v1
    draw (the task seed's simulator seed, the camera drawn by the scene)."""
    if cfg.scenes:
        return cfg.scenes[index]
    return SceneDraw(index, "", scene_seed(cfg.task.seed, index))


def run_scene(cfg: GenerationConfig, index: int) -> tuple[dict[str, pa.Table], list[list[float]], str]:
    """Simulate and annotate scene ``index``; returns its tables, its buildings and the simulator's version."""
    draw = scene_draw(cfg, index)
    seed = draw.sim_seed
    scene_id = synthetic_scene_id(index)
    scene_cfg = dataclasses.replace(cfg.scene, **draw.network) if draw.network else cfg.scene
    try:
        rec = cfg.source.record(scene_cfg, seed, scene_id)
    except OostrajError as exc:
        raise GenerationError(f"scene {scene_id} (seed {seed}): {exc}") from None
    grid = cfg.task.float_grid
    cols = scene_tables(rec.on_grid(exact=cfg.task.float_grid_exact) if grid else rec, cfg, scene_id, seed, draw=draw)
    tables = {k: table_from_columns(k, on_grid(k, cols[k]) if grid else cols[k]) for k in ("agents", "tracks", "cameras")}
    buildings = round_to(cols["buildings"], "m") if grid else cols["buildings"]
    return tables, buildings.tolist(), rec.sumo_version
