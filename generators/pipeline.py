"""The generation pipeline: scenes -> camera, visibility, sensor noise -> one dataset on disk.

Each scene is an independent SUMO simulation with its own seed, so scenes of different splits
never share frames. Scenes run in worker processes (libsumo allows one simulation per process)
and are assembled in scene order, so the dataset's bytes do not depend on the number of workers.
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
import tempfile
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from oostraj_bench import __version__
from oostraj_bench.camera import box_corners, project_boxes
from oostraj_bench.camera_separation import closest
from oostraj_bench.config import from_dict, require, to_dict
from oostraj_bench.errors import ConfigError, DataError, GenerationError, OostrajError
from oostraj_bench.noise import GpsNoiseConfig, OdometryNoiseConfig, simulate_gps, simulate_odometry
from oostraj_bench.progress import progress_bar
from oostraj_bench.schema import CAMERA_ROTATION, DatasetMeta, table_from_columns
from oostraj_bench.atomic import atomic_directory, sweep_stale, write_bytes_atomic, write_text_atomic
from oostraj_bench.storage import Dataset, parquet_bytes, write_dataset_streaming
from oostraj_bench.tasks import held_out_test_seed, window_spec
from oostraj_bench.windows import WindowSpec, check_task_windows, count_windows

from generators.output_lock import OutputBusyError, exclusive_output, lock_path  # noqa: F401 - re-exported
from generators.workers import (Terminated, reclaim_sigterm, received_signals, scene_temp_prefix,
                                sigterm_unwinds, stop_pool, stop_ray, sweep_scene_temporaries, worker_init)

from generators.buildings import (
    BuildingsConfig,
    blocked_fraction,
    distance_to_buildings,
    drop_containing,
    place_buildings,
)
from generators.camera_rig import CameraConfig, ego_poses, grid_junctions, junction_pole, pole_camera
from generators.highway import HighwayConfig, record_highway
from generators.scene_plan import ScenePlan, WorldTransform, grid_centre, plan_scenes, scene_seed  # noqa: F401
from generators.sumo_grid import RecordedTracks, SumoGridConfig, build_scenario, record
from generators.visibility import VisibilityConfig, visibility

@dataclass(frozen=True)
class TaskSection:
    """The ``[task]`` table: name, seed, number of scenes and split fractions (train, val, test).

    ``world_transform``: give every scene its own seeded rigid transform of the world frame (a
    uniform rotation about the vertical and a shift uniform in ``[-world_shift_m, world_shift_m]``
    metres per axis), applied before noise and storage (:mod:`generators.scene_plan`).
    """

    name: str
    seed: int = 0
    n_scenes: int = 10
    split_fractions: tuple[float, ...] = (0.6, 0.2, 0.2)
    source: str = "sumo"
    description: str = ""
    world_transform: bool = False
    world_shift_m: float = 500.0

    def __post_init__(self) -> None:
        require(self.n_scenes >= 3, "task.n_scenes", "an integer >= 3 (one scene per split at least)", self.n_scenes)
        require(0 <= self.seed < 2**31 - 1, "task.seed", "an integer in [0, 2**31 - 1)", self.seed)
        f = self.split_fractions
        require(len(f) == 3 and all(x > 0 for x in f), "task.split_fractions", "three fractions > 0 (train, val, test)", f)
        require(self.source in SOURCES, "task.source", f"one of {SOURCES}", self.source)
        require(np.isfinite(self.world_shift_m) and 0 <= self.world_shift_m <= 1e5, "task.world_shift_m",
                "a distance in [0, 100000] metres", self.world_shift_m)


SENSORS = ("gps", "odometry")
SOURCES = ("sumo", "highway-env")


@dataclass(frozen=True)
class GenerationConfig:
    """A parsed, validated synthetic-task config."""

    task: TaskSection
    sumo: SumoGridConfig | None
    camera: CameraConfig
    visibility: VisibilityConfig
    gps: GpsNoiseConfig
    odometry: OdometryNoiseConfig
    buildings: BuildingsConfig
    highway: HighwayConfig | None = None
    sensor: str = "gps"
    #: The scenes' plans (:func:`generators.scene_plan.plan_scenes`), drawn by :func:`generate`
    #: before the scenes run; empty: scene ``i`` runs from ``scene_seed(task.seed, i)`` alone.
    scenes: tuple[ScenePlan, ...] = ()

    @property
    def step_s(self) -> float:
        """Seconds between frames (the simulator's step)."""
        return self.sumo.step_s if self.sumo is not None else self.highway.step_s


def parse_config(config: dict[str, Any]) -> GenerationConfig:
    """Validate a task config dict (parsed TOML); unknown tables or keys name themselves."""
    known = {"task", "sumo", "highway", "camera", "visibility", "noise", "windows", "buildings"}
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
    window_spec(config)
    task = from_dict(TaskSection, config["task"], "task")
    on_highway = task.source == "highway-env"
    for table, wanted in (("sumo", not on_highway), ("highway", on_highway)):
        if table in config and not wanted:
            raise ConfigError(f"{table}: this table is for another source than task.source = {task.source!r}")
    camera = from_dict(CameraConfig, config.get("camera", {}), "camera")
    if on_highway:
        require(camera.mode == "ego", "camera.mode", "'ego' for task.source = 'highway-env'", camera.mode)
    buildings = from_dict(BuildingsConfig, config.get("buildings", {}), "buildings")
    if on_highway:
        require(not buildings.enabled, "buildings.enabled", "false for task.source = 'highway-env'", buildings.enabled)
    if task.world_transform:
        require(not buildings.enabled, "task.world_transform", "false with buildings (their lots are laid "
                "out in the grid's axes)", task.world_transform)
        require(camera.mode != "static" or camera.placement == "continuous", "task.world_transform",
                "false unless camera.placement = 'continuous' for a static camera (junction poles are few "
                "enough to guess in any frame)", task.world_transform)
    return GenerationConfig(
        task=task,
        sumo=None if on_highway else SumoGridConfig.from_dict(config.get("sumo", {}), "sumo"),
        highway=from_dict(HighwayConfig, config.get("highway", {}), "highway") if on_highway else None,
        camera=camera,
        visibility=from_dict(VisibilityConfig, config.get("visibility", {}), "visibility"),
        gps=from_dict(GpsNoiseConfig, noise.get("gps", {}), "noise.gps"),
        odometry=from_dict(OdometryNoiseConfig, noise.get("odometry", {}), "noise.odometry"),
        buildings=buildings,
        sensor=sensor,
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


def _later_keys_set(obj: Any, table: str) -> bool:
    """Whether the dataclass ``obj`` of config table ``table`` sets a post-v1 key away from its default."""
    d = to_dict(obj)
    defaults = {f.name: f.default for f in dataclasses.fields(obj) if f.default is not dataclasses.MISSING}
    return any(k not in V1_KEYS[table] and (k not in defaults or v != json.loads(json.dumps(defaults[k])))
               for k, v in d.items())


def normalized_config(cfg: GenerationConfig, raw: dict[str, Any]) -> dict[str, Any]:
    """The full config with every default filled in, as stored in ``dataset.json`` (a v1-shaped
    config without the post-v1 keys: :data:`V1_KEYS`)."""
    tables = {"task": cfg.task, "camera": cfg.camera, "windows": window_spec(raw)}
    full = any(_later_keys_set(obj, name) for name, obj in tables.items())
    stored = {name: to_dict(obj) if full else {k: v for k, v in to_dict(obj).items() if k in V1_KEYS[name]}
              for name, obj in tables.items()}
    return {
        "task": stored["task"],
        **({"sumo": to_dict(cfg.sumo)} if cfg.sumo is not None else {"highway": to_dict(cfg.highway)}),
        "camera": stored["camera"],
        "visibility": to_dict(cfg.visibility), "noise": noise_config(cfg), "buildings": to_dict(cfg.buildings),
        "windows": stored["windows"],
    }


def normalize_config(config: dict[str, Any]) -> dict[str, Any]:
    """The parsed task TOML ``config`` as ``dataset.json`` stores it (every default filled in)."""
    return normalized_config(parse_config(config), config)


def noise_config(cfg: GenerationConfig) -> dict[str, Any]:
    """The sensor-noise part of the config, as stored in ``dataset.json``."""
    out: dict[str, Any] = {"sensor": cfg.sensor}
    out[cfg.sensor] = to_dict(cfg.gps if cfg.sensor == "gps" else cfg.odometry)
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


def _cameras_table(scene_id: str, frames: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray,
                   width: int, height: int) -> dict[str, np.ndarray]:
    """Schema columns of ``cameras.parquet``: one row per frame (F,) with R (F, 3, 3), t (F, 3)."""
    n = len(frames)
    out = {"scene_id": np.full(n, scene_id, dtype=object), "frame": np.asarray(frames),
           "fx": np.full(n, K[0, 0]), "fy": np.full(n, K[1, 1]), "cx": np.full(n, K[0, 2]), "cy": np.full(n, K[1, 2]),
           "width": np.full(n, width), "height": np.full(n, height)}
    for k, name in enumerate(CAMERA_ROTATION):
        out[name] = R.reshape(n, 9)[:, k]
    for k in range(3):
        out[f"t{k + 1}"] = t[:, k]
    return out


def transformed(rec: RecordedTracks, world: WorldTransform) -> RecordedTracks:
    """``rec`` with every position (M,), heading (M,) and junction (J, 2) in ``world``'s frame."""
    x, y = world.xy(rec.x, rec.y)
    jx, jy = world.xy(rec.junctions[:, 0], rec.junctions[:, 1])
    return dataclasses.replace(rec, x=x, y=y, heading=world.heading(rec.heading),
                               junctions=np.stack([jx, jy], axis=-1).reshape(-1, 2))


def _planned_pole(junctions: np.ndarray, cfg: GenerationConfig, plan: ScenePlan) -> np.ndarray:
    """The plan's pole (3,), once the scene's network (its ``junctions`` (J, 2), grid frame) is
    checked to be the grid the pole was planned on."""
    want = grid_junctions(cfg.sumo.grid_number, cfg.sumo.grid_length)
    got = np.asarray(junctions, dtype=np.float64).reshape(-1, 2)
    if got.shape != want.shape or not np.allclose(got, want, atol=0.05):
        raise GenerationError(f"camera: the network's {len(got)} junctions are not the {len(want)} of the grid "
                              "the pole was placed on (camera.placement = 'continuous')")
    return np.asarray(plan.pole, dtype=np.float64)


def scene_tables(rec: RecordedTracks, cfg: GenerationConfig, scene_id: str, seed: int,
                 ego: int | None = None, plan: ScenePlan | None = None) -> dict[str, Any]:
    """Camera, buildings, boxes, visibility and sensor noise for one recorded scene.

    Returns schema columns for ``agents``, ``tracks`` and ``cameras``, and ``buildings`` (B, 5).
    With an ego camera the carrier vehicle (``ego``, or :func:`choose_ego`) leaves the agents,
    and the scene is cut to the frames it is recorded in. ``plan``: the scene's pole (grid frame)
    and world transform, where the task draws them up front; every position, heading and the
    camera are then in the transformed frame (boxes do not change).
    """
    rng = np.random.default_rng(seed)
    cam_cfg = cfg.camera
    world = plan.world if plan is not None else None
    grid = rec.junctions
    if world is not None:
        rec = transformed(rec, world)
    a, frame = rec.row_agent, rec.row_frame
    keep_agents = np.ones(len(rec.agent_id), bool)
    if cam_cfg.mode == "static":
        planned = plan is not None and plan.pole is not None
        pole = _planned_pole(grid, cfg, plan) if planned else junction_pole(grid, cam_cfg, rng)
        cam = pole_camera(pole if world is None else world.pose(pole), cam_cfg)
        R, t = cam.R, cam.t
        cameras = _cameras_table(scene_id, np.array([-1]), cam.K, cam.R[None], cam.t[None], cam.width, cam.height)
        rows = np.arange(len(a))
        centre = cam.center
    else:
        ego = choose_ego(rec) if ego is None else ego
        own = a == ego
        ego_frames = frame[own]
        Re, te = ego_poses(rec.x[own], rec.y[own], rec.heading[own], cam_cfg)
        slot = np.full(rec.n_frames, -1)
        slot[ego_frames] = np.arange(len(ego_frames))
        rows = np.flatnonzero(~own & (slot[frame] >= 0))
        R, t = Re[slot[frame[rows]]], te[slot[frame[rows]]]
        keep_agents[ego] = False
        cameras = _cameras_table(scene_id, ego_frames, cam_cfg.K, Re, te, cam_cfg.width, cam_cfg.height)
        centre = -np.einsum("mji,mj->mi", R, t)
    a, frame = a[rows], frame[rows]
    x, y, heading = rec.x[rows], rec.y[rows], rec.heading[rows]
    corners = box_corners(x, y, heading, rec.length[a], rec.width[a], rec.height[a])
    box, depth = project_boxes(corners, cam_cfg.K, R, t)
    buildings = np.zeros((0, 5))
    blocked = None
    if cfg.buildings.enabled:
        # Their own stream of draws: the camera and the noise do not depend on the buildings.
        buildings = place_buildings(rec.junctions, cfg.buildings, np.random.default_rng([seed, 1]))
        if cam_cfg.mode == "static":
            buildings = drop_containing(buildings, centre[:2])  # the pole stands on an open corner
        ok = np.isfinite(box).all(axis=1)
        points = np.concatenate([corners, corners.mean(axis=1, keepdims=True)], axis=1)   # (M, 9, 3)
        blocked = np.zeros(len(a))
        org = centre if centre.ndim == 1 else centre[ok]
        blocked[ok] = blocked_fraction(org, points[ok], buildings)
    in_image, visible, occ = visibility(box, depth, frame, cam_cfg.width, cam_cfg.height, cfg.visibility, blocked)
    tt = frame.astype(np.float64) * cfg.step_s
    sensor = np.empty((len(a), 2))
    nearest = np.empty((len(a), 2))
    bounds = np.flatnonzero(np.diff(a)) + 1
    starts = np.concatenate([[0], bounds])
    ends = np.concatenate([bounds, [len(a)]])
    xy = np.stack([x, y], axis=-1)
    near = None
    if len(buildings) and cfg.gps.multipath_near_m > 0:
        def near(p: np.ndarray) -> np.ndarray:
            return distance_to_buildings(p, buildings) <= cfg.gps.multipath_near_m
    for i0, i1 in zip(starts, ends):  # one noise draw per agent (rows are sorted by agent, frame)
        if i1 <= i0:
            continue
        agent_rng = np.random.default_rng([seed, int(a[i0])])
        if cfg.sensor == "gps":
            sensor[i0:i1], nearest[i0:i1] = simulate_gps(tt[i0:i1], xy[i0:i1], cfg.gps, agent_rng, near)
        else:  # odometry reports at the frame rate: both resamplings are the track itself
            sensor[i0:i1] = nearest[i0:i1] = simulate_odometry(tt[i0:i1], xy[i0:i1], cfg.odometry, agent_rng)
    present = np.zeros(len(rec.agent_id), bool)
    present[a] = True
    keep_agents &= present | (cam_cfg.mode == "static")
    ids = rec.agent_id
    tracks = {
        "scene_id": np.full(len(a), scene_id, dtype=object), "agent_id": ids[a], "frame": frame,
        "t": tt, "world_x": x, "world_y": y, "heading": heading,
        "sensor_x": sensor[:, 0], "sensor_y": sensor[:, 1],
        "sensor_nearest_x": nearest[:, 0], "sensor_nearest_y": nearest[:, 1],
        "box_x": box[:, 0], "box_y": box[:, 1], "box_w": box[:, 2], "box_h": box[:, 3],
        "visible": visible, "in_image": in_image, "occlusion": occ,
    }
    if blocked is not None:
        tracks["occlusion_building"] = np.where(in_image, blocked, np.nan).astype(np.float32)
    k = keep_agents
    agents = {"scene_id": np.full(int(k.sum()), scene_id, dtype=object), "agent_id": ids[k],
              "type": rec.agent_type[k], "length": rec.length[k], "width": rec.width[k], "height": rec.height[k]}
    return {"agents": agents, "tracks": tracks, "cameras": cameras, "buildings": buildings}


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
    scene_id = f"s{index:04d}"
    ego = None
    try:
        if cfg.highway is not None:
            rec, ego = record_highway(cfg.highway, seed)
        else:
            with tempfile.TemporaryDirectory(prefix=scene_temp_prefix(scene_id)) as tmp:
                files = build_scenario(cfg.sumo, seed, Path(tmp))
                rec = record(files, cfg.sumo, seed)
    except OostrajError as exc:
        raise GenerationError(f"scene {scene_id} (seed {seed}): {exc}") from None
    cols = scene_tables(rec, cfg, scene_id, seed, ego, plan)
    tables = {k: table_from_columns(k, cols[k]) for k in ("agents", "tracks", "cameras")}
    return tables, cols["buildings"].tolist(), rec.sumo_version


def _part(work: Path, scene_id: str, kind: str) -> Path:
    return work / f"{scene_id}.{kind}.parquet"


def run_scene_to_work(cfg: GenerationConfig, index: int, work: Path) -> str:
    """Run scene ``index`` and keep its tables in the work directory ``work``; returns its id.

    The scene's summary (``{scene}.json``: buildings, simulator version) is written last and
    atomically: it marks the scene as finished for a resumed run.
    """
    tables, buildings, version = run_scene(cfg, index)
    scene_id = f"s{index:04d}"
    for kind, table in tables.items():
        write_bytes_atomic(_part(work, scene_id, kind), parquet_bytes(table))
    write_text_atomic(work / f"{scene_id}.json", json.dumps({"buildings": buildings, "version": version}))
    return scene_id


def scene_finished(work: Path, scene_id: str) -> bool:
    """Whether the work directory holds scene ``scene_id`` complete (its summary, written last, is there)."""
    return (work / f"{scene_id}.json").is_file()


def _scene_in_worker(cfg: GenerationConfig, index: int, work: Path) -> str:
    """:func:`run_scene_to_work` in a pool worker: :class:`Terminated` ends the worker, not only the task."""
    try:
        return run_scene_to_work(cfg, index, work)
    except Terminated as exc:
        os._exit(int(exc.code))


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
            if isinstance(exc, BrokenProcessPool):
                raise GenerationError("a worker process died (killed, or out of memory?); the finished scenes "
                                      f"are kept in {work}: run again to resume") from None
            raise


def _run_ray(cfg: GenerationConfig, todo: list[int], work: Path, workers: int, bar) -> None:
    try:
        import ray
    except ImportError:
        raise ConfigError("--backend ray: Ray is not installed (pip install 'oostraj-bench[ray]')") from None
    started = not ray.is_initialized()
    if started:
        ours = signal.getsignal(signal.SIGTERM)
        ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False, configure_logging=False,
                 _node_ip_address="127.0.0.1")
        reclaim_sigterm(ours)
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(run_scene_to_work)
        pending = [task.remote(cfg, i, work) for i in todo]
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                try:
                    ray.get(done[0])
                except ray.exceptions.RayTaskError as exc:
                    cause = exc.cause if isinstance(getattr(exc, "cause", None), OostrajError) else None
                    raise (cause or GenerationError(f"a Ray worker failed: {' '.join(str(exc).split())[:300]}")) from None
                bar.update(1)
        except BaseException:
            stop_ray(ray, pending)
            raise
    finally:
        if started:
            ray.shutdown()


BACKENDS = {"local": _run_local, "ray": _run_ray}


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
             backend: str = "local") -> str:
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
        backend: ``local`` (worker processes) or ``ray`` (a local Ray with ``workers`` CPUs);
            the bytes do not depend on it.

    A held-out test seed in the environment (:func:`oostraj_bench.tasks.held_out_test_seed`)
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
        raise ConfigError(f"--backend: expected one of {tuple(BACKENDS)}, got {backend!r}")
    with sigterm_unwinds(), exclusive_output(out):
        try:
            return _generate_locked(cfg, config, out, workers, progress, overwrite, backend, test_seed)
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
            "scene": f"s{other[sep.index][0]:04d}", "training_scene": f"s{train[sep.other][0]:04d}",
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
    (:func:`oostraj_bench.windows.check_task_windows`).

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


def _generate_locked(cfg: GenerationConfig, config: dict[str, Any], out: Path, workers: int, progress: bool,
                     overwrite: bool, backend: str, test_seed: int | None = None) -> str:
    """:func:`generate` once ``out`` is locked."""
    sweep_scene_temporaries()
    for target in (out, work_dir(out)):   # what writers of them killed mid-way left
        sweep_stale(target)
    if out.exists() and not overwrite:
        raise ConfigError(f"--out {out}: already exists (remove it or pass --overwrite)")
    full = normalized_config(cfg, config)
    n = cfg.task.n_scenes
    scene_ids = [f"s{i:04d}" for i in range(n)]
    splits = split_scenes(scene_ids, cfg.task.split_fractions)
    cfg = dataclasses.replace(cfg, scenes=plan_scenes(
        cfg, {k: [scene_ids.index(s) for s in v] for k, v in splits.items()}, test_seed))
    work = _open_work(out, _work_stamp(full, cfg), overwrite)
    todo = [i for i, sid in enumerate(scene_ids) if not scene_finished(work, sid)]
    bar = progress_bar(total=n, desc=f"generate {cfg.task.name}", unit="scene", enabled=progress)
    bar.update(n - len(todo))
    try:
        if todo:
            BACKENDS[backend](cfg, todo, work, workers, bar)
    finally:
        bar.close()
    summaries = [json.loads((work / f"{sid}.json").read_text()) for sid in scene_ids]
    extra: dict[str, Any] = {"image_size": [cfg.camera.width, cfg.camera.height]}
    if cfg.buildings.enabled:
        extra["buildings"] = {sid: sm["buildings"] for sid, sm in zip(scene_ids, summaries)}
    separation = camera_separation(cfg)
    if separation is not None:
        extra["camera_separation"] = separation
    if test_seed is not None:
        extra["held_out_test"] = True
    meta = DatasetMeta(
        name=cfg.task.name,
        source=cfg.task.source,
        source_version=summaries[0]["version"],
        hz=1.0 / cfg.step_s,
        splits=splits,
        config=full,
        noise=noise_config(cfg),
        camera_mode=cfg.camera.mode,
        created_with=f"oostraj-bench {__version__}",
        extra=extra,
    )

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
