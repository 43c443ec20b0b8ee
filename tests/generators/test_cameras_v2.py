"""Distinct, unguessable cameras (issue 11): continuous pole placement, val/test poles kept from
training poles, a seeded rigid transform of every scene's world frame, and the held-out test seed.

The generated datasets here are a small v2-shaped task (4 short scenes on a 2x2 grid) with a
strict separation rule (50 m or 90 deg), so that val/test poles are redrawn, not merely lucky.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

from oostraj_bench.generators.camera_rig import CameraConfig, grid_junctions, separated_pole, street_pole, street_segments
from oostraj_bench.generators.pipeline import generate, split_scenes
from oostraj_bench.generators.task_config import parse_config
from oostraj_bench.generators.scene_draws import CAMERA_TAG, WorldTransform, draw_scenes
from oostraj_bench.geometry.camera import box_corners, project_boxes
from oostraj_bench.geometry.camera_separation import closest, is_near, pose_of
from oostraj_bench.data.dataset_info import dataset_info, format_info
from oostraj_bench.infra.errors import ConfigError
from oostraj_bench.data.schema import CAMERA_ROTATION
from oostraj_bench.data.storage import read_dataset

from conftest import TINY_CONFIG

#: A v2-shaped tiny task: continuous placement, a strict separation rule, world transforms.
V2_TINY = copy.deepcopy(TINY_CONFIG)
V2_TINY["task"].update(name="tiny-v2-test", n_scenes=4, split_fractions=[0.5, 0.25, 0.25], world_transform=True)
V2_TINY["camera"] = {"placement": "continuous", "yaw_jitter_deg": 30.0, "min_separation_m": 50.0,
                     "min_separation_deg": 90.0}
RULE = (50.0, 90.0)
#: The held-out seed the tests make up (never a task's public seed; 13 digits, so that finding
#: it in the dataset's bytes by chance is out of the question).
MADE_UP_SEED = 8734519283117


def _plans(config: dict, test_seed: int | None = None):
    cfg = parse_config(config)
    ids = [f"s{i:04d}" for i in range(cfg.task.n_scenes)]
    splits = {k: [ids.index(s) for s in v] for k, v in split_scenes(ids, cfg.task.split_fractions).items()}
    return cfg, draw_scenes(cfg, splits, test_seed)


def _near_brute_force(a: np.ndarray, b: np.ndarray, centre: np.ndarray, min_m: float, min_deg: float) -> bool:
    """Whether pose ``a`` is within both gaps of pose ``b`` or of one of its quarter turns about ``centre``
    (written out by hand, apart from the library's vectorised rule)."""
    for k in range(4):
        ang = k * np.pi / 2
        dx, dy = b[0] - centre[0], b[1] - centre[1]
        bx = centre[0] + np.cos(ang) * dx - np.sin(ang) * dy
        by = centre[1] + np.sin(ang) * dx + np.cos(ang) * dy
        gap = abs((a[2] - (b[2] + ang) + np.pi) % (2 * np.pi) - np.pi)
        if np.hypot(a[0] - bx, a[1] - by) < min_m and np.degrees(gap) < min_deg:
            return True
    return False


@pytest.fixture(scope="module")
def v2_tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("v2tiny") / "data"
    generate(copy.deepcopy(V2_TINY), out, workers=2, progress=False)
    return out


def _stored_poles(ds) -> dict[str, np.ndarray]:
    cams = ds.cameras
    R = np.stack([cams.column(n).to_numpy() for n in CAMERA_ROTATION], axis=-1).reshape(-1, 3, 3)
    t = np.stack([cams.column(f"t{k}").to_numpy() for k in (1, 2, 3)], axis=-1)
    return {s: pose_of(R[i], t[i]) for i, s in enumerate(cams.column("scene_id").to_pylist())}


def _same(a, b) -> bool:
    """Whether two tables hold the same rows, bit for bit (NaN equal to NaN, unlike ``Table.equals``)."""
    if a.schema != b.schema or a.num_rows != b.num_rows:
        return False
    for name in a.column_names:
        x, y = (t.column(name).to_numpy(zero_copy_only=False) for t in (a, b))
        if not np.array_equal(x, y, equal_nan=x.dtype.kind == "f"):
            return False
    return True


def _undo(world: WorldTransform, pose: np.ndarray) -> np.ndarray:
    inv_theta = -world.theta
    x, y = pose[0] - world.dx, pose[1] - world.dy
    c, s = np.cos(inv_theta), np.sin(inv_theta)
    return np.array([c * x - s * y, s * x + c * y, pose[2] + inv_theta])


# -- the placement rule, unit ---------------------------------------------------------------------


def test_near_needs_both_gaps() -> None:
    base = np.array([[100.0, 55.0, 0.0]])
    assert is_near(np.array([105.0, 55.0, np.radians(10)]), base, 10, 20)
    assert not is_near(np.array([105.0, 55.0, np.radians(25)]), base, 10, 20), "20 deg apart is distinct"
    assert not is_near(np.array([112.0, 55.0, 0.0]), base, 10, 20), "10 m apart is distinct"
    assert not is_near(np.array([100.0, 55.0, 0.0]), base, 0, 0), "no rule, nothing near"


def test_a_crafted_near_duplicate_is_redrawn() -> None:
    cam = CameraConfig(placement="continuous", min_separation_m=10.0, min_separation_deg=20.0)
    centre = np.array([150.0, 150.0])
    training = np.array([[100.0, 55.0, 0.0]])
    twin = np.array([103.0, 56.0, np.radians(5.0)])                      # 3 m, 5 deg away: near
    # The twin under a quarter turn of the grid about its centre: the same view of the streets.
    turned = np.array([150.0 - (56.0 - 150.0), 150.0 + (103.0 - 150.0), np.radians(95.0)])
    far = np.array([230.0, 145.0, np.pi])
    for first in (twin, turned):
        draws = iter([first, far])
        calls = []
        got = separated_pole(lambda: calls.append(1) or next(draws), training, cam, centre, "scene s0009 (test)")
        assert np.array_equal(got, far) and len(calls) == 2, "the near-duplicate is redrawn"
    with pytest.raises(ConfigError, match=r"^camera: scene s0009 \(test\): no pole at least 10 m or 20 deg") as exc:
        separated_pole(lambda: twin, training, cam, centre, "scene s0009 (test)")
    assert "\n" not in str(exc.value)


def test_continuous_poles_stand_beside_the_streets() -> None:
    cam = CameraConfig(placement="continuous", yaw_jitter_deg=30.0)
    junctions = grid_junctions(3, 100.0)
    streets = street_segments(junctions, 100.0)
    assert len(streets) == 12
    rng = np.random.default_rng(3)
    poles = np.array([street_pole(streets, cam, rng) for _ in range(400)])
    # Distance of each pole to the nearest street centreline (the grid lines x or y = 50, 150, 250).
    lat = np.min(np.abs(poles[:, :2, None] - np.array([50.0, 150.0, 250.0])), axis=-1).min(axis=1)
    assert (lat >= 5.5 - 1e-9).all() and (lat <= 9.0 + 1e-9).all()
    assert ((poles[:, :2] > 0) & (poles[:, :2] < 300)).all()
    assert len(np.unique(np.round(poles, 6), axis=0)) == 400, "a continuous range, not a few candidates"


def test_v2_task_plans_keep_val_and_test_poles_from_training_poles() -> None:
    from oostraj_bench.data.tasks import read_task_config
    from oostraj_bench.evaluation.catalogue import default_registry

    reg = default_registry()
    v2 = [t for t in reg.ids() if "-v2" in t and t.startswith("synth-urban-") and not reg.get(t).fixed_camera
          and read_task_config(reg.get(t)).get("camera", {}).get("mode", "static") == "static"]
    assert len(v2) == 6      # the static, masked and calib tasks and their minis (the fixed-camera ones are exempt)
    for tid in v2:
        config = read_task_config(reg.get(tid))
        cfg, plans = _plans(config)
        centre = grid_junctions(cfg.sumo.grid_number, cfg.sumo.grid_length).mean(axis=0)
        train = [np.array(p.pole) for p in plans if p.split == "train"]
        others = [np.array(p.pole) for p in plans if p.split != "train"]
        assert train and others and all(p.world is not None for p in plans), tid
        for a in others:
            for b in train:
                assert not _near_brute_force(a, b, centre, 10.0, 20.0), tid


def test_a_held_out_seed_redraws_only_the_test_plans() -> None:
    _, public = _plans(V2_TINY)
    _, held = _plans(V2_TINY, MADE_UP_SEED)
    for p, q in zip(public, held):
        if p.split == "test":
            assert q.held_out and (p.sim_seed, p.pole, p.world) != (q.sim_seed, q.pole, q.world)
        else:
            assert p == q


# -- a generated v2-shaped dataset ----------------------------------------------------------------


def test_generated_val_and_test_cameras_keep_away_from_training_cameras(v2_tiny: Path) -> None:
    ds = read_dataset(v2_tiny)
    _, plans = _plans(V2_TINY)
    stored = _stored_poles(ds)
    centre = grid_junctions(2, 100.0).mean(axis=0)
    grid = {}
    for p in plans:
        sid = f"s{p.index:04d}"
        grid[sid] = _undo(p.world, stored[sid])   # the stored camera, back in the street grid's frame
        assert np.allclose(grid[sid][:2], p.pole[:2], atol=1e-6)
    # The rule bites here: the first pole drawn for some val/test scene was near a training pole.
    cfg = parse_config(V2_TINY)
    streets = street_segments(grid_junctions(2, 100.0), 100.0)
    first = {p.index: street_pole(streets, cfg.camera, np.random.default_rng(np.random.SeedSequence([cfg.task.seed, p.index, CAMERA_TAG])))
             for p in plans if p.split != "train"}
    train = [np.array(p.pole) for p in plans if p.split == "train"]
    assert any(_near_brute_force(f, t, centre, *RULE) for f in first.values() for t in train)
    for split in ("val", "test"):
        for s in ds.meta.splits[split]:
            for t in ds.meta.splits["train"]:
                assert not _near_brute_force(grid[s], grid[t], centre, *RULE), (s, t)
    info = dataset_info(ds)["camera_separation"]
    ours = closest(np.array([grid[s] for s in ds.meta.splits["val"] + ds.meta.splits["test"]]),
                   np.array([grid[s] for s in ds.meta.splits["train"]]), *RULE, centre=centre)
    assert info["distance_m"] == pytest.approx(ours.distance_m, abs=1e-3)
    assert info["yaw_deg"] == pytest.approx(ours.yaw_deg, abs=1e-3)
    assert info["distance_m"] >= RULE[0] or info["yaw_deg"] >= RULE[1]
    assert "closest val/test camera to a training camera" in format_info(dataset_info(ds))


def test_every_scene_has_its_own_world_frame_and_the_boxes_still_match(v2_tiny: Path) -> None:
    ds = read_dataset(v2_tiny)
    _, plans = _plans(V2_TINY)
    tr, ag, cams = ds.tracks, ds.agents, ds.cameras
    thetas = {round(p.world.theta, 6) for p in plans}
    assert len(thetas) == len(plans), "a rotation of its own per scene"
    dims = {(s, a): (ln, w, h) for s, a, ln, w, h in zip(*(ag.column(c).to_pylist() for c in
                                                          ("scene_id", "agent_id", "length", "width", "height")))}
    for i, p in enumerate(plans):
        sid = f"s{p.index:04d}"
        rows = tr.filter(tr.column("scene_id").to_numpy(zero_copy_only=False) == sid)
        x, y = rows.column("world_x").to_numpy(), rows.column("world_y").to_numpy()
        # Back in the grid's frame every agent is on the 2x2 grid's network (the [0, 200] m square,
        # less than a vehicle beyond its fringe) ...
        inv = WorldTransform(-p.world.theta, 0.0, 0.0)
        gx, gy = inv.xy(x - p.world.dx, y - p.world.dy)
        assert (gx > -10).all() and (gx < 210).all() and (gy > -10).all() and (gy < 210).all(), sid
        # ... and in the stored frame it is not: the frame moved.
        assert np.abs(np.c_[x - gx, y - gy]).max() > 50, sid
        # Headings turned with it: a moving agent heads where it goes in the stored frame.
        aid, h = rows.column("agent_id").to_numpy(zero_copy_only=False), rows.column("heading").to_numpy()
        step = np.hypot(np.diff(x), np.diff(y))
        moving = (aid[1:] == aid[:-1]) & (step > 0.5)
        off = np.angle(np.exp(1j * (np.arctan2(np.diff(y), np.diff(x)) - h[1:])))[moving]
        assert moving.sum() > 50 and np.median(np.abs(off)) < np.radians(5), sid
        # The boxes are the projection of the stored world through the stored camera.
        c = cams.filter(cams.column("scene_id").to_numpy(zero_copy_only=False) == sid)
        K = np.array([[c["fx"][0].as_py(), 0, c["cx"][0].as_py()], [0, c["fy"][0].as_py(), c["cy"][0].as_py()], [0, 0, 1]])
        R = np.array([c[n][0].as_py() for n in CAMERA_ROTATION]).reshape(3, 3)
        t = np.array([c[f"t{k}"][0].as_py() for k in (1, 2, 3)])
        d = np.array([dims[(sid, a)] for a in rows.column("agent_id").to_pylist()])
        box, _ = project_boxes(box_corners(x, y, rows.column("heading").to_numpy(), d[:, 0], d[:, 1], d[:, 2]), K, R, t)
        stored = np.stack([rows.column(k).to_numpy() for k in ("box_x", "box_y", "box_w", "box_h")], axis=-1)
        ok = np.isfinite(stored).all(axis=1)
        assert ok.sum() > 100 and np.array_equal(ok, np.isfinite(box).all(axis=1)), sid
        assert np.abs(box[ok] - stored[ok]).max() < 1e-6, sid


def test_a_held_out_test_seed_redraws_the_test_scenes_and_is_stored_nowhere(
        v2_tiny: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    seed_file = tmp_path / "maintainer" / "test-seed"
    seed_file.parent.mkdir()
    seed_file.write_text(f"{MADE_UP_SEED}\n")
    monkeypatch.delenv("OOSTRAJ_TEST_SEED", raising=False)
    monkeypatch.setenv("OOSTRAJ_TEST_SEED_FILE", str(seed_file))
    out = tmp_path / "held"
    generate(copy.deepcopy(V2_TINY), out, workers=2, progress=False)
    public, held = read_dataset(v2_tiny), read_dataset(out)
    assert held.meta.splits == public.meta.splits
    for split in ("train", "val", "test"):
        for sid in public.meta.splits[split]:
            for kind in ("agents", "tracks", "cameras"):
                a, b = (getattr(d, kind) for d in (public, held))
                a = a.filter(a.column("scene_id").to_numpy(zero_copy_only=False) == sid)
                b = b.filter(b.column("scene_id").to_numpy(zero_copy_only=False) == sid)
                assert _same(a, b) == (split != "test"), (split, sid, kind)
    assert held.meta.extra["held_out_test"] is True and "held_out_test" not in public.meta.extra
    assert held.meta.content_hash != public.meta.content_hash and held.meta.config == public.meta.config
    for f in out.iterdir():
        assert str(MADE_UP_SEED).encode() not in f.read_bytes(), f.name
    assert not list(tmp_path.glob(".held*")), "no work directory or temporary left beside the dataset"
    from oostraj_bench.cli import main

    assert main(["info", str(out)]) == 0
    assert "held-out test seed" in capsys.readouterr().out


def test_a_window_spec_no_scene_can_satisfy_is_refused_at_generation(tmp_path: Path) -> None:
    from oostraj_bench.infra.errors import DataError

    config = copy.deepcopy(TINY_CONFIG)
    config["task"].update(name="tiny-impossible", n_scenes=3)
    config["sumo"].update(duration_s=5.0, warmup_s=5.0)
    config["windows"].update(leak_free=True, t_obs=40, t_pred=20)   # 60 frames of window, 50 of scene
    out = tmp_path / "impossible"
    out.mkdir()
    (out / "dataset.json").write_text("{}")   # an earlier dataset (what --overwrite may replace)
    with pytest.raises(DataError, match=r"^task 'tiny-impossible': .*no leak-free test window") as exc:
        generate(config, out, progress=False, overwrite=True)
    assert "\n" not in str(exc.value)
    assert [p.name for p in out.iterdir()] == ["dataset.json"], "what was at --out is left as it was"
    assert (out / "dataset.json").read_text() == "{}"
    assert [p.name for p in tmp_path.iterdir() if not p.name.endswith(".lock")] == ["impossible"], \
        "no work directory, no temporary"


# --- the fixed-camera variant (issue 15): one pole for every scene --------------------------------

FIXED_TINY = copy.deepcopy(TINY_CONFIG)
FIXED_TINY["task"].update(name="tiny-fixed-test", n_scenes=4, split_fractions=[0.5, 0.25, 0.25])
FIXED_TINY["camera"] = {"placement": "fixed", "yaw_jitter_deg": 30.0}


def test_a_fixed_camera_task_plans_one_pole_for_every_scene_and_split() -> None:
    cfg, plans = _plans(FIXED_TINY)
    assert {p.split for p in plans} == {"train", "val", "test"}
    poles = {p.pole for p in plans}
    assert len(poles) == 1 and None not in poles and all(p.world is None for p in plans)
    (pole,) = poles
    streets = street_segments(grid_junctions(cfg.sumo.grid_number, cfg.sumo.grid_length), cfg.sumo.grid_length)
    a, b = streets[:, 0], streets[:, 1]
    along = (b - a) / np.linalg.norm(b - a, axis=1, keepdims=True)
    rel = np.asarray(pole[:2]) - a
    side = np.abs(rel[:, 0] * along[:, 1] - rel[:, 1] * along[:, 0])   # distance from each street's line
    assert (side >= 5.5 - 1e-9).all() and np.isclose(side, np.clip(side, 5.5, 9.0)).any()
    # the held-out seed redraws the test scenes' traffic, never the pole
    _, held = _plans(FIXED_TINY, test_seed=MADE_UP_SEED)
    assert {p.pole for p in held} == poles and [p.sim_seed for p in held] != [p.sim_seed for p in plans]
    # another task seed: another pole
    other = copy.deepcopy(FIXED_TINY)
    other["task"]["seed"] = FIXED_TINY["task"]["seed"] + 1
    assert {p.pole for p in _plans(other)[1]} != poles


@pytest.mark.parametrize("change,where", [
    (lambda c: c["task"].update(world_transform=True), "task.world_transform"),
    (lambda c: c["camera"].update(min_separation_m=10.0, min_separation_deg=20.0), "camera.min_separation_m"),
    (lambda c: c["camera"].update(mode="ego"), "camera.placement"),
])
def test_a_fixed_camera_refuses_what_would_move_it(change, where) -> None:
    config = copy.deepcopy(FIXED_TINY)
    change(config)
    with pytest.raises(ConfigError, match=f"^{where}: "):
        parse_config(config)


def test_the_fixed_camera_task_is_declared_and_is_the_only_one() -> None:
    from oostraj_bench.data.tasks import read_task_config
    from oostraj_bench.evaluation.catalogue import default_registry

    reg = default_registry()
    for tid in reg.registration_order():
        spec = reg.get(tid)
        if not spec.producer:
            continue
        placement = read_task_config(spec).get("camera", {}).get("placement")
        assert spec.fixed_camera == (placement == "fixed"), tid
    spec = reg.get("synth-urban-static-fixed-v3")
    cfg = parse_config(read_task_config(spec))
    assert spec.fixed_camera and not spec.deprecated and cfg.windows.leak_free and not cfg.task.world_transform
    assert reg.get("synth-urban-static-fixed-v2").deprecated
