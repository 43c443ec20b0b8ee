"""The common end of every importer: scenes of agent tracks to a dataset in the schema.

Importers produce :class:`SceneData` (frame times and per-agent arrays over those frames);
:func:`build_dataset` turns them into the ``agents``/``tracks`` tables and ``dataset.json``.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from oostraj_bench.infra.provenance import created_with
from oostraj_bench.infra.errors import DataError
from oostraj_bench.data.schema import DatasetMeta, cameras_columns, table_from_columns
from oostraj_bench.data.storage import Dataset
from oostraj_bench.datasets.scene import SceneData


def box_in_image(box: np.ndarray, image_size: tuple[int, int], panorama: bool = False) -> np.ndarray:
    """(n,) whether each box (n, 4) ``[x, y, w, h]`` px has its centre inside the image
    ``[0, W) x [0, H)`` (the schema's ``in_image``); NaN boxes are not. ``panorama``: the image is a
    360-degree cylinder, so x is taken modulo ``W`` (tracks are stored unwrapped)."""
    W, H = image_size
    cx, cy = box[:, 0] + box[:, 2] / 2, box[:, 1] + box[:, 3] / 2
    if panorama:
        cx = np.mod(cx, W)
    with np.errstate(invalid="ignore"):
        return np.isfinite(box).all(axis=1) & (cx >= 0) & (cx < W) & (cy >= 0) & (cy < H)


def build_dataset(scenes: list[SceneData], *, name: str, source: str, source_version: str, hz: float,
                  splits: dict[str, list[str]], config: dict[str, Any], noise: dict[str, Any],
                  image_size: tuple[int, int], extra: dict[str, Any] | None = None,
                  panorama: bool = False) -> Dataset:
    """Tables and metadata of ``scenes``: with a ``cameras.parquet`` (``camera_mode`` static) where
    every scene has its :class:`StaticCamera`, else none (``unknown``).

    ``in_image`` is computed here from the box and ``image_size`` (:func:`box_in_image`), and a box
    outside the image is never ``visible``, whatever the importer said."""
    agents: dict[str, list] = {k: [] for k in ("scene_id", "agent_id", "type", "length", "width", "height")}
    cols: dict[str, list] = {}
    imu_names = sorted({k for sc in scenes for a in sc.agents for k in a.imu})
    for sc in scenes:
        for a in sc.agents:
            n = len(a.frames)
            if n == 0:
                continue
            agents["scene_id"].append(sc.scene_id)
            agents["agent_id"].append(a.agent_id)
            agents["type"].append(a.type)
            for k, v in zip(("length", "width", "height"), a.dims):
                agents[k].append(float(v))
            world = a.world if a.world is not None else np.full((n, 2), np.nan)
            inside = box_in_image(a.box, image_size, panorama)
            part = {
                "scene_id": np.full(n, sc.scene_id, dtype=object), "agent_id": np.full(n, a.agent_id, dtype=object),
                "frame": a.frames.astype(np.int32), "t": sc.t[a.frames].astype(np.float64),
                "world_x": world[:, 0], "world_y": world[:, 1], "heading": np.full(n, np.nan),
                "sensor_x": a.sensor[:, 0], "sensor_y": a.sensor[:, 1],
                "sensor_nearest_x": a.sensor_nearest[:, 0], "sensor_nearest_y": a.sensor_nearest[:, 1],
                "box_x": a.box[:, 0], "box_y": a.box[:, 1], "box_w": a.box[:, 2], "box_h": a.box[:, 3],
                "visible": a.visible.astype(bool) & inside, "in_image": inside,
                "occlusion": a.occlusion.astype(np.float32),
            }
            for k in imu_names:
                part[k] = a.imu.get(k, np.full(n, np.nan)).astype(np.float32)
            for k, v in part.items():
                cols.setdefault(k, []).append(v)
    if not agents["agent_id"]:
        raise DataError(f"{name}: no agent tracks to write")
    tracks = table_from_columns("tracks", {k: np.concatenate(v) for k, v in cols.items()})
    with_camera = [sc.scene_id for sc in scenes if sc.camera is not None]
    cameras = None
    if with_camera and len(with_camera) < len(scenes):
        other = next(sc.scene_id for sc in scenes if sc.camera is None)
        raise DataError(f"{name}: scene {with_camera[0]} has a camera and {other} has none; give every sequence "
                        "a camera pose, or none")
    if with_camera:
        parts = [cameras_columns(sc.scene_id, np.array([-1]), sc.camera.K, sc.camera.R[None], sc.camera.t[None],
                                 sc.camera.width, sc.camera.height) for sc in scenes]
        cameras = table_from_columns("cameras", {k: np.concatenate([p[k] for p in parts]) for k in parts[0]})
    meta = DatasetMeta(name=name, source=source, source_version=source_version, hz=float(hz), splits=splits,
                       config=config, noise=noise, camera_mode="static" if cameras is not None else "unknown",
                       created_with=created_with(),
                       extra={"image_size": [int(image_size[0]), int(image_size[1])], **(extra or {})})
    meta.validate()
    return Dataset(meta=meta, agents=table_from_columns("agents", {k: np.asarray(v) for k, v in agents.items()}),
                   tracks=tracks, cameras=cameras)


def finish_scenes(scenes: list[SceneData], cfg) -> tuple[list[SceneData], dict[str, list[str]]]:
    """The import config's optional synthetic GPS noise, then its split protocol.

    With ``[noise.gps]``, each agent's sensor track (e.g. JRDB's box centres) gets the
    generator's GPS noise on top, seeded by (task seed, scene, agent).
    """
    from oostraj_bench.datasets.splits import apply_protocol

    length = cfg.windows.t_obs + cfg.windows.t_pred
    if not any(len(sc.t) >= length for sc in scenes):
        frames, agent, scene = longest_track(scenes)
        raise DataError(f"{cfg.task.name}: no sequence has {length} frames ({cfg.windows.t_obs} + {cfg.windows.t_pred}) "
                        f"for a window; the longest track is {frames} frames ({agent} of {scene})")
    if cfg.noise.get("gps"):
        scenes = [add_gps_noise(sc, cfg.noise["gps"], cfg.task.seed, k) for k, sc in enumerate(scenes)]
    return apply_protocol(scenes, cfg.protocol.name, length=length, stride=cfg.windows.stride,
                          test_fraction=cfg.protocol.test_fraction, fractions=tuple(cfg.protocol.split_fractions),
                          seed=cfg.task.seed)


def add_gps_noise(scene: SceneData, gps: dict[str, Any], seed: int, scene_index: int) -> SceneData:
    """``scene`` with GPS noise (:func:`oostraj_bench.geometry.noise.simulate_gps`) added to every sensor track."""
    from oostraj_bench.infra.config import from_dict
    from oostraj_bench.geometry.noise import GpsNoiseConfig, simulate_gps

    conf = from_dict(GpsNoiseConfig, gps, "noise.gps")
    agents = []
    for j, a in enumerate(scene.agents):
        rng = np.random.default_rng([seed, scene_index, j])
        t = scene.t[a.frames]
        lin, near = simulate_gps(t, a.sensor, conf, rng)
        agents.append(replace(a, sensor=lin, sensor_nearest=near, world=a.world if a.world is not None else a.sensor.copy()))
    return SceneData(scene.scene_id, scene.t, agents, scene.camera)


def longest_track(scenes: list[SceneData]) -> tuple[int, str, str]:
    """``(frames, agent_id, scene_id)`` of the longest agent track of ``scenes`` (frames from its
    first to its last, gaps included); ``(0, "", "")`` where there is none."""
    best = (0, "", "")
    for sc in scenes:
        for a in sc.agents:
            n = int(a.frames[-1] - a.frames[0] + 1) if len(a.frames) else 0
            if n > best[0]:
                best = (n, a.agent_id, sc.scene_id)
    return best


def check_imported_windows(ds: Dataset, cfg, scenes: list[SceneData]) -> int:
    """The number of windows of ``ds`` over all splits under the import config's window spec; a
    one-line :class:`DataError` where there is none, naming the longest track found."""
    from oostraj_bench.data.windows import count_windows

    spec = cfg.windows
    n = sum(count_windows(ds, split, spec, cfg.task.seed) for split in ("train", "val", "test")
            if ds.meta.splits.get(split))
    if n == 0:
        frames, agent, scene = longest_track(scenes)
        raise DataError(f"{cfg.task.name}: the import gives no window of {spec.t_obs} + {spec.t_pred} frames with a "
                        f"target and {spec.min_context} context agents; the longest track is {frames} frames "
                        f"({agent} of {scene}) at {ds.meta.hz:g} Hz")
    return n
