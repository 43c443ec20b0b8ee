"""The generation pipeline on real SUMO scenes: determinism, workers, config errors, content."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pyarrow.compute as pc
import pytest

from oostraj_bench.generators.pipeline import generate, split_scenes
from oostraj_bench.generators.scene_draws import scene_seed
from oostraj_bench.generators.task_config import parse_config
from oostraj_bench.infra.errors import ConfigError
from oostraj_bench.data.storage import read_dataset

FILES = ("agents.parquet", "tracks.parquet", "cameras.parquet", "dataset.json")


def test_dataset_is_valid_and_sensible(tiny_dataset: Path) -> None:
    ds = read_dataset(tiny_dataset)
    assert ds.meta.source == "sumo" and ds.meta.camera_mode == "static" and ds.meta.hz == 10.0
    assert ds.meta.source_version.startswith("1.")
    assert sum(len(v) for v in ds.meta.splits.values()) == 3
    types = set(ds.agents.column("type").to_pylist())
    assert types == {"pedestrian", "vehicle"}
    tr = ds.tracks
    assert pc.sum(tr["visible"]).as_py() > 0 and pc.sum(tr["in_image"]).as_py() > pc.sum(tr["visible"]).as_py()
    err = np.hypot(tr["sensor_x"].to_numpy() - tr["world_x"].to_numpy(), tr["sensor_y"].to_numpy() - tr["world_y"].to_numpy())
    assert 1.0 < np.sqrt(np.mean(err ** 2)) < 6.0, "GPS error of a few metres"
    vis = tr.filter(tr["visible"])
    cx = vis["box_x"].to_numpy() + vis["box_w"].to_numpy() / 2
    assert ((cx >= 0) & (cx < 1280)).all()
    assert ds.cameras.num_rows == 3 and set(ds.cameras["frame"].to_pylist()) == {-1}
    assert ds.meta.config["visibility"]["max_occlusion"] == 0.5 and ds.meta.config["camera"]["width"] == 1280


def test_same_seed_same_bytes_with_any_number_of_workers(tiny_dataset: Path, tiny_config: dict, tmp_path: Path) -> None:
    out = tmp_path / "again"
    generate(tiny_config, out, workers=2, progress=False)
    for f in FILES:
        assert (out / f).read_bytes() == (tiny_dataset / f).read_bytes(), f


def test_other_seed_other_data(tiny_dataset: Path, tiny_config: dict, tmp_path: Path) -> None:
    cfg = copy.deepcopy(tiny_config)
    cfg["task"]["seed"] = 8
    cfg["task"]["n_scenes"] = 3
    out = tmp_path / "other"
    generate(cfg, out, progress=False)
    assert read_dataset(out).meta.content_hash != read_dataset(tiny_dataset).meta.content_hash


@pytest.mark.parametrize(
    "patch,match",
    [
        ({"task": {"n_scenes": 0}}, "task.n_scenes"),
        ({"noise": {"gps": {"sigma_white_m": -1.0}}}, "noise.gps.sigma_white_m"),
        ({"camera": {"mount_height_m": 0.0}}, "camera.mount_height_m"),
        ({"camera": {"zoom": 2}}, "camera.zoom: unknown key"),
        ({"sumo": {"grid_number": 1}}, "sumo.grid_number"),
        ({"lidar": {}}, "lidar: unknown table"),
        ({"windows": {"stride": 0}}, "windows.stride"),
        ({"noise": {"sensor": "lidar"}}, "noise.sensor"),
        ({"noise": {"odometry": {"sigma_scale_frac": -1.0}}}, "noise.odometry.sigma_scale_frac"),
        ({"noise": {"radar": {}}}, "noise.radar: unknown key"),
    ],
)
def test_bad_config_is_refused_with_the_key(tiny_config: dict, patch: dict, match: str, tmp_path: Path) -> None:
    cfg = copy.deepcopy(tiny_config)
    for table, values in patch.items():
        if isinstance(cfg.get(table), dict) and values:
            for k, v in values.items():
                if isinstance(v, dict):
                    cfg[table].setdefault(k, {}).update(v)
                else:
                    cfg[table][k] = v
        else:
            cfg[table] = values
    with pytest.raises(ConfigError, match=match):
        generate(cfg, tmp_path / "x", progress=False)
    assert not (tmp_path / "x").exists()


def test_scene_seeds_and_splits() -> None:
    seeds = [scene_seed(2024, i) for i in range(50)]
    assert len(set(seeds)) == 50 and seeds == [scene_seed(2024, i) for i in range(50)]
    sp = split_scenes([f"s{i}" for i in range(10)], (0.5, 0.1, 0.4))
    assert [len(sp[k]) for k in ("train", "val", "test")] == [5, 1, 4]
    assert parse_config({"task": {"name": "x"}}).camera.width == 1280


def test_odometry_sensor(tiny_config: dict, tmp_path: Path) -> None:
    cfg = copy.deepcopy(tiny_config)
    cfg["noise"] = {"sensor": "odometry", "odometry": {"sigma_speed_frac": 0.1}}
    cfg["task"]["n_scenes"] = 3
    out = tmp_path / "odo"
    generate(cfg, out, progress=False)
    ds = read_dataset(out)
    assert ds.meta.noise["sensor"] == "odometry" and ds.meta.noise["odometry"]["sigma_speed_frac"] == 0.1
    tr = ds.tracks
    sx, sy = tr["sensor_x"].to_numpy(), tr["sensor_y"].to_numpy()
    wx, wy = tr["world_x"].to_numpy(), tr["world_y"].to_numpy()
    np.testing.assert_array_equal(sx, tr["sensor_nearest_x"].to_numpy())
    agent = tr["agent_id"].to_numpy(zero_copy_only=False).astype(str)
    scene = tr["scene_id"].to_numpy(zero_copy_only=False).astype(str)
    key = np.char.add(scene, agent)
    first = np.r_[True, key[1:] != key[:-1]]
    np.testing.assert_allclose(sx[first], wx[first])
    np.testing.assert_allclose(sy[first], wy[first])
    assert np.hypot(sx - wx, sy - wy).max() > 0.1


def test_ego_camera_moves_with_its_vehicle(tiny_config: dict, tmp_path: Path) -> None:
    from oostraj_bench.geometry.camera import box_corners, project_boxes
    from oostraj_bench.data.schema import CAMERA_ROTATION

    cfg = copy.deepcopy(tiny_config)
    cfg["camera"] = {"mode": "ego", "mount_height_m": 1.6, "pitch_deg": 3.0}
    out = tmp_path / "ego"
    generate(cfg, out, progress=False)
    ds = read_dataset(out)
    assert ds.meta.camera_mode == "ego"
    cams = ds.cameras.filter(pc.equal(ds.cameras["scene_id"], "s0000"))
    tr = ds.tracks.filter(pc.equal(ds.tracks["scene_id"], "s0000"))
    frames = cams["frame"].to_numpy()
    assert (frames >= 0).all() and np.array_equal(frames, np.arange(frames[0], frames[0] + len(frames)))
    assert set(tr["frame"].to_numpy()) <= set(frames), "the scene is cut to the carrier's frames"
    R = np.stack([cams[c].to_numpy() for c in CAMERA_ROTATION], axis=-1).reshape(-1, 3, 3)
    t = np.stack([cams[c].to_numpy() for c in ("t1", "t2", "t3")], axis=-1)
    centres = -np.einsum("fji,fj->fi", R, t)
    assert np.ptp(centres[:, 0]) + np.ptp(centres[:, 1]) > 5.0, "the camera moves"
    np.testing.assert_allclose(centres[:, 2], 1.6)
    ids = set(ds.agents.filter(pc.equal(ds.agents["scene_id"], "s0000"))["agent_id"].to_pylist())
    assert set(tr["agent_id"].to_pylist()) <= ids
    # Every box is the projection by the camera of its own frame.
    ag = {r["agent_id"]: r for r in ds.agents.filter(pc.equal(ds.agents["scene_id"], "s0000")).to_pylist()}
    rows = tr.slice(0, 200).to_pylist()
    K = np.array([[528.365, 0, 638.925], [0, 527.925, 359.28], [0, 0, 1.0]])
    for r in rows[::20]:
        f = int(np.flatnonzero(frames == r["frame"])[0])
        a = ag[r["agent_id"]]
        box, _ = project_boxes(box_corners(r["world_x"], r["world_y"], r["heading"], a["length"], a["width"], a["height"]),
                               K, R[f], t[f])
        np.testing.assert_allclose(box, [r["box_x"], r["box_y"], r["box_w"], r["box_h"]], rtol=1e-9, equal_nan=True)


def test_buildings_hide_agents(tiny_config: dict, tmp_path: Path) -> None:
    from oostraj_bench.data.samples import WindowSpec
    from oostraj_bench.data.windows import build_windows

    cfg = copy.deepcopy(tiny_config)
    cfg["buildings"] = {"enabled": True}
    out = tmp_path / "bld"
    generate(cfg, out, progress=False)
    ds = read_dataset(out)
    tr = ds.tracks
    bld = tr["occlusion_building"].to_numpy(zero_copy_only=False)
    occ = tr["occlusion"].to_numpy(zero_copy_only=False)
    inimg = tr["in_image"].to_numpy(zero_copy_only=False)
    assert np.isnan(bld[~inimg]).all() and (bld[inimg] > 0.5).mean() > 0.01
    assert (occ[inimg] >= bld[inimg] - 1e-6).all(), "buildings are part of the occlusion"
    vis = tr["visible"].to_numpy(zero_copy_only=False)
    assert (occ[vis] < 0.5).all()
    b = np.asarray(ds.meta.extra["buildings"]["s0000"])
    assert b.shape[1] == 5 and len(b) > 10
    cams = ds.cameras.filter(pc.equal(ds.cameras["scene_id"], "s0000")).to_pylist()[0]
    R = np.array([cams[f"r{i}{j}"] for i in (1, 2, 3) for j in (1, 2, 3)]).reshape(3, 3)
    c = -R.T @ np.array([cams["t1"], cams["t2"], cams["t3"]])
    assert not ((b[:, 0] <= c[0]) & (c[0] <= b[:, 2]) & (b[:, 1] <= c[1]) & (c[1] <= b[:, 3])).any()
    reasons = set()
    for split in ("train", "val", "test"):
        reasons |= set(build_windows(ds, split, WindowSpec(t_obs=30, t_pred=20, stride=10, max_context=6), 7).truth.reason)
    assert "building" in reasons


HIGHWAY = {
    "task": {"name": "synth-highway-ego-mini", "source": "highway-env", "seed": 3, "n_scenes": 3,
             "split_fractions": [0.34, 0.33, 0.33]},
    "highway": {"lanes_count": 3, "vehicles_count": 20, "duration_s": 25.0, "warmup_s": 2.0},
    "camera": {"mode": "ego", "mount_height_m": 1.5, "pitch_deg": 2.0, "forward_m": 2.0},
    "windows": {"t_obs": 30, "t_pred": 20, "stride": 10, "max_context": 6, "min_context": 1},
}


def test_highway_env_scenes(tmp_path: Path) -> None:
    from oostraj_bench.data.samples import WindowSpec
    from oostraj_bench.data.windows import build_windows

    out = tmp_path / "hw"
    generate(copy.deepcopy(HIGHWAY), out, workers=2, progress=False)
    ds = read_dataset(out)
    assert ds.meta.source == "highway-env" and ds.meta.camera_mode == "ego" and ds.meta.hz == 10.0
    assert set(ds.agents["type"].to_pylist()) == {"vehicle"}
    tr = ds.tracks.filter(pc.equal(ds.tracks["scene_id"], "s0000"))
    assert tr.num_rows == 20 * 250, "highway-env's 20 vehicles besides the ego (the camera's carrier) x 250 frames"
    x = tr["world_x"].to_numpy()
    same = tr["agent_id"].to_numpy(zero_copy_only=False)
    same = same[1:] == same[:-1]
    assert np.abs(np.diff(x)[same]).max() < 4.0, "smooth at 10 Hz: under 40 m/s between frames"
    assert (tr["visible"].to_numpy(zero_copy_only=False)).any()
    w = build_windows(ds, "train", WindowSpec(t_obs=30, t_pred=20, stride=10, max_context=6, min_context=1), 3)
    assert len(w) > 0 and w.truth.camera_P is not None
    generate(copy.deepcopy(HIGHWAY), tmp_path / "again", workers=1, progress=False)
    for f in FILES:
        assert (out / f).read_bytes() == (tmp_path / "again" / f).read_bytes(), f


@pytest.mark.parametrize(
    "patch,match",
    [
        ({"camera": {"mode": "static"}}, "camera.mode: expected 'ego'"),
        ({"sumo": {}}, "sumo: this table is for another source"),
        ({"highway": {"step_s": 0.5}}, "highway.step_s"),
        ({"task": {"source": "carla"}}, "task.source"),
    ],
)
def test_highway_config_errors(patch: dict, match: str, tmp_path: Path) -> None:
    cfg = copy.deepcopy(HIGHWAY)
    for table, values in patch.items():
        cfg.setdefault(table, {}).update(values)
    with pytest.raises(ConfigError, match=match):
        generate(cfg, tmp_path / "x", progress=False)
