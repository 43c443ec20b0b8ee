"""The moving camera's own signals in ``Inputs`` (issue 12): the carrier's noisy GPS and odometry
over the observation and its traffic-free plan over the future; the target range bound."""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from oostraj_bench.infra.errors import ConfigError, DataError, GenerationError
from oostraj_bench.data.storage import read_dataset
from oostraj_bench.data.samples import window_spec
from oostraj_bench.data.windows import build_windows

#: A small moving-camera task: the SUMO source's dedicated carrier, ego inputs, a 60 m target range.
TINY_EGO = {
    "task": {"name": "tiny-ego", "seed": 5, "n_scenes": 3, "split_fractions": [0.34, 0.33, 0.33]},
    "sumo": {"grid_number": 3, "grid_length": 100.0, "duration_s": 15.0, "warmup_s": 20.0,
             "pedestrian_period_s": 1.0, "vehicle_period_s": 2.0, "carrier_s": 30.0,
             "traffic_lights": False},
    "camera": {"mode": "ego", "carrier": "veh:carrier", "ego_inputs": True, "mount_height_m": 1.6,
               "pitch_deg": 3.0, "forward_m": 1.0},
    "visibility": {"max_range_m": 50.0, "max_occlusion": 0.5},
    "noise": {"gps": {"sigma_white_m": 1.0, "sigma_bias_m": 1.5},
              "odometry": {"sigma_speed_frac": 0.02, "sigma_scale_frac": 0.01, "sigma_heading_rad": 0.005,
                           "sigma_gyro_bias_rad_s": 0.002}},
    "windows": {"t_obs": 30, "t_pred": 20, "stride": 10, "max_context": 6, "min_context": 1,
                "max_target_range_m": 60.0},
}


@pytest.fixture(scope="module")
def ego_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from oostraj_bench.generators.pipeline import generate

    out = tmp_path_factory.mktemp("ego") / "data"
    generate(copy.deepcopy(TINY_EGO), out, workers=1, progress=False)
    return out


def _windows(path: Path, split: str = "train"):
    ds = read_dataset(path)
    return ds, build_windows(ds, split, window_spec(ds.meta.config), ds.meta.config["task"]["seed"])


def _centres(P: np.ndarray) -> np.ndarray:
    """Camera centres (B, T, 3) of projection matrices (B, T, 3, 4)."""
    M, p = P[..., :3].astype(np.float64), P[..., 3].astype(np.float64)
    return -np.einsum("btij,btj->bti", np.linalg.inv(M), p)


def test_a_moving_camera_task_gives_the_carriers_own_signals(ego_data: Path) -> None:
    ds, ws = _windows(ego_data)
    i, T, Tp = ws.inputs, 30, 20
    assert len(ws) > 0
    assert i.ego_sensor.shape == (len(ws), T, 2) and i.ego_odometry.shape == (len(ws), T, 2)
    assert i.ego_plan.shape == (len(ws), Tp, 3)
    assert all(a.dtype == np.float32 and np.isfinite(a).all() for a in (i.ego_sensor, i.ego_odometry, i.ego_plan))
    centre = _centres(ws.truth.camera_P)
    err = np.linalg.norm(i.ego_sensor - centre[:, :T, :2], axis=-1)
    assert 0.5 < np.sqrt(np.mean(err ** 2)) < 6.0             # GPS noise (~1.8 m per axis), not the truth
    true_speed = np.linalg.norm(np.diff(centre[:, :T, :2], axis=1), axis=-1) / i.dt
    assert np.median(np.abs(i.ego_odometry[:, 1:-1, 0] - true_speed[:, 1:])) < 0.3   # speed, m/s
    assert np.median(true_speed) > 2.0                         # the dedicated carrier keeps driving
    assert "odometry" in ds.meta.noise and "gps" in ds.meta.noise


def test_the_plan_is_the_one_made_at_the_last_observed_frame_in_the_body_frame(ego_data: Path) -> None:
    ds, ws = _windows(ego_data)
    i, T = ws.inputs, 30
    cams = ds.cameras.to_pandas()
    for b in range(0, len(ws), max(1, len(ws) // 5)):
        row = cams[(cams.scene_id == ws.truth.scene_id[b]) & (cams.frame == ws.truth.start[b] + T - 1)]
        stored = np.asarray(row.ego_plan.iloc[0], np.float32).reshape(-1, 3)[:20]
        np.testing.assert_array_equal(i.ego_plan[b], stored)
    # in the body frame: the plan starts near (0, 0) and runs forward (x), not sideways
    assert np.all(np.abs(i.ego_plan[:, 0, :2]) < 2.5)
    fwd, left = i.ego_plan[:, -1, 0], i.ego_plan[:, -1, 1]
    assert np.median(fwd) > 5.0 and np.median(np.abs(left)) < np.median(fwd)


def test_the_plan_knows_nothing_of_the_other_agents(ego_data: Path) -> None:
    """The ego columns are a function of the carrier's own track, desired speed and route: the
    same with every other agent removed from the recording."""
    from oostraj_bench.generators.scene_tables import ego_columns
    from oostraj_bench.generators.task_config import parse_config
    from oostraj_bench.generators.recorded import RecordedTracks

    cfg = parse_config(copy.deepcopy(TINY_EGO))
    rng = np.random.default_rng(0)
    n, F = 4, 60
    t = np.arange(F) * 0.1
    rows_a = np.repeat(np.arange(n), F)
    x = np.concatenate([8.0 * t + k for k in range(n)])
    y = np.concatenate([rng.normal(0, 1) + 0 * t for _ in range(n)])
    rec = RecordedTracks(agent_id=np.array([f"veh:{k}" for k in range(n)]), agent_type=np.full(n, "vehicle"),
                         length=np.full(n, 4.5), width=np.full(n, 1.8), height=np.full(n, 1.5),
                         row_agent=rows_a.astype(np.int32), row_frame=np.tile(np.arange(F, dtype=np.int32), n),
                         x=x, y=y, heading=np.zeros(n * F), n_frames=F, sumo_version="t", junctions=np.zeros((0, 2)),
                         carrier=1, carrier_desired_speed=np.full(F, 10.0))
    own = rec.row_agent == 1
    alone = dataclasses.replace(rec, row_agent=rec.row_agent[own] * 0, row_frame=rec.row_frame[own], x=rec.x[own],
                                y=rec.y[own], heading=rec.heading[own], agent_id=rec.agent_id[1:2])
    a = ego_columns(rec, own, cfg, 3, 1)
    b = ego_columns(alone, np.ones(F, bool), cfg, 3, 1)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


def test_targets_lie_within_the_range_bound(ego_data: Path) -> None:
    _, ws = _windows(ego_data)
    centre = _centres(ws.truth.camera_P)[:, 29, :2]
    d = np.linalg.norm(ws.truth.world_obs[:, -1].astype(np.float64) - centre, axis=-1)
    assert d.max() <= 60.0 + 1e-3
    _, test = _windows(ego_data, "test")
    assert len(test) > 0


def test_a_static_camera_gives_no_ego_inputs(tiny_dataset: Path) -> None:
    _, ws = _windows(tiny_dataset)
    assert ws.inputs.ego_sensor is None and ws.inputs.ego_odometry is None and ws.inputs.ego_plan is None


def test_ego_inputs_on_a_static_camera_are_refused_naming_the_key() -> None:
    from oostraj_bench.generators.task_config import parse_config

    cfg = copy.deepcopy(TINY_EGO)
    cfg["camera"] = {"mode": "static", "ego_inputs": True}
    with pytest.raises(ConfigError, match=r"^camera\.ego_inputs: expected false unless camera\.mode = 'ego'"):
        parse_config(cfg)
    cfg["camera"] = {"mode": "static", "carrier": "veh:carrier"}
    with pytest.raises(ConfigError, match=r"^camera\.carrier:"):
        parse_config(cfg)


def test_a_carrier_that_cannot_be_found_is_one_line_naming_the_key(tmp_path: Path) -> None:
    from oostraj_bench.generators.pipeline import generate

    cfg = copy.deepcopy(TINY_EGO)
    cfg["sumo"]["carrier_s"] = 0.0            # no dedicated carrier: 'veh:carrier' is not in the scene
    with pytest.raises(GenerationError, match=r"camera\.carrier: no agent 'veh:carrier' in scene s0000") as e:
        generate(cfg, tmp_path / "out", progress=False)
    assert "\n" not in str(e.value)
    assert not (tmp_path / "out").exists()


def test_a_target_range_that_leaves_no_window_is_one_line_naming_the_key(ego_data: Path, tmp_path: Path) -> None:
    from oostraj_bench.data.windows import check_task_windows

    ds = read_dataset(ego_data)
    spec = dataclasses.replace(window_spec(ds.meta.config), max_target_range_m=0.5)
    with pytest.raises(DataError, match=r"windows\.max_target_range_m = 0\.5 m") as e:
        check_task_windows(ds, spec, 0)
    assert "\n" not in str(e.value)
    no_cam = dataclasses.replace(ds, cameras=None)
    with pytest.raises(DataError, match=r"^windows\.max_target_range_m: scene 's0\d+' has no known camera"):
        build_windows(no_cam, "train", spec, 0)


def test_the_range_bound_is_checked_in_the_config() -> None:
    with pytest.raises(ConfigError, match=r"^windows\.max_target_range_m: expected a distance >= 0 m"):
        window_spec({"windows": {"max_target_range_m": -1}})


def test_the_box_scale_bound_keeps_only_targets_no_larger_than_the_image(ego_data: Path) -> None:
    ds = read_dataset(ego_data)
    spec = window_spec(ds.meta.config)
    seed = ds.meta.config["task"]["seed"]
    loose = build_windows(ds, "train", dataclasses.replace(spec, max_box_scale=0.0), seed)
    tight = build_windows(ds, "train", dataclasses.replace(spec, max_box_scale=0.05), seed)
    box = np.concatenate([tight.truth.box_obs, tight.truth.box_future], axis=1)
    assert len(tight) > 0 and (box[..., 2] <= 0.05 * 1280).all() and (box[..., 3] <= 0.05 * 720).all()
    big = np.concatenate([loose.truth.box_obs, loose.truth.box_future], axis=1)
    assert len(tight) < len(loose) and ((big[..., 2] > 64) | (big[..., 3] > 36)).any(axis=1).sum() > 0
    with pytest.raises(ConfigError, match=r"^windows\.max_box_scale: expected a scale >= 0"):
        window_spec({"windows": {"max_box_scale": -0.5}})
