"""The generation pipeline: scenes -> camera, visibility, sensor noise -> one dataset on disk.

Each scene is an independent simulation with its own seed, recorded by the task's scene source
(:mod:`generators.sources`: SUMO, highway-env), so scenes of different splits never share frames;
:func:`scene_tables` annotates it through the steps of :mod:`generators.annotate`. Scenes run in
worker processes (libsumo allows one simulation per process) and are assembled in scene order,
so the dataset's bytes do not depend on the number of workers.
The dataset directory is written atomically: a failed run leaves nothing behind.

Faults: one ``generate`` at a time writes a given ``out`` (an exclusive lock beside it); worker
processes die with the process that started them (kill -9 included), SIGTERM unwinds through
the normal cleanup, and every temporary is named after its owner's pid, so that what a killed
run could not remove is swept by the next one.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import multiprocessing as mp
import os
import shutil
import signal
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from oostraj_bench.infra.provenance import created_with
from oostraj_bench.geometry.camera_separation import closest
from oostraj_bench.infra.config import from_dict, require, to_dict
from oostraj_bench.infra.names import synthetic_scene_id
from oostraj_bench.infra.errors import ConfigError, DataError, GenerationError, OostrajError
from oostraj_bench.geometry.noise import GpsNoiseConfig, OdometryNoiseConfig
from oostraj_bench.infra.progress import progress_bar
from oostraj_bench.data.float_grid import on_grid, round_to
from oostraj_bench.data.identity import canonical_json, identity_fields
from oostraj_bench.data.schema import DatasetMeta, table_from_columns
from oostraj_bench.infra.atomic import (atomic_directory, check_replaceable, occupied, sweep_stale, write_bytes_atomic,
                                       write_text_atomic)
from oostraj_bench.data.storage import Dataset, is_dataset_dir, parquet_bytes, write_dataset_streaming
from oostraj_bench.data.tasks import held_out_test_seed
from oostraj_bench.data.samples import window_spec
from oostraj_bench.data.samples import WindowSpec
from oostraj_bench.data.windows import check_task_windows, count_windows

from oostraj_bench.generators.output_lock import OutputBusyError, exclusive_output, lock_path  # noqa: F401 - re-exported
from oostraj_bench.generators.workers import sweep_scene_temporaries
from oostraj_bench.infra.processes import (Terminated, exit_quietly, received_signals, sigterm_unwinds, stop_pool,
                                           stop_ray, worker_init)

from oostraj_bench.generators.annotate import (CameraView, agents_columns, building_occlusion, ego_signals, ego_view, project,
                                 sensor_readings, static_view, tracks_columns, transformed)
from oostraj_bench.generators.buildings import BuildingsConfig
from oostraj_bench.generators.camera_rig import CameraConfig, grid_junctions, junction_pole
from oostraj_bench.generators.recorded import RecordedTracks
from oostraj_bench.generators.scene_plan import ScenePlan, grid_centre, plan_scenes, scene_seed  # noqa: F401
from oostraj_bench.generators.sources import SceneSource, scene_source, source_names, source_tables
from oostraj_bench.generators.visibility import VisibilityConfig, visibility


@dataclass(frozen=True)
class TaskSection:
    """The ``[task]`` table: name, seed, number of scenes and split fractions (train, val, test).

    ``world_transform``: give every scene its own seeded rigid transform of the world frame (a
    uniform rotation about the vertical and a shift uniform in ``[-world_shift_m, world_shift_m]``
    metres per axis), applied before noise and storage (:mod:`generators.scene_plan`).

    ``float_grid``: round the recording and every stored float to the float grid
    (:mod:`oostraj_bench.data.float_grid`), so that the bytes do not depend on the machine's
    floating-point kernels (issue 22; the moving-camera v2 tasks and every task after them).
    """

    name: str
    seed: int = 0
    n_scenes: int = 10
    split_fractions: tuple[float, ...] = (0.6, 0.2, 0.2)
    source: str = "sumo"
    description: str = ""
    world_transform: bool = False
    world_shift_m: float = 500.0
    float_grid: bool = False

    def __post_init__(self) -> None:
        require(self.n_scenes >= 3, "task.n_scenes", "an integer >= 3 (one scene per split at least)", self.n_scenes)
        require(0 <= self.seed < 2**31 - 1, "task.seed", "an integer in [0, 2**31 - 1)", self.seed)
        f = self.split_fractions
        require(len(f) == 3 and all(x > 0 for x in f), "task.split_fractions", "three fractions > 0 (train, val, test)", f)
        require(self.source in source_names(), "task.source", f"one of {source_names()}", self.source)
        require(np.isfinite(self.world_shift_m) and 0 <= self.world_shift_m <= 1e5, "task.world_shift_m",
                "a distance in [0, 100000] metres", self.world_shift_m)


SENSORS = ("gps", "odometry")
#: The config tables every task may have, besides its scene source's own (:func:`generators.sources.source_tables`).
TASK_TABLES = ("task", "camera", "visibility", "noise", "windows", "buildings")


@dataclass(frozen=True)
class GenerationConfig:
    """A parsed, validated synthetic-task config.

    ``scene``: the config of the task's scene source (:func:`source`), e.g. a
    :class:`generators.sumo_grid.SumoGridConfig` for ``task.source = "sumo"``.
    """

    task: TaskSection
    scene: Any
    camera: CameraConfig
    visibility: VisibilityConfig
    gps: GpsNoiseConfig
    odometry: OdometryNoiseConfig
    buildings: BuildingsConfig
    sensor: str = "gps"
    #: The scenes' plans (:func:`generators.scene_plan.plan_scenes`), drawn by :func:`generate`
    #: before the scenes run; empty: scene ``i`` runs from ``scene_seed(task.seed, i)`` alone.
    scenes: tuple[ScenePlan, ...] = ()
    #: The task's window spec (the ego plans cover its ``t_pred`` frames).
    windows: WindowSpec = WindowSpec()

    @property
    def source(self) -> SceneSource:
        """The task's scene source (:mod:`generators.sources`)."""
        return scene_source(self.task.source)

    @property
    def step_s(self) -> float:
        """Seconds between frames (the simulator's step)."""
        return self.source.step_s(self.scene)

    def table(self, name: str) -> Any:
        """The scene source's config where its table is ``name``, else None."""
        return self.scene if self.source.table == name else None

    @property
    def sumo(self) -> Any:
        """The ``[sumo]`` config (:class:`generators.sumo_grid.SumoGridConfig`), None for another source."""
        return self.table("sumo")

    @property
    def highway(self) -> Any:
        """The ``[highway]`` config (:class:`generators.highway.HighwayConfig`), None for another source."""
        return self.table("highway")


def parse_config(config: dict[str, Any]) -> GenerationConfig:
    """Validate a task config dict (parsed TOML); unknown tables or keys name themselves.

    The scene source (``task.source``, :mod:`generators.sources`) parses its own table, refuses
    the camera modes it cannot carry and buildings where its world has none; another source's
    table is refused.
    """
    known = set(TASK_TABLES) | set(source_tables())
    unknown = sorted(set(config) - known)
    if unknown:
        raise ConfigError(f"{unknown[0]}: unknown table (expected one of: {', '.join(sorted(known))})")
    if "task" not in config:
        raise ConfigError("task: the [task] table is required")
    noise = config.get("noise", {})
    if not isinstance(noise, dict):
        raise ConfigError("noise: expected a table")
    extra = sorted(set(noise) - {"gps", "odometry", "sensor"})
    if extra:
        raise ConfigError(f"noise.{extra[0]}: unknown key (expected one of: gps, odometry, sensor)")
    sensor = noise.get("sensor", "gps")
    require(sensor in SENSORS, "noise.sensor", f"one of {SENSORS}", sensor)
    windows = window_spec(config)
    task = from_dict(TaskSection, config["task"], "task")
    source = scene_source(task.source)
    for table in source_tables():
        if table in config and table != source.table:
            raise ConfigError(f"{table}: this table is for another source than task.source = {task.source!r}")
    camera = from_dict(CameraConfig, config.get("camera", {}), "camera")
    source.check_camera(camera.mode)
    buildings = from_dict(BuildingsConfig, config.get("buildings", {}), "buildings")
    source.check_buildings(buildings.enabled)
    if camera.placement == "fixed":
        require(camera.mode == "static" and task.source == "sumo", "camera.placement",
                "'fixed' only for a static camera on the SUMO grid", camera.placement)
        require(not task.world_transform, "task.world_transform", "false with camera.placement = 'fixed' (every "
                "scene is seen by the same pole, in one world frame)", task.world_transform)
    if task.world_transform:
        require(not buildings.enabled, "task.world_transform", "false with buildings (their lots are laid "
                "out in the grid's axes)", task.world_transform)
        require(camera.mode != "static" or camera.placement == "continuous", "task.world_transform",
                "false unless camera.placement = 'continuous' for a static camera (junction poles are few "
                "enough to guess in any frame)", task.world_transform)
    return GenerationConfig(
        task=task,
        scene=source.parse(config.get(source.table, {})),
        camera=camera,
        visibility=from_dict(VisibilityConfig, config.get("visibility", {}), "visibility"),
        gps=from_dict(GpsNoiseConfig, noise.get("gps", {}), "noise.gps"),
        odometry=from_dict(OdometryNoiseConfig, noise.get("odometry", {}), "noise.odometry"),
        buildings=buildings,
        sensor=sensor,
        windows=windows,
    )


#: The keys each of these tables had in the v1 tasks. A config that sets no later key away from
#: its default is stored in ``dataset.json`` without the later keys, so that every v1 dataset
#: keeps its config, and so its identity, when the code gains options; any other config is
#: stored in full.
V1_KEYS = {
    "task": ("name", "seed", "n_scenes", "split_fractions", "source", "description"),
    "camera": ("mode", "fx", "fy", "cx", "cy", "width", "height", "mount_height_m", "pitch_deg", "roll_deg",
               "offset_m", "yaw_jitter_deg", "forward_m"),
    "windows": ("t_obs", "t_pred", "stride", "max_context", "min_context", "max_targets_per_start", "protocol"),
}


#: The keys of the tables as of identity v2 (issue 11). A key added since is stored in
#: ``dataset.json`` only where a config sets it away from its default, so that every dataset made
#: before keeps its stored config, and so its identity, when the code gains an option. The scene
#: sources' tables keep theirs in the registry (:attr:`generators.sources.SceneSource.stored_keys`).
V2_KEYS = {
    "task": V1_KEYS["task"] + ("world_transform", "world_shift_m"),
    "camera": V1_KEYS["camera"] + ("placement", "lateral_m", "min_separation_m", "min_separation_deg"),
    "windows": V1_KEYS["windows"] + ("leak_free", "calib_history_s", "calib_max_agents", "calib_stride"),
}


def _stored(obj: Any, keys: tuple[str, ...] | None) -> dict[str, Any]:
    """``obj`` (a config table's dataclass) as ``dataset.json`` stores it: every key of ``keys``
    (those of identity v2), and a later key only where it is set away from its default; every
    key where ``keys`` is None."""
    d = to_dict(obj)
    if keys is None:
        return d
    defaults = {f.name: f.default for f in dataclasses.fields(obj) if f.default is not dataclasses.MISSING}
    return {k: v for k, v in d.items()
            if k in keys or k not in defaults or v != json.loads(json.dumps(defaults[k]))}


def _later_keys_set(obj: Any, table: str) -> bool:
    """Whether the dataclass ``obj`` of config table ``table`` sets a post-v1 key away from its default."""
    d = to_dict(obj)
    defaults = {f.name: f.default for f in dataclasses.fields(obj) if f.default is not dataclasses.MISSING}
    return any(k not in V1_KEYS[table] and (k not in defaults or v != json.loads(json.dumps(defaults[k])))
               for k, v in d.items())


def normalized_config(cfg: GenerationConfig, raw: dict[str, Any]) -> dict[str, Any]:
    """The full config with every default filled in, as stored in ``dataset.json`` (a v1-shaped
    config without the post-v1 keys: :data:`V1_KEYS`); the scene source's table under its name."""
    tables = {"task": cfg.task, "camera": cfg.camera, "windows": window_spec(raw)}
    full = any(_later_keys_set(obj, name) for name, obj in tables.items())
    stored = {name: _stored(obj, V2_KEYS.get(name)) if full
              else {k: v for k, v in to_dict(obj).items() if k in V1_KEYS[name]}
              for name, obj in tables.items()}
    source = cfg.source
    return {
        "task": stored["task"],
        source.table: _stored(cfg.scene, source.stored_keys),
        "camera": stored["camera"],
        "visibility": to_dict(cfg.visibility), "noise": noise_config(cfg), "buildings": to_dict(cfg.buildings),
        "windows": stored["windows"],
    }


def normalize_config(config: dict[str, Any]) -> dict[str, Any]:
    """The parsed task TOML ``config`` as ``dataset.json`` stores it (every default filled in)."""
    return normalized_config(parse_config(config), config)


def noise_config(cfg: GenerationConfig) -> dict[str, Any]:
    """The sensor-noise part of the config, as stored in ``dataset.json``: the agents' sensor and,
    with ego inputs, the odometry model of the camera vehicle too (its GPS is the agents')."""
    out: dict[str, Any] = {"sensor": cfg.sensor}
    out[cfg.sensor] = to_dict(cfg.gps if cfg.sensor == "gps" else cfg.odometry)
    if cfg.camera.ego_inputs:
        out["gps"], out["odometry"] = to_dict(cfg.gps), to_dict(cfg.odometry)
    return out


def split_scenes(scene_ids: list[str], fractions: tuple[float, ...]) -> dict[str, list[str]]:
    """Assign scenes to train/val/test in order by fractions, at least one scene per split."""
    n = len(scene_ids)
    f = np.asarray(fractions, dtype=np.float64) / np.sum(fractions)
    n_val = max(1, int(round(f[1] * n)))
    n_test = max(1, int(round(f[2] * n)))
    n_train = n - n_val - n_test
    if n_train < 1:
        raise ConfigError(f"task.n_scenes: {n} scenes cannot fill three splits with fractions {tuple(fractions)}")
    return {"train": scene_ids[:n_train], "val": scene_ids[n_train:n_train + n_val],
            "test": scene_ids[n_train + n_val:]}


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


def _planned_pole(junctions: np.ndarray, cfg: GenerationConfig, plan: ScenePlan) -> np.ndarray:
    """The plan's pole (3,), once the scene's network (its ``junctions`` (J, 2), grid frame) is
    checked to be the grid the pole was planned on."""
    want = grid_junctions(cfg.sumo.grid_number, cfg.sumo.grid_length)
    got = np.asarray(junctions, dtype=np.float64).reshape(-1, 2)
    if got.shape != want.shape or not np.allclose(got, want, atol=0.05):
        raise GenerationError(f"camera: the network's {len(got)} junctions are not the {len(want)} of the grid "
                              f"the pole was placed on (camera.placement = {cfg.camera.placement!r})")
    return np.asarray(plan.pole, dtype=np.float64)


def camera_view(rec: RecordedTracks, grid: np.ndarray, cfg: GenerationConfig, scene_id: str, seed: int,
                ego: int | None, plan: ScenePlan | None) -> CameraView:
    """The scene's camera on the rows it annotates (``rec`` in the scene's frame; ``grid`` (J, 2)
    the junctions in the grid's own frame). Static: the plan's pole where it has one, else a
    seeded junction corner (``default_rng(seed)``), moved by the plan's world transform. Moving:
    on agent ``ego``, else the carrier :func:`carrier_index` picks; with ``camera.ego_inputs``
    its own signals join the ``cameras`` columns (:func:`ego_columns`)."""
    cam = cfg.camera
    world = plan.world if plan is not None else None
    if cam.mode == "static":
        planned = plan is not None and plan.pole is not None
        pole = _planned_pole(grid, cfg, plan) if planned else junction_pole(grid, cam, np.random.default_rng(seed))
        return static_view(len(rec.row_agent), pole if world is None else world.pose(pole), cam, scene_id)
    view = ego_view(rec, carrier_index(rec, cam, scene_id, seed) if ego is None else ego, cam, scene_id)
    if not cam.ego_inputs:
        return view
    return dataclasses.replace(view, cameras={**view.cameras, **ego_columns(rec, view.own, cfg, seed, view.carrier)})


def scene_tables(rec: RecordedTracks, cfg: GenerationConfig, scene_id: str, seed: int,
                 ego: int | None = None, plan: ScenePlan | None = None) -> dict[str, Any]:
    """Camera, buildings, boxes, visibility and sensor noise for one recorded scene
    (the steps of :mod:`generators.annotate`).

    Returns schema columns for ``agents``, ``tracks`` and ``cameras``, and ``buildings`` (B, 5).
    With an ego camera the carrier vehicle (``ego``, or :func:`carrier_index`) leaves the agents,
    and the scene is cut to the frames it is recorded in. ``plan``: the scene's pole (grid frame)
    and world transform, where the task draws them up front; every position, heading and the
    camera are then in the transformed frame (boxes do not change).
    """
    grid = rec.junctions
    if plan is not None and plan.world is not None:
        rec = transformed(rec, plan.world)
    view = camera_view(rec, grid, cfg, scene_id, seed, ego, plan)
    rows, cam = view.rows, cfg.camera
    corners, box, depth = project(rec, rows, cam.K, view.R, view.t)
    buildings, blocked = building_occlusion(rec.junctions, corners, box, view.centre, cfg.buildings, seed,
                                            pole=cam.mode == "static")
    frame = rec.row_frame[rows]
    in_image, visible, occ = visibility(box, depth, frame, cam.width, cam.height, cfg.visibility, blocked)
    tt = frame.astype(np.float64) * cfg.step_s
    xy = np.stack([rec.x[rows], rec.y[rows]], axis=-1)
    sensor, nearest = sensor_readings(rec.row_agent[rows], tt, xy, cfg.sensor, cfg.gps, cfg.odometry, seed, buildings)
    return {"agents": agents_columns(rec, rows, scene_id, view.carrier, keep_absent=cam.mode == "static"),
            "tracks": tracks_columns(rec, rows, scene_id, tt, sensor, nearest, box, in_image, visible, occ, blocked),
            "cameras": view.cameras, "buildings": buildings}


def scene_plan(cfg: GenerationConfig, index: int) -> ScenePlan:
    """Scene ``index``'s plan: from ``cfg.scenes`` where :func:`generate` drew them, else the v1
    plan (the task seed's simulator seed, the camera drawn by the scene)."""
    if cfg.scenes:
        return cfg.scenes[index]
    return ScenePlan(index, "", scene_seed(cfg.task.seed, index))


def run_scene(cfg: GenerationConfig, index: int) -> tuple[dict[str, pa.Table], list[list[float]], str]:
    """Simulate and annotate scene ``index``; returns its tables, its buildings and the simulator's version."""
    plan = scene_plan(cfg, index)
    seed = plan.sim_seed
    scene_id = synthetic_scene_id(index)
    try:
        rec = cfg.source.record(cfg.scene, seed, scene_id)
    except OostrajError as exc:
        raise GenerationError(f"scene {scene_id} (seed {seed}): {exc}") from None
    grid = cfg.task.float_grid
    cols = scene_tables(rec.on_grid() if grid else rec, cfg, scene_id, seed, plan=plan)
    tables = {k: table_from_columns(k, on_grid(k, cols[k]) if grid else cols[k]) for k in ("agents", "tracks", "cameras")}
    buildings = round_to(cols["buildings"], "m") if grid else cols["buildings"]
    return tables, buildings.tolist(), rec.sumo_version


def _part(work: Path, scene_id: str, kind: str) -> Path:
    return work / f"{scene_id}.{kind}.parquet"


def scene_files(cfg: GenerationConfig, index: int) -> tuple[str, dict[str, bytes]]:
    """Run scene ``index``; return its id and its work files by name (the Parquet tables, then the
    summary ``{scene}.json``, last: it marks the scene finished). Nothing is written: a Ray task on
    another machine returns them, and the driver keeps them in its own work directory."""
    scene_id = synthetic_scene_id(index)
    return scene_id, work_files(scene_id, *run_scene(cfg, index))


def work_files(scene_id: str, tables: dict[str, pa.Table], buildings: list[list[float]],
               version: str) -> dict[str, bytes]:
    """The work files of a scene run by :func:`run_scene` (its tables, buildings and simulator
    version), by name, in the order :func:`keep_scene_files` writes them."""
    files = {_part(Path(), scene_id, kind).name: parquet_bytes(table) for kind, table in tables.items()}
    files[f"{scene_id}.json"] = json.dumps({"buildings": buildings, "version": version}).encode()
    return files


def files_digest(files: dict[str, bytes]) -> str:
    """sha256 (hex) over a scene's work files (:func:`work_files`), in their order, each prefixed by
    its name, a NUL and its length (8 bytes, little endian): the scene's bytes in one string, as the
    published manifest (``identities.json``, ``first_test_scene``) holds them."""
    h = hashlib.sha256()
    for name, data in files.items():
        h.update(name.encode() + b"\0" + len(data).to_bytes(8, "little"))
        h.update(data)
    return h.hexdigest()


def first_test_scene_digest(config: dict[str, Any]) -> str:
    """:func:`files_digest` of the first test scene of the task ``config`` (parsed TOML), planned
    and run as :func:`generate` does (a held-out test seed in the environment is ignored)."""
    cfg, splits = plan_task(parse_config(config))
    return files_digest(scene_files(cfg, int(splits["test"][0][1:]))[1])


def metadata_digest(config: dict[str, Any]) -> str:
    """sha256 (hex) of the task-defining metadata ``generate`` writes for the task ``config``
    (parsed TOML): the canonical JSON of :func:`oostraj_bench.data.identity.identity_fields` (name,
    source, rate, splits, stored config, noise, camera mode, image size), the half of the identity
    that is not the tables' bytes. Cheap: no scene is run."""
    cfg = parse_config(config)
    planned, splits = plan_task(cfg)
    summaries = {sid: {"buildings": [], "version": ""} for sid in splits["train"][:1]}
    meta = dataset_meta(planned, normalized_config(cfg, config), splits, summaries)
    return hashlib.sha256(canonical_json(identity_fields(meta))).hexdigest()


def keep_scene_files(work: Path, files: dict[str, bytes]) -> None:
    """Write a scene's work files (:func:`scene_files`) into ``work``, each atomically, in their order."""
    for name, data in files.items():
        write_bytes_atomic(work / name, data)


def run_scene_to_work(cfg: GenerationConfig, index: int, work: Path) -> str:
    """Run scene ``index`` and keep its tables in the work directory ``work``; returns its id.

    The scene's summary (``{scene}.json``: buildings, simulator version) is written last and
    atomically: it marks the scene as finished for a resumed run.
    """
    scene_id, files = scene_files(cfg, index)
    keep_scene_files(work, files)
    return scene_id


def scene_finished(work: Path, scene_id: str) -> bool:
    """Whether the work directory holds scene ``scene_id`` complete (its summary, written last, is there)."""
    return (work / f"{scene_id}.json").is_file()


def _scene_in_worker(cfg: GenerationConfig, index: int, work: Path) -> str:
    """:func:`run_scene_to_work` in a pool worker: :class:`Terminated` ends the worker, not only the task."""
    try:
        return run_scene_to_work(cfg, index, work)
    except Terminated as exc:
        exit_quietly(128 + exc.signum)


def _run_local(cfg: GenerationConfig, todo: list[int], work: Path, workers: int, bar) -> None:
    if workers == 1:
        for i in todo:
            run_scene_to_work(cfg, i, work)
            bar.update(1)
        return
    with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=mp.get_context("spawn"),
                             initializer=worker_init, initargs=(os.getpid(),)) as ex:
        try:
            futs = [ex.submit(_scene_in_worker, cfg, i, work) for i in todo]
            for fut in as_completed(futs):
                fut.result()
                bar.update(1)
        except BaseException as exc:
            stop_pool(ex)
            if isinstance(exc, BrokenProcessPool) and received_signals:
                raise Terminated(received_signals[-1]) from None   # Ctrl-C reached the workers first
            if isinstance(exc, BrokenProcessPool):
                raise GenerationError("a worker process died (killed, or out of memory?); the finished scenes "
                                      f"are kept in {work}: run again to resume") from None
            raise


def _run_ray(cfg: GenerationConfig, todo: list[int], work: Path, workers: int, bar,
             address: str | None = None) -> None:
    """The scenes as Ray tasks: on the cluster ``address`` names, else on a loopback-only local Ray
    with ``workers`` CPUs (:func:`~oostraj_bench.infra.ray_session.ray_session`). Each task
    returns its scene's files and the driver writes them, so the workers need no shared disk."""
    from oostraj_bench.infra.ray_session import RAY_RETRIES, ray_session, task_error_cause

    with ray_session(workers, address) as ray:
        task = ray.remote(num_cpus=1, max_retries=RAY_RETRIES)(scene_files)   # a scene is seeded: a retry gives its bytes
        pending = [task.remote(cfg, i) for i in todo]
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                try:
                    _, files = ray.get(done[0])
                except ray.exceptions.RayTaskError as exc:
                    raise (task_error_cause(ray, exc)
                           or GenerationError(f"a Ray worker failed: {' '.join(str(exc).split())[:300]}")) from None
                keep_scene_files(work, files)
                bar.update(1)
        except BaseException:
            stop_ray(ray, pending)
            raise


BACKENDS = ("local", "ray")


def work_dir(out: Path) -> Path:
    """Where a generation into ``out`` keeps its finished scenes until the dataset is written."""
    return out.parent / f".{out.name}.work"


def _open_work(out: Path, stamp: str, overwrite: bool) -> Path:
    """The work directory of ``out`` for the config ``stamp``: kept if it is of this config (the run
    resumes), else refused, or with ``overwrite`` removed; created (atomically) when missing."""
    work = work_dir(out)
    if work.exists():
        try:
            same = (work / "config.json").read_text() == stamp
        except (OSError, UnicodeDecodeError):
            same = False
        if same:
            return work
        if not overwrite:
            raise ConfigError(f"{work}: holds the scenes of another config "
                              "(pass --overwrite to discard them, or delete it)")
        shutil.rmtree(work)
    with atomic_directory(work) as tmp:
        write_text_atomic(tmp / "config.json", stamp)
    return work


def generate(config: dict[str, Any], out: Path, workers: int = 1, progress: bool = True, overwrite: bool = False,
             backend: str = "local", ray_address: str | None = None) -> str:
    """Generate the dataset of a synthetic task config into ``out``; return its content hash.

    Scenes stream through a work directory beside ``out`` (:func:`work_dir`): each finished scene
    is kept there, so a killed run resumes where it stopped when started again with the same
    config, and never leaves a partial dataset at ``out``. The dataset is then written scene by
    scene (memory does not grow with the number of scenes) and the work directory removed.

    One run at a time writes ``out`` (:func:`exclusive_output`; a second one is refused). SIGTERM
    stops the run through the same cleanup as an error (workers stopped, temporaries removed,
    finished scenes kept) and exits with status 143; workers end with this process even when it
    is killed, and temporaries a killed run left are removed by the next one.

    Args:
        config: the parsed task TOML (see ``generators/configs``).
        out: the dataset directory to create (atomically).
        workers: worker processes; the result does not depend on it.
        progress: show a progress bar on stderr.
        overwrite: replace an existing dataset at ``out`` (and a work directory of another config).
        backend: ``local`` (worker processes) or ``ray`` (Ray tasks: on the cluster that
            ``ray_address`` names, else on a loopback-only local Ray with ``workers`` CPUs);
            the bytes do not depend on it.

    A held-out test seed in the environment (:func:`oostraj_bench.data.tasks.held_out_test_seed`)
    redraws the test scenes; the dataset records only that one was used
    (``extra.held_out_test``), never the seed. A dataset whose test split has no eligible window
    under the task's window spec is refused in one line naming the task before anything is
    written (:func:`check_test_windows`), and the work directory is removed.
    """
    cfg = parse_config(config)
    test_seed = held_out_test_seed()
    if test_seed is not None and test_seed == cfg.task.seed:
        raise ConfigError("OOSTRAJ_TEST_SEED: equals the task's public seed (task.seed); a held-out seed must differ")
    out = Path(out)
    if workers < 1:
        raise ConfigError(f"--workers: expected an integer >= 1, got {workers}")
    if backend not in BACKENDS:
        raise ConfigError(f"--backend: expected one of {BACKENDS}, got {backend!r}")
    with sigterm_unwinds((signal.SIGTERM, signal.SIGINT)), exclusive_output(out):
        try:
            return _generate_locked(cfg, config, out, workers, progress, overwrite, backend, test_seed, ray_address)
        except SystemExit as exc:
            if not isinstance(exc, Terminated) and not received_signals:
                raise
            signum = exc.signum if isinstance(exc, Terminated) else received_signals[-1]
            print(f"oostraj: generate stopped by signal {signum}; finished scenes are kept in "
                  f"{work_dir(out)} (run again to resume)", file=sys.stderr)
            raise Terminated(signum) from None
        finally:
            sweep_scene_temporaries()


def camera_separation(cfg: GenerationConfig) -> dict[str, Any] | None:
    """The closest val/test pole to a training pole of a planned task (``cfg.scenes``), in the
    street grid's frame under its quarter turns, as ``dataset.json`` keeps it (``extra``): the
    stored cameras are in per-scene frames where the world is transformed, so this is the only
    place the figure can come from. None where the poles are not planned."""
    poles = {p.split: [] for p in cfg.scenes}
    for p in cfg.scenes:
        if p.pole is not None:
            poles[p.split].append((p.index, p.pole))
    train = poles.get("train", [])
    other = poles.get("val", []) + poles.get("test", [])
    if not train or not other:
        return None
    cam = cfg.camera
    rule = (cam.min_separation_m, cam.min_separation_deg) if cam.separated else ()
    sep = closest(np.array([q for _, q in other]), np.array([q for _, q in train]), *rule, centre=grid_centre(cfg))
    return {"distance_m": round(sep.distance_m, 3), "yaw_deg": round(sep.yaw_deg, 3),
            "scene": synthetic_scene_id(other[sep.index][0]), "training_scene": synthetic_scene_id(train[sep.other][0]),
            "rule_m": cam.min_separation_m, "rule_deg": cam.min_separation_deg,
            "frame": "street grid, under its quarter turns"}


def _work_stamp(full: dict[str, Any], cfg: GenerationConfig) -> str:
    """What a work directory must hold to be resumed: the full config and, under a held-out test
    seed, a digest of the plans it draws (so that scenes of two seeds never mix; not the seed)."""
    if not any(p.held_out for p in cfg.scenes):
        return json.dumps(full, sort_keys=True)
    digest = hashlib.sha256(repr(cfg.scenes).encode()).hexdigest()
    return json.dumps({"config": full, "held_out_test": digest}, sort_keys=True)


def check_test_windows(meta: DatasetMeta, work: Path, spec: WindowSpec, seed: int) -> None:
    """Refuse the dataset about to be written from ``work`` when its test split has no window
    under ``spec``: a one-line DataError naming the task
    (:func:`oostraj_bench.data.windows.check_task_windows`).

    Scene by scene, stopping at the first test scene with a window, so that memory stays that of
    one scene: whether a scene has a window does not depend on the others (windows never span
    scenes, and a seeded greedy leak-free pass keeps at least one window wherever one has enough
    context on its own). Only where none has one is the whole test split checked, for the message.
    """
    def tables(ids: list[str]) -> dict[str, pa.Table]:
        return {kind: pa.concat_tables([pq.read_table(_part(work, sid, kind)) for sid in ids])
                for kind in ("agents", "tracks", "cameras")}

    test = meta.splits["test"]
    for sid in test:
        one = dataclasses.replace(meta, splits={"train": [], "val": [], "test": [sid]})
        if count_windows(Dataset(one, **tables([sid])), "test", spec, seed) > 0:
            return
    check_task_windows(Dataset(meta, **tables(test)), spec, seed)


def plan_task(cfg: GenerationConfig, test_seed: int | None = None) -> tuple[GenerationConfig, dict[str, list[str]]]:
    """The task's scene ids ``sNNNN`` split into train/val/test (:func:`split_scenes`), and ``cfg``
    with every scene's plan drawn (:func:`generators.scene_plan.plan_scenes`; ``test_seed``: a
    held-out seed that redraws the test scenes), as :func:`generate` runs them."""
    scene_ids = [synthetic_scene_id(i) for i in range(cfg.task.n_scenes)]
    splits = split_scenes(scene_ids, cfg.task.split_fractions)
    plans = plan_scenes(cfg, {k: [scene_ids.index(s) for s in v] for k, v in splits.items()}, test_seed)
    return dataclasses.replace(cfg, scenes=plans), splits


def dataset_meta(cfg: GenerationConfig, full: dict[str, Any], splits: dict[str, list[str]],
                 summaries: dict[str, dict[str, Any]], held_out: bool = False) -> DatasetMeta:
    """The ``dataset.json`` of a planned task ``cfg`` (:func:`plan_task`) whose stored config is
    ``full`` (:func:`normalized_config`), from its scenes' summaries (scene id -> ``buildings``
    (B, 5) and simulator ``version``, in scene order; the first scene's version is the dataset's).
    ``held_out``: its test scenes come from a held-out seed (recorded, never the seed)."""
    extra: dict[str, Any] = {"image_size": [cfg.camera.width, cfg.camera.height]}
    if cfg.buildings.enabled:
        extra["buildings"] = {sid: sm["buildings"] for sid, sm in summaries.items()}
    separation = camera_separation(cfg)
    if separation is not None:
        extra["camera_separation"] = separation
    if held_out:
        extra["held_out_test"] = True
    return DatasetMeta(
        name=cfg.task.name,
        source=cfg.task.source,
        source_version=next(iter(summaries.values()))["version"],
        hz=1.0 / cfg.step_s,
        splits=splits,
        config=full,
        noise=noise_config(cfg),
        camera_mode=cfg.camera.mode,
        created_with=created_with(),
        extra=extra,
    )


def _generate_locked(cfg: GenerationConfig, config: dict[str, Any], out: Path, workers: int, progress: bool,
                     overwrite: bool, backend: str, test_seed: int | None = None,
                     ray_address: str | None = None) -> str:
    """:func:`generate` once ``out`` is locked."""
    sweep_scene_temporaries()
    for target in (out, work_dir(out)):   # what writers of them killed mid-way left
        sweep_stale(target)
    if occupied(out) and not overwrite:
        raise ConfigError(f"--out {out}: already exists (remove it or pass --overwrite)")
    if overwrite:
        check_replaceable(out, is_dataset_dir, "a dataset")
    full = normalized_config(cfg, config)
    n = cfg.task.n_scenes
    cfg, splits = plan_task(cfg, test_seed)
    scene_ids = [synthetic_scene_id(i) for i in range(n)]
    work = _open_work(out, _work_stamp(full, cfg), overwrite)
    todo = [i for i, sid in enumerate(scene_ids) if not scene_finished(work, sid)]
    if 0 < len(todo) < n or (not todo and n):
        print(f"oostraj: resuming {cfg.task.name}: {n - len(todo)} of {n} scenes already done in {work}",
              file=sys.stderr)
    bar = progress_bar(total=n, desc=f"generate {cfg.task.name}", unit="scene", enabled=progress)
    bar.update(n - len(todo))
    try:
        if todo:
            if backend == "ray":
                _run_ray(cfg, todo, work, workers, bar, ray_address)
            else:
                _run_local(cfg, todo, work, workers, bar)
    finally:
        bar.close()
    summaries = {sid: json.loads((work / f"{sid}.json").read_text()) for sid in scene_ids}
    meta = dataset_meta(cfg, full, splits, summaries, held_out=test_seed is not None)

    def parts(kind: str):
        return (pq.read_table(_part(work, sid, kind)) for sid in scene_ids)

    try:
        check_test_windows(meta, work, window_spec(config), cfg.task.seed)
    except DataError:
        shutil.rmtree(work, ignore_errors=True)   # its scenes cannot make this task: nothing is left
        raise
    digest = write_dataset_streaming(out, meta, parts, overwrite=overwrite)
    shutil.rmtree(work, ignore_errors=True)
    return digest
