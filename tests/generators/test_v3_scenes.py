"""The v3 scene rules (issue 24): several road networks with val/test scenes on maps no training
scene uses, per-scene rigs with the intrinsics given to models, world transforms with buildings,
GPS error shared by nearby receivers, and a share of pedestrians without a phone. The generated
task here is tiny (4 short scenes on 3 small maps), so that every rule is checked on real SUMO
output in seconds."""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from oostraj_bench.data.samples import window_spec
from oostraj_bench.data.storage import read_dataset
from oostraj_bench.data.windows import build_windows
from oostraj_bench.geometry.noise import GpsNoiseConfig, shared_gps_field
from oostraj_bench.infra.errors import ConfigError
from oostraj_bench.generators.annotate import phone_carriers, stored_buildings
from oostraj_bench.generators.camera_rig import CameraConfig, draw_rig
from oostraj_bench.generators.maps import draw_maps, map_counts
from oostraj_bench.generators.pipeline import draw_task, generate
from oostraj_bench.generators.scene_draws import SceneDraw, WorldTransform
from oostraj_bench.generators.scene_tables import scene_tables
from oostraj_bench.generators.sumo_config import SumoGridConfig
from oostraj_bench.generators.task_config import parse_config

from conftest import TINY_CONFIG

#: A v3-shaped tiny task: 3 maps (one per split), per-scene rigs, shared GPS error, half the
#: pedestrians with a phone, the intrinsics in the inputs.
V3_TINY = copy.deepcopy(TINY_CONFIG)
V3_TINY["task"].update(name="tiny-v3-test", n_scenes=4, split_fractions=[0.5, 0.25, 0.25], world_transform=True,
                       float_grid=True, float_grid_exact=True)
V3_TINY["sumo"].update(maps=3, map_grid_number=[2, 3], map_grid_length=[70.0, 110.0], map_irregular=0.0,
                       map_split=[0.34, 0.33, 0.33], pedestrian_period_s=1.0)
V3_TINY["camera"] = {"placement": "continuous", "yaw_jitter_deg": 30.0, "mount_height_range_m": [4.0, 9.0],
                     "pitch_range_deg": [8.0, 18.0], "roll_range_deg": [-3.0, 3.0], "focal_range_px": [420.0, 880.0]}
V3_TINY["noise"]["gps"].update(shared_sigma_m=2.5, phone_share=0.5)
V3_TINY["windows"].update(intrinsics=True, min_context=1)


@pytest.fixture(scope="module")
def v3_tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("v3tiny") / "data"
    generate(copy.deepcopy(V3_TINY), out, workers=1, progress=False)
    return out


# -- maps -----------------------------------------------------------------------------------------

def test_val_and_test_scenes_run_on_maps_no_training_scene_uses(v3_tiny: Path) -> None:
    ds = read_dataset(v3_tiny)
    maps = ds.meta.extra["maps"]
    split_of = {sid: split for split, ids in ds.meta.splits.items() for sid in ids}
    assert {m["split"] for m in maps.values()} == {"train", "val", "test"}
    for m in maps.values():
        assert all(split_of[s] == m["split"] for s in m["scenes"])
    on = [s for m in maps.values() for s in m["scenes"]]
    assert sorted(on) == sorted(split_of)                     # every scene on exactly one map
    # the maps differ: their grids or spacings are drawn per map
    assert len({(tuple(m["grid"]), tuple(m["spacing_m"])) for m in maps.values()}) == 3


def test_a_map_split_that_leaves_a_split_without_maps_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"^sumo\.map_split: .*val split without a map"):
        map_counts(3, (0.8, 0.01, 0.19))
    assert map_counts(24, (0.4, 0.15, 0.45)) == {"train": 10, "val": 3, "test": 11}
    with pytest.raises(ConfigError, match=r"^sumo\.map_split:"):
        SumoGridConfig(maps=4, map_grid_number=(2, 3), map_grid_length=(70.0, 90.0), map_split=(0.5, 0.5))


def test_maps_are_drawn_per_split_and_each_scene_of_a_split_is_on_one_of_its_maps() -> None:
    sumo = SumoGridConfig(maps=5, map_grid_number=(2, 4), map_grid_length=(60.0, 120.0), map_irregular=0.5,
                          map_split=(0.4, 0.2, 0.4))
    maps, scene_map = draw_maps(sumo, 11, {"train": [0, 1, 2], "val": [3], "test": [4, 5]})
    assert [m.split for m in maps] == ["train", "train", "val", "test", "test"]
    assert {i: maps[scene_map[i]].split for i in range(6)} == {0: "train", 1: "train", 2: "train", 3: "val",
                                                               4: "test", 5: "test"}
    for m in maps:
        assert len(m.streets) and np.all(np.hypot(*(m.streets[:, 1] - m.streets[:, 0]).T) > 1.0)
        if not m.irregular:   # a grid: nx (ny - 1) + ny (nx - 1) streets between its junctions
            assert len(m.junctions) == m.nx * m.ny
            assert len(m.streets) == m.nx * (m.ny - 1) + m.ny * (m.nx - 1)
    again, _ = draw_maps(sumo, 11, {"train": [0, 1, 2], "val": [3], "test": [4, 5]})
    assert [(m.nx, m.ny, m.lx, m.ly, m.net_seed) for m in again] == [(m.nx, m.ny, m.lx, m.ly, m.net_seed) for m in maps]
    held, _ = draw_maps(sumo, 11, {"train": [0, 1, 2], "val": [3], "test": [4, 5]}, test_seed=999)
    assert [m.net_seed for m in held[:3]] == [m.net_seed for m in maps[:3]]
    assert [m.net_seed for m in held[3:]] != [m.net_seed for m in maps[3:]]


def test_buildings_refuse_an_irregular_network_and_maps_refuse_what_needs_one_network() -> None:
    bad = copy.deepcopy(V3_TINY)
    bad["sumo"]["map_irregular"] = 0.5
    bad["camera"] = {"mode": "ego"}
    bad["buildings"] = {"enabled": True}
    with pytest.raises(ConfigError, match=r"^buildings\.enabled: expected false with an irregular"):
        parse_config(bad)
    sep = copy.deepcopy(V3_TINY)
    sep["camera"].update(min_separation_m=10.0, min_separation_deg=20.0)
    with pytest.raises(ConfigError, match=r"^camera\.min_separation_m: expected 0 with sumo\.maps"):
        parse_config(sep)


# -- rigs and intrinsics --------------------------------------------------------------------------

def test_every_scene_has_its_own_rig_within_the_ranges_and_models_get_its_intrinsics(v3_tiny: Path) -> None:
    ds = read_dataset(v3_tiny)
    cams = ds.cameras
    fx = cams.column("fx").to_numpy()
    height = -np.einsum("cji,cj->ci", np.stack([cams.column(f"r{i}{j}").to_numpy() for i in (1, 2, 3)
                                                 for j in (1, 2, 3)], -1).reshape(-1, 3, 3),
                        np.stack([cams.column(f"t{k}").to_numpy() for k in (1, 2, 3)], -1))[:, 2]
    assert len(np.unique(fx)) == len(fx) == 4
    assert np.all((420.0 <= fx) & (fx <= 880.0)) and np.all((4.0 - 1e-6 <= height) & (height <= 9.0 + 1e-6))
    spec = window_spec(ds.meta.config)
    w = build_windows(ds, "train", spec, ds.meta.task_seed)
    K = {sid: k for sid, k in zip(cams.column("scene_id").to_pylist(), fx)}
    assert w.inputs.camera_K is not None and w.inputs.camera_K.shape == (len(w), 3, 3)
    np.testing.assert_allclose(w.inputs.camera_K[:, 0, 0], [K[s] for s in w.truth.scene_id], rtol=1e-6)
    # the intrinsics, never the pose: the model's K times nothing it is given makes the projection
    assert np.all(w.inputs.camera_K[:, 2] == np.array([0.0, 0.0, 1.0], np.float32))


def test_rig_draws_stay_in_their_ranges_and_keep_the_ratio_of_the_focal_lengths() -> None:
    cam = CameraConfig(fx=500.0, fy=510.0, mount_height_range_m=(3.0, 5.0), pitch_range_deg=(5.0, 9.0),
                       focal_range_px=(400.0, 600.0))
    rigs = np.array([draw_rig(cam, np.random.default_rng(i)) for i in range(200)])
    assert np.all((3.0 <= rigs[:, 0]) & (rigs[:, 0] <= 5.0)) and np.all((5.0 <= rigs[:, 1]) & (rigs[:, 1] <= 9.0))
    assert np.all(rigs[:, 2] == 0.0)                       # no roll range: the fixed roll
    np.testing.assert_allclose(rigs[:, 4] / rigs[:, 3], 510.0 / 500.0)
    assert rigs[:, 3].std() > 40.0                          # drawn, not the nominal 500


@pytest.mark.parametrize("key, value, message", [
    ("mount_height_range_m", (-1.0, 3.0), r"^camera\.mount_height_range_m: .*under or on the ground"),
    ("pitch_range_deg", (-40.0, 10.0), r"^camera\.pitch_range_deg: .*sees only sky"),
    ("focal_range_px", (600.0, 400.0), r"^camera\.focal_range_px: expected \[min, max\] with min <= max"),
])
def test_a_rig_range_under_ground_or_at_the_sky_is_refused(key, value, message) -> None:
    with pytest.raises(ConfigError, match=message):   # one line naming the key
        CameraConfig(**{key: value})
    with pytest.raises(ConfigError, match=r"^camera\.placement: expected no per-scene rig ranges with 'fixed'"):
        CameraConfig(placement="fixed", pitch_range_deg=(5.0, 10.0))


# -- world frames with buildings ------------------------------------------------------------------

def test_a_world_transform_moves_the_buildings_and_changes_no_box_visibility_or_occlusion() -> None:
    config = copy.deepcopy(TINY_CONFIG)
    config["task"]["name"] = "tiny-buildings"
    config["camera"] = {"mode": "ego"}
    config["buildings"] = {"enabled": True}
    config["noise"]["gps"]["multipath_near_m"] = 5.0
    cfg = parse_config(config)
    rec = cfg.source.record(cfg.scene, 5, "s0000")
    plain = scene_tables(rec, cfg, "s0000", 5, draw=SceneDraw(0, "train", 5))
    world = WorldTransform(1.1, 250.0, -80.0)
    moved = scene_tables(rec, cfg, "s0000", 5, draw=SceneDraw(0, "train", 5, world=world))
    a, b = plain["tracks"], moved["tracks"]
    for name in ("box_x", "box_y", "box_w", "box_h"):
        np.testing.assert_allclose(b[name], a[name], atol=1e-6, rtol=1e-9)
    for name in ("visible", "in_image"):
        assert np.array_equal(a[name], b[name])
    np.testing.assert_allclose(b["occlusion_building"], a["occlusion_building"], atol=1e-9)
    assert np.nanmax(a["occlusion_building"]) > 0.5                    # the buildings do hide agents
    x, y = world.xy(a["world_x"], a["world_y"])
    np.testing.assert_allclose(b["world_x"], x, atol=1e-6)
    np.testing.assert_allclose(b["world_y"], y, atol=1e-6)
    # stored footprints: the plain boxes' corners carried by the transform
    assert plain["buildings"].shape[1] == 5 and moved["buildings"].shape[1] == 9
    np.testing.assert_allclose(moved["buildings"], stored_buildings(plain["buildings"], world))
    cx, cy = world.xy(plain["buildings"][:, 0], plain["buildings"][:, 1])
    np.testing.assert_allclose(moved["buildings"][:, 0:2], np.stack([cx, cy], -1))


# -- sensors --------------------------------------------------------------------------------------

def test_the_shared_gps_error_is_shared_by_near_receivers_only() -> None:
    cfg = GpsNoiseConfig(shared_sigma_m=2.5, shared_length_m=200.0, shared_tau_s=60.0)
    near, far, same_t = [], [], []
    for seed in range(300):
        field = shared_gps_field(cfg, 0.0, 100.0, np.random.default_rng(seed))
        e = field(np.array([10.0, 10.0, 10.0, 90.0]), np.array([[0.0, 0.0], [5.0, 0.0], [2000.0, 0.0], [0.0, 0.0]]))
        near.append((e[0], e[1]))
        far.append((e[0], e[2]))
        same_t.append((e[0], e[3]))
    near, far, same_t = (np.array(v) for v in (near, far, same_t))
    corr = lambda p: np.corrcoef(p[:, 0, 0], p[:, 1, 0])[0, 1]  # noqa: E731
    assert corr(near) > 0.95 and abs(corr(far)) < 0.2
    assert 0.1 < corr(same_t) < 0.6                             # 80 s apart: exp(-80 / 60) = 0.26
    assert 2.1 < near[:, 0].std() < 2.9                         # per-axis sigma 2.5 m
    assert shared_gps_field(GpsNoiseConfig(), 0.0, 10.0, np.random.default_rng(0)) is None


def test_pedestrians_without_a_phone_are_never_targets_or_context(v3_tiny: Path) -> None:
    ds = read_dataset(v3_tiny)
    tr = ds.tracks
    key = lambda t: np.char.add(t.column("scene_id").to_numpy(zero_copy_only=False).astype(str),  # noqa: E731
                                np.char.add("/", t.column("agent_id").to_numpy(zero_copy_only=False).astype(str)))
    has = np.isfinite(tr.column("sensor_x").to_numpy())
    rows = key(tr)
    without = set(rows[~has].tolist())
    assert without and without.isdisjoint(set(rows[has].tolist()))      # no phone: no fix on any row
    types = dict(zip(key(ds.agents).tolist(), ds.agents.column("type").to_pylist()))
    assert {types[a] for a in without} == {"pedestrian"}                   # vehicles always carry one
    spec = window_spec(ds.meta.config)
    for split in ("train", "test"):
        w = build_windows(ds, split, spec, ds.meta.task_seed)
        ids = np.char.add(w.truth.scene_id.astype(str), np.char.add("/", w.truth.target_id.astype(str)))
        assert without.isdisjoint(ids.tolist())
        ctx = w.truth.context_id.astype(str)
        scenes = np.repeat(w.truth.scene_id.astype(str)[:, None], ctx.shape[1], axis=1)
        used = np.char.add(scenes, np.char.add("/", ctx))[ctx != ""]
        assert without.isdisjoint(used.tolist())
        assert np.isfinite(w.inputs.target_sensor).all()


def test_the_phone_share_is_a_seeded_share_of_the_pedestrians() -> None:
    types = np.array(["pedestrian"] * 4000 + ["vehicle"] * 50)
    carries = phone_carriers(types, 0.3, 4)
    assert carries[4000:].all() and abs(carries[:4000].mean() - 0.3) < 0.03
    assert np.array_equal(carries, phone_carriers(types, 0.3, 4))
    assert phone_carriers(types, 1.0, 4).all()
    with pytest.raises(ConfigError, match=r"^noise\.gps\.phone_share:"):
        GpsNoiseConfig(phone_share=0.0)


def test_the_new_keys_at_their_defaults_leave_the_stored_config_as_before() -> None:
    from oostraj_bench.generators.stored_config import normalize_config

    stored = normalize_config(copy.deepcopy(TINY_CONFIG))
    assert "phone_share" not in stored["noise"]["gps"] and "maps" not in stored["sumo"]
    assert "intrinsics" not in stored["windows"] and "focal_range_px" not in stored["camera"]
    v3 = normalize_config(copy.deepcopy(V3_TINY))
    assert v3["noise"]["gps"]["phone_share"] == 0.5 and v3["sumo"]["maps"] == 3 and v3["windows"]["intrinsics"]


def test_the_drawn_task_carries_its_maps_and_rigs_into_every_scene() -> None:
    cfg, _ = draw_task(parse_config(copy.deepcopy(V3_TINY)))
    assert len(cfg.maps) == 3
    for d in cfg.scenes:
        assert d.rig is not None and d.network is not None and d.map_index >= 0
        assert dataclasses.replace(cfg.scene, **d.network).maps == 0


def test_a_phone_share_that_leaves_no_window_is_refused_naming_the_key(tmp_path: Path) -> None:
    from oostraj_bench.infra.errors import DataError

    config = copy.deepcopy(TINY_CONFIG)
    config["task"].update(name="tiny-no-phones", n_scenes=3)
    config["sumo"]["vehicle_period_s"] = 3600.0                  # (almost) no vehicles: pedestrians only
    config["noise"]["gps"]["phone_share"] = 0.001
    with pytest.raises(DataError, match=r"^noise\.gps\.phone_share: 0\.001 of the pedestrians with a phone"):
        generate(config, tmp_path / "out", workers=1, progress=False)
    assert not (tmp_path / "out").exists()


def test_a_scaled_demand_gives_every_map_the_agents_per_metre_of_street_of_its_config() -> None:
    from oostraj_bench.generators.maps import nominal_street_length, street_length

    sumo = SumoGridConfig(maps=3, map_grid_number=(2, 4), map_grid_length=(60.0, 130.0), map_irregular=0.5,
                          map_split=(0.34, 0.33, 0.33), map_scale_demand=True, pedestrian_period_s=1.2,
                          vehicle_period_s=2.0)
    maps, _ = draw_maps(sumo, 5, {"train": [0], "val": [1], "test": [2]})
    assert nominal_street_length(sumo) == 2 * 3 * 2 * 100.0
    for m in maps:
        ratio = street_length(m.streets) / nominal_street_length(sumo)
        assert m.periods == pytest.approx((1.2 / ratio, 2.0 / ratio), abs=1e-4)
        over = m.overrides()
        assert (over["pedestrian_period_s"], over["vehicle_period_s"]) == m.periods
        assert "street_m" in m.summary([])
    plain, _ = draw_maps(dataclasses.replace(sumo, map_scale_demand=False), 5, {"train": [0], "val": [1], "test": [2]})
    assert all(m.periods is None and "pedestrian_period_s" not in m.overrides() for m in plain)
    with pytest.raises(ConfigError, match=r"^sumo\.maps: .*map_scale_demand"):
        SumoGridConfig(map_scale_demand=True)


def test_window_rig_pose_reads_each_scenes_rig_off_its_boxes_and_keeps_it_in_its_checkpoint(v3_tiny: Path,
                                                                                           tmp_path: Path) -> None:
    """WindowRigPose (baselines/rig_pose_window.py) on per-scene rigs: each test window's rig from
    its boxes is nearer the true one than the training rigs' median, the same alone as in the
    batch, the same whatever the seed, and a checkpoint predicts the same boxes (planted: the window rig returning the
    median rig, or the checkpoint dropping the head heights, fail it)."""
    from oostraj_bench.baselines.rig_geometry import decompose_cameras
    from oostraj_bench.baselines.rig_pose_window import WindowRigPose
    from oostraj_bench.data.samples import take_windows
    from oostraj_bench.evaluation.task_data import load_task
    from oostraj_bench.infra.errors import ModelError

    task = load_task("tiny-v3-test", data=v3_tiny, progress=False)
    model = WindowRigPose(modes=1)
    model.fit(task.train, task.val)
    assert set(model.head_m) >= {"pedestrian"} and 1.6 < model.head_m["pedestrian"][0] < 1.9
    inp = task.test.inputs
    cams = decompose_cameras(np.asarray(task.test.truth.camera_P[:, 0], np.float64))
    h, p, r = model.window_rig(inp)
    seen = (np.asarray(inp.context_type) == "pedestrian").any(1)
    assert seen.sum() >= 3
    err = np.abs(h - cams["z"])[seen]
    assert np.median(err) < np.median(np.abs(model.height_m - cams["z"])[seen]), (err, model.height_m)
    one = take_windows(inp, np.array([1]))
    np.testing.assert_array_equal(np.array(model.window_rig(one))[:, 0], np.array([h[1], p[1], r[1]]))
    pred = model.predict(inp)
    other = WindowRigPose(modes=1, seed=7)              # deterministic: the seed enters nothing
    other.fit(task.train, task.val)
    np.testing.assert_array_equal(other.predict(inp).denoised_box, pred.denoised_box)
    model.save(tmp_path)
    again = WindowRigPose(modes=1)
    again.load(tmp_path)
    np.testing.assert_array_equal(again.predict(inp).denoised_box, pred.denoised_box)
    (tmp_path / "window_rig.json").write_text("{}")
    with pytest.raises(ModelError, match="window_rig.json: not a WindowRigPose checkpoint"):
        WindowRigPose(modes=1).load(tmp_path)


def test_window_rig_pose_with_the_shared_gps_error_and_the_rig_checked(v3_tiny: Path, tmp_path: Path) -> None:
    """WindowRigPose with ``pose_solver = "gls-shared"`` and ``rig_check``: the shared part of the
    GPS error is learned between the training agents (most of it on a v3 task, 2.5 m of 3.1 m),
    the GPS misfit of the true camera is below that of a rig far off, the checked rig is never a
    worse fit than the boxes' own, the same alone as in the batch, and a checkpoint gives the same
    boxes; a checkpoint without the shared covariance is refused by such a config (planted: a
    misfit that does not read the points, or the check taking the worse rig, fail it; the
    covariance between agents is tested in tests/baselines/test_pose_gls_shared.py)."""
    from oostraj_bench.baselines.rig_geometry import decompose_cameras
    from oostraj_bench.baselines.rig_pose_window import WindowRigPose
    from oostraj_bench.data.samples import take_windows
    from oostraj_bench.evaluation.task_data import load_task
    from oostraj_bench.infra.errors import ModelError

    task = load_task("tiny-v3-test", data=v3_tiny, progress=False)
    model = WindowRigPose(modes=1, pose_solver="gls-shared", rig_check=True)
    model.fit(task.train, task.val)
    own, shared = model.gps_shared
    assert 1.0 < shared.table[0] and own.table[0] < shared.table[0], (own.table[0], shared.table[0])   # 2 scenes: rough
    inp = task.test.inputs
    cams = decompose_cameras(np.asarray(task.test.truth.camera_P[:, 0], np.float64))
    true_rig = (cams["z"], cams["pitch"], cams["roll"])
    true_pose = np.column_stack([cams["x"], cams["y"], cams["yaw"]])
    wrong_rig = (0.4 * cams["z"], cams["pitch"] + 0.1, cams["roll"])
    right = model.pose_misfit(inp, true_pose, true_rig)
    wrong = model.pose_misfit(inp, model.fit_poses(inp, wrong_rig), wrong_rig)
    assert np.mean(right < wrong) > 0.8, (right, wrong)
    pose, rig = model.window_cameras(inp)
    box_rig = model.window_rig(inp)
    own_fit = model.pose_misfit(inp, model.fit_poses(inp, box_rig), box_rig)
    assert (model.pose_misfit(inp, pose, rig) <= own_fit + 1e-6).all()
    pred = model.predict(inp)
    one = take_windows(inp, np.array([2]))
    # the batched solves' rounding only (the harness allows 1e-3 px)
    np.testing.assert_allclose(model.predict(one).denoised_box[0], pred.denoised_box[2], atol=1e-6)
    model.save(tmp_path)
    again = WindowRigPose(modes=1, pose_solver="gls-shared", rig_check=True)
    again.load(tmp_path)
    np.testing.assert_array_equal(again.predict(inp).denoised_box, pred.denoised_box)
    state = json.loads((tmp_path / "model.json").read_text())
    state["gps_shared"] = None                          # as a checkpoint of the default solver has it
    (tmp_path / "model.json").write_text(json.dumps(state))
    WindowRigPose(modes=1).load(tmp_path)
    with pytest.raises(ModelError, match="gls-shared.*no shared GPS covariance"):
        WindowRigPose(modes=1, pose_solver="gls-shared").load(tmp_path)
    # fit's memo of the window rigs (shared by the white-scale candidates' training predictions)
    # changes nothing: a fit that fits every rig afresh learns the same (planted: a memo keyed on
    # the inputs alone, not the start, fails it)
    assert model._rig_memo is None, "the memo lives during fit only"

    class Afresh(WindowRigPose):
        def window_rig(self, inputs, start=None):
            self._rig_memo = None
            return super().window_rig(inputs, start)

    plain = Afresh(modes=1, pose_solver="gls-shared", rig_check=True)
    plain.fit(task.train, task.val)
    assert plain.white_scale_sums == model.white_scale_sums


def test_rig_refine_starts_at_the_geometry_learns_what_it_leaves_and_keeps_its_checkpoint(v3_tiny: Path,
                                                                                         tmp_path: Path) -> None:
    """RigRefine (baselines/rig_refine.py): its untrained network gives WindowRigPose's boxes; on
    windows whose true boxes all sit 150 px right of where the cameras draw them (an error no
    geometry can know) it learns most of it through the projection (its val SUM well below the
    geometry's on the scenes each cross-fitted network did not see); a window alone as in the batch, the same seed the same boxes, a checkpoint the
    same boxes; windows of another shape or of a moving camera are refused in one line (planted:
    the network's turn applied the wrong way round in the frame, or a gradient cut before the
    projection, fail it)."""
    import dataclasses

    import torch

    from oostraj_bench.baselines.rig_refine import RigRefine
    from oostraj_bench.data.samples import take_windows
    from oostraj_bench.evaluation.task_data import load_task
    from oostraj_bench.infra.errors import ModelError

    task = load_task("tiny-v3-test", data=v3_tiny, progress=False)

    def shifted(ws, dx=150.0):
        bo, bf = ws.truth.box_obs.copy(), ws.truth.box_future.copy()
        bo[..., 0] += dx
        bf[..., 0] += dx
        return dataclasses.replace(ws, truth=dataclasses.replace(ws.truth, box_obs=bo, box_future=bf))

    config = dict(epochs=6, lr=1e-2, width=64, progress=False)
    model = RigRefine(**config)
    model.fit(shifted(task.train), shifted(task.val))
    cross = model.fit_report()["crossfit"]
    assert cross["scenes"] == 3 and model.shrink > 0, cross
    # the halves of the scenes each scored by the network fitted on the other half
    assert cross["best_by_shrink"]["1"] < 0.85 * cross["geometry"], cross
    inp = task.test.inputs
    pred = model.predict(inp)
    assert pred.future_box.shape[1] == 6 and np.allclose(pred.future_prob.sum(1), 1.0)
    base = model.base.predict(inp)
    net, model.net = model.net, model._net()            # an untrained network: the geometry's boxes
    np.testing.assert_allclose(model.predict(inp).denoised_box, base.denoised_box, atol=2e-3)
    np.testing.assert_allclose(model.predict(inp).future_box, base.future_box, atol=2e-3)
    # a turn of the camera alone moves every box and no point of the target's world track
    # (planted: the world track taken from the points as drawn, turned with the camera, fails it)
    turned = model._net()
    with torch.no_grad():
        turned.head.bias[0] = 1.0                       # 0.1 rad
    model.net = turned
    turn = model.predict(inp)
    assert np.median(np.abs(turn.denoised_box[..., 0] - base.denoised_box[..., 0])) > 5.0
    np.testing.assert_allclose(turn.denoised_world, base.denoised_world, atol=1e-3)
    model.net = net
    one = take_windows(inp, np.array([3]))
    np.testing.assert_allclose(model.predict(one).future_box[0], pred.future_box[3], atol=1e-3)
    model.save(tmp_path)
    again = RigRefine(**config)
    again.load(tmp_path)
    np.testing.assert_array_equal(again.predict(inp).denoised_box, pred.denoised_box)
    same = RigRefine(**config)
    same.base = copy.deepcopy(model.base)               # the geometry's determinism is tested above
    same.base.fit = lambda *args: None
    same.fit(shifted(task.train), shifted(task.val))
    np.testing.assert_array_equal(same.predict(inp).future_box, pred.future_box)
    with pytest.raises(ModelError, match=r"RigRefine: trained for windows of \d+\+\d+ frames"):
        again.predict(dataclasses.replace(inp, horizon=inp.horizon + 1))
    moving = dataclasses.replace(inp, ego_sensor=np.zeros(inp.target_sensor.shape, np.float32))
    with pytest.raises(ModelError, match="trained on a static camera, but these windows come from a moving one"):
        again.predict(moving)
    with pytest.raises(ModelError, match="RigRefine: the training windows come from a moving camera"):
        RigRefine(**config).fit(dataclasses.replace(task.train, inputs=dataclasses.replace(
            task.train.inputs, ego_sensor=np.zeros(task.train.inputs.target_sensor.shape, np.float32))))
    (tmp_path / "model.json").write_text(json.dumps({**json.loads((tmp_path / "model.json").read_text()),
                                                    "settings": {"width": 8}}))
    with pytest.raises(ModelError, match="model.json: not a RigRefine checkpoint"):
        RigRefine(**config).load(tmp_path)
