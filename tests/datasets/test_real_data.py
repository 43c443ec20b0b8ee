"""Vi-Fi and JRDB importers on fixtures in their real formats, the paper's pickles (restricted
unpickling, import, export), the split protocols and the real-data tasks."""

from __future__ import annotations

import datetime as dt
import json
import os
import pickle
import shutil
import time
from pathlib import Path

import numpy as np
import pyarrow.compute as pc
import pytest
import torch

from oostraj_bench.cli import main
from oostraj_bench.datasets.registry import run_import
from oostraj_bench.datasets.oostraj_pkl import export_oostraj_pkl
from oostraj_bench.datasets.splits import paper_split
from oostraj_bench.infra.errors import DataError
from oostraj_bench.infra.safe_pickle import load_restricted
from oostraj_bench.data.storage import read_dataset
from oostraj_bench.data.samples import WindowSpec
from oostraj_bench.data.windows import build_windows
from real_fixtures import NY, import_config, subject_enu, write_jrdb, write_vifi, write_vifi_sequence


def _agent(ds, scene: str, agent: str):
    tr = ds.tracks.filter(pc.and_(pc.equal(ds.tracks.column("scene_id"), scene), pc.equal(ds.tracks.column("agent_id"), agent)))
    return {c: tr.column(c).to_numpy(zero_copy_only=False) for c in tr.column_names}


@pytest.fixture()
def other_tz():
    """Run with the machine in another time zone: the importer must not care."""
    old = os.environ.get("TZ")
    os.environ["TZ"] = "Asia/Tokyo"
    time.tzset()
    yield
    if old is None:
        os.environ.pop("TZ")
    else:
        os.environ["TZ"] = old
    time.tzset()


def test_vifi_import_gives_each_subject_its_own_streams(tmp_path: Path, other_tz) -> None:
    root = write_vifi(tmp_path / "vifi")
    run_import("vifi", root, tmp_path / "ds", import_config("vifi"), progress=False)
    ds = read_dataset(tmp_path / "ds")
    assert ds.meta.source == "vifi" and ds.meta.extra["camera_intrinsics"]["fx"] == 528.365
    scene = "20211004_142803"
    tracks = {s: _agent(ds, scene, s) for s in ("Subject1", "Subject6", "Subject7")}
    assert set(ds.agents.column("agent_id").to_pylist()) == {"Subject1", "Subject6", "Subject7"}  # no 'Others'
    # every subject's sensor track is its own GPS (in ENU metres about the sequence's mean fix):
    # the offsets between subjects and each one's velocity are those of the fixture's motion. Frame
    # times are read as New York local times: read in the machine's zone (Tokyo here) they would
    # miss the GPS, which covers the frames +-2 s, by hours.
    ref = np.stack([tracks["Subject1"]["sensor_x"], tracks["Subject1"]["sensor_y"]], 1)
    for j, (s, tr) in enumerate(tracks.items()):
        t = tr["t"]
        assert np.allclose(np.diff(t), 0.1, atol=1e-4)
        xy = np.stack([tr["sensor_x"], tr["sensor_y"]], 1)
        np.testing.assert_allclose(xy - ref, subject_enu(j, t) - subject_enu(0, t), atol=0.05)
        np.testing.assert_allclose(np.diff(xy, axis=0) / 0.1, np.tile([0.5, 0.3], (len(t) - 1, 1)), atol=0.05)
        assert tr["visible"].all() and np.isfinite(tr["box_x"]).all()
        assert "imu_accel_x" in tr and np.allclose(tr["imu_accel_x"], 0.1 * j, atol=1e-6)
    assert not np.allclose(tracks["Subject1"]["sensor_x"], tracks["Subject6"]["sensor_x"])
    # boxes converted from VoTT's {left, top, width, height}
    b = _agent(ds, scene, "Subject6")
    assert np.allclose(b["box_w"], 30.0) and np.allclose(b["box_h"], 60.0)
    # the paper protocol: 18 windows, first 14 test; the boundary sequence is cut in two
    assert ds.meta.splits["test"] == ["20211004_142803", "20211004_143803#0"]
    assert ds.meta.splits["train"] == ["20211004_143803#1"] and ds.meta.splits["val"] == []
    w = build_windows(ds, "test", WindowSpec(**{**import_config("vifi")["windows"]}), 3)
    assert len(w) > 0 and (w.truth.reason == "masked").all() and w.inputs.context_mask.sum(1).min() == 2


def test_vifi_clean_protocol_splits_by_sequence(tmp_path: Path) -> None:
    root = write_vifi(tmp_path / "vifi", n_sequences=3)
    run_import("vifi", root, tmp_path / "ds", import_config("vifi", "clean"), progress=False)
    sp = read_dataset(tmp_path / "ds").meta.splits
    allids = sorted(sum(sp.values(), []))
    assert allids == sorted(p.name for p in root.iterdir()) and not any("#" in s for s in allids)
    assert len(sp["test"]) >= 1 and len(sp["train"]) >= 1


def test_paper_split_matches_the_released_order() -> None:
    cuts, sp = paper_split({"a": 400, "b": 400, "c": 300}, length=200, stride=50, test_fraction=0.8)
    # windows: a 5, b 5, c 3 = 13; first floor(10.4) = 10 are test: a and b whole, c all train
    assert sp == {"test": ["a", "b"], "train": ["c"], "val": []}
    cuts, sp = paper_split({"a": 400, "b": 500}, length=200, stride=50, test_fraction=0.8)
    # 5 + 7 = 12 windows; 9 test: a's 5, b's first 4 (frames 0..349); b's windows 4.. train (frames 200..)
    assert sp["test"] == ["a", "b#0"] and sp["train"] == ["b#1"]
    b0, b1 = cuts[1], cuts[2]
    assert (b0.lo, b0.hi, b1.lo, b1.hi) == (0, 350, 200, 500)


@pytest.mark.parametrize("breakage,match", [
    ("no_gnd", "GND/vott-json-export: folder not found"),
    ("unknown_tag", "unknown tag 'Bob'"),
    ("no_regions", "no regions"),
    ("bad_number", "A_Subject6_Phone_Oct_4,_2021_2_28_03_PM.csv:4: GPS value 'abc': expected a number"),
    ("no_overlap", "do not overlap the camera frames"),
    ("bad_json", "not valid JSON"),
    ("bad_name", "asset name"),
])
def test_vifi_bad_input_is_one_line_and_writes_nothing(tmp_path: Path, breakage: str, match: str) -> None:
    root = tmp_path / "vifi"
    start = dt.datetime(2021, 10, 4, 14, 28, 3, tzinfo=NY)
    seq = write_vifi_sequence(root, "20211004_142803", start, 60, gps_shift_s=3600.0 if breakage == "no_overlap" else 0.0)
    export = next((seq / "GND" / "vott-json-export").glob("*.json"))
    data = json.loads(export.read_text())
    if breakage == "no_gnd":
        shutil.rmtree(seq / "GND" / "vott-json-export")
    elif breakage == "unknown_tag":
        next(iter(data["assets"].values()))["regions"][0]["tags"] = ["Bob"]
    elif breakage == "no_regions":
        for a in data["assets"].values():
            a["regions"] = []
    elif breakage == "bad_name":
        next(iter(data["assets"].values()))["asset"]["name"] = "frame_0001.png"
    if breakage in ("unknown_tag", "no_regions", "bad_name"):
        export.write_text(json.dumps(data))
    if breakage == "bad_json":
        export.write_text(export.read_text()[:-10])
    if breakage == "bad_number":
        csv = seq / "IMU" / "A_Subject6_Phone_Oct_4,_2021_2_28_03_PM.csv"
        lines = csv.read_text().splitlines()
        k = next(i for i, line in enumerate(lines) if ",GPS," in line)
        lines.insert(3, lines[k].replace(lines[k].split(",")[2], "abc"))
        csv.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=match) as e:
        run_import("vifi", root, tmp_path / "ds", import_config("vifi"), progress=False)
    assert "\n" not in str(e.value)
    assert not (tmp_path / "ds").exists() and not any(p.name.startswith(".ds") for p in tmp_path.iterdir())


def test_jrdb_import_labels_occlusion_timestamps_and_noise(tmp_path: Path) -> None:
    root = write_jrdb(tmp_path / "jrdb")
    run_import("jrdb", root, tmp_path / "ds", import_config("jrdb"), progress=False)
    ds = read_dataset(tmp_path / "ds")
    assert ds.meta.extra["image_size"] == [3760, 480] and ds.meta.camera_mode == "unknown"
    scene = ds.meta.splits["test"][0]
    p1, p3 = _agent(ds, scene, "pedestrian:1"), _agent(ds, scene, "pedestrian:3")
    np.testing.assert_allclose(p1["t"][:4], [0.0, 1 / 15 + 0.001, 2 / 15 + 0.002, 3 / 15 + 0.003], atol=1e-6)  # timestamps file
    np.testing.assert_allclose(p1["sensor_x"], p1["world_x"])  # 3D box centres, no noise
    occ = p3["occlusion"]
    assert set(np.round(occ, 2)) == {0.0, 0.25, 0.75, 1.0}
    assert (p3["visible"] == (occ <= 0.25)).all() and p1["visible"].all()
    ag = ds.agents.filter(pc.equal(ds.agents.column("agent_id"), "pedestrian:1"))
    assert ag.column("height").to_pylist()[0] == pytest.approx(1.7)
    noisy = import_config("jrdb", noise={"gps": {"sigma_white_m": 1.0, "sigma_bias_m": 0.5}})
    run_import("jrdb", root, tmp_path / "noisy", noisy, progress=False)
    n1 = _agent(read_dataset(tmp_path / "noisy"), scene, "pedestrian:1")
    err = np.hypot(n1["sensor_x"] - n1["world_x"], n1["sensor_y"] - n1["world_y"])
    assert 0.3 < np.sqrt(np.mean(err ** 2)) < 3.0
    np.testing.assert_allclose(n1["world_x"], p1["world_x"])
    # without timestamps files the frames are 1/hz apart
    root2 = write_jrdb(tmp_path / "jrdb2", seqs=("a",), timestamps=False)
    run_import("jrdb", root2, tmp_path / "ds2", import_config("jrdb", "clean"), progress=False)
    t = _agent(read_dataset(tmp_path / "ds2"), "a", "pedestrian:2")["t"]
    np.testing.assert_allclose(np.diff(t), 1 / 15)


def test_jrdb_import_gives_the_fixtures_positions_and_boxes(tmp_path: Path) -> None:
    from real_fixtures import fake_box

    root = write_jrdb(tmp_path / "jrdb", seqs=("bytes-cafe-2019-02-07_0",), n_frames=60)
    run_import("jrdb", root, tmp_path / "ds", import_config("jrdb", "clean"), progress=False)
    ds = read_dataset(tmp_path / "ds")
    occl = [0.0, 0.25, 0.75, 1.0]
    for j in range(3):
        tr = _agent(ds, "bytes-cafe-2019-02-07_0", f"pedestrian:{j + 1}")
        f = tr["frame"]
        assert f.tolist() == list(range(60))
        # what the fixture wrote for this pedestrian on frame f: 3D centre (cx, cy), 2D [x, y, w, h]
        xy = subject_enu(j, f / 15.0) - np.array([10.0, 5.0])
        assert j == 2 or np.abs(xy[:, 0] - xy[:, 1]).min() > 4.0  # cx far from cy (pedestrian 3 starts at cx = cy)
        for col in ("sensor", "sensor_nearest", "world"):
            np.testing.assert_allclose(np.stack([tr[f"{col}_x"], tr[f"{col}_y"]], 1), xy, atol=1e-5, err_msg=col)
        box = np.stack([tr["box_x"], tr["box_y"], tr["box_w"], tr["box_h"]], 1)
        np.testing.assert_allclose(box, fake_box(xy), atol=1e-3)
        occ = np.array([0.0 if j < 2 else occl[(k // 20) % 4] for k in f])
        np.testing.assert_allclose(tr["occlusion"], occ)
        np.testing.assert_array_equal(tr["visible"], occ <= 0.25)


def test_vifi_import_gives_the_fixtures_boxes_and_positions(tmp_path: Path) -> None:
    from real_fixtures import SUBJECTS, fake_box

    root = tmp_path / "vifi"
    start = dt.datetime(2021, 10, 4, 14, 28, 3, 250000, tzinfo=NY)
    write_vifi_sequence(root, "20211004_142803", start, 60)
    run_import("vifi", root, tmp_path / "ds", import_config("vifi", "clean"), progress=False)
    ds = read_dataset(tmp_path / "ds")
    # the GPS origin is the mean of all phones' fixes (1 Hz, from 2 s before to 2 s after the frames)
    tg = np.arange(-2.0, 60 * 0.1 + 2.0, 1.0)
    origin = np.mean([subject_enu(j, tg) for j in range(3)], axis=(0, 1))
    for j, s in enumerate(SUBJECTS):
        tr = _agent(ds, "20211004_142803", s)
        t = tr["frame"] * 0.1
        np.testing.assert_allclose(tr["t"], t, atol=1e-5)
        xy = subject_enu(j, t)
        # VoTT's boundingBox {left, top, width, height} (left != top, width != height) as [x, y, w, h]
        box = np.stack([tr["box_x"], tr["box_y"], tr["box_w"], tr["box_h"]], 1)
        np.testing.assert_allclose(box, fake_box(xy), atol=1e-3)
        assert (np.abs(box[:, 0] - box[:, 1]) > 100).all() and (box[:, 3] == 2 * box[:, 2]).all()
        np.testing.assert_allclose(np.stack([tr["sensor_x"], tr["sensor_y"]], 1), xy - origin, atol=0.02)


def test_jrdb_bad_input(tmp_path: Path) -> None:
    root = write_jrdb(tmp_path / "jrdb", seqs=("a",))
    p2 = root / "labels" / "labels_2d_stitched" / "a.json"
    data = json.loads(p2.read_text())
    data["labels"]["000004.jpg"][1]["attributes"]["occlusion"] = "Partially"
    p2.write_text(json.dumps(data))
    with pytest.raises(DataError, match=r"a.json: labels\[000004\]\[1\].attributes.occlusion: unknown value 'Partially'"):
        run_import("jrdb", root, tmp_path / "ds", import_config("jrdb"), progress=False)
    p2.unlink()
    with pytest.raises(DataError, match="labels_2d_stitched/a.json: file not found"):
        run_import("jrdb", root, tmp_path / "ds", import_config("jrdb"), progress=False)
    with pytest.raises(DataError, match="labels/labels_3d: folder not found"):
        run_import("jrdb", tmp_path / "nothing", tmp_path / "ds", import_config("jrdb"), progress=False)
    assert not (tmp_path / "ds").exists()


class _Evil:
    def __reduce__(self):
        return (os.system, ("touch pwned-by-pickle",))


def test_restricted_unpickler_admits_arrays_and_tensors_only(tmp_path: Path) -> None:
    ok = {"a": np.arange(6.0).reshape(2, 3), "b": [torch.ones(2, 2), 3, "x"], "c": np.float32(1.5)}
    for proto in (2, 4, 5):
        (tmp_path / "ok.pkl").write_bytes(pickle.dumps(ok, protocol=proto))
        back = load_restricted(tmp_path / "ok.pkl")
        np.testing.assert_array_equal(back["a"], ok["a"])
        torch.testing.assert_close(back["b"][0], ok["b"][0])
        assert back["b"][1:] == [3, "x"] and back["c"] == np.float32(1.5) and isinstance(back["c"], np.float32)
    (tmp_path / "evil.pkl").write_bytes(pickle.dumps({"x": _Evil()}))
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        with pytest.raises(DataError, match=r"evil.pkl: refused to unpickle (posix|nt)\.system"):
            load_restricted(tmp_path / "evil.pkl")
    finally:
        os.chdir(cwd)
    assert not (tmp_path / "pwned-by-pickle").exists()
    (tmp_path / "t.pkl").write_bytes(pickle.dumps(ok)[:40])
    with pytest.raises(DataError, match="not a readable pickle"):
        load_restricted(tmp_path / "t.pkl")


def _tree_digest(root: Path) -> dict[str, str]:
    import hashlib

    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*")) if p.is_file()}


def _exported_agents(ds, raw, W: int, H: int) -> list[tuple[str, int, np.ndarray, list[str]]]:
    """For each exported window: (scene, start frame, frames (L,), the source agent id of each subject),
    matching each subject to the source agent whose clipped box equals its first seen box."""
    from oostraj_bench.datasets.oostraj_pkl import _clip_boxes

    tr = ds.tracks.to_pandas()
    out = []
    for v, ts, b in zip(raw["video"], raw["timestamp"], raw["bbx"]):
        src = tr[tr["scene_id"] == v]
        times = np.sort(src["t"].unique())
        f0 = int(src[np.isclose(src["t"], float(ts[0]))]["frame"].iloc[0])
        ids = []
        for j in range(b.shape[1]):
            k = int(np.flatnonzero((b[:, j].numpy() != -1).all(-1))[0])
            row = src[src["frame"] == f0 + k]
            clip = _clip_boxes(row[["box_x", "box_y", "box_w", "box_h"]].to_numpy(), W, H)
            want = b[k, j].numpy()[[0, 1, 3, 2]]
            hit = np.flatnonzero(np.isclose(clip, want, atol=1e-3).all(axis=1))
            assert len(hit) == 1, (v, j)
            ids.append(row["agent_id"].iloc[hit[0]])
        out.append((v, f0, np.arange(f0, f0 + b.shape[0]), ids))
        assert len(times) >= b.shape[0]
    return out


def test_export_writes_seen_pedestrians_test_first_and_leak_free(tmp_path: Path, tiny_dataset: Path) -> None:
    from oostraj_bench.datasets.oostraj_pkl import released_boundary

    before = _tree_digest(tiny_dataset)
    sm = export_oostraj_pkl(tiny_dataset, tmp_path / "vifi_data.pkl", length=40, stride=20)
    raw = load_restricted(tmp_path / "vifi_data.pkl")
    n = sm.n_windows
    assert set(raw) == {"video", "timestamp", "bbx", "imu", "nearst_gps", "interl_gps"} and len(raw["bbx"]) == n > 0
    assert raw["bbx"][0].shape == (40, 3, 4) and isinstance(raw["bbx"][0], torch.Tensor)
    assert raw["imu"][0].shape == (40, 3, 19) and raw["interl_gps"][0].shape == (40, 3, 2)
    lat = raw["interl_gps"][0][..., 0]
    assert 40.4 < float(lat.min()) and float(lat.max()) < 40.6  # degrees about the Vi-Fi site
    # every box inside the 1280x720 image, as VoTT's are ([left, top, height, width]); none missing
    b = np.concatenate([x.numpy().reshape(-1, 4) for x in raw["bbx"]])
    assert not (b == -1).any()
    assert (b[:, :2] >= 0).all() and (b[:, 0] + b[:, 3] <= 1280 + 1e-3).all() and (b[:, 1] + b[:, 2] <= 720 + 1e-3).all()
    # the released split (first 80% evaluated) is exactly our test windows, then train
    ds = read_dataset(tiny_dataset)
    split_of = {sid: k for k, v in ds.meta.splits.items() for sid in v}
    nb = released_boundary(n)
    assert nb == sm.n_test and sm.n_train > 0
    assert [split_of[v] for v in raw["video"]] == ["test"] * nb + ["train"] * (n - nb)
    # each subject: a pedestrian seen (visible) on every frame of its window
    types = dict(zip(ds.agents.column("agent_id").to_pylist(), ds.agents.column("type").to_pylist()))
    tr = ds.tracks.to_pandas().set_index(["scene_id", "agent_id", "frame"])
    wins = _exported_agents(ds, raw, 1280, 720)
    for v, f0, frames, ids in wins:
        for aid in ids:
            assert types[aid] == "pedestrian"
            assert tr.loc[[(v, aid, f) for f in frames], "visible"].all()
    # leak-free test windows: a subject is never in two test windows that share a frame
    test = [w for w in wins[:nb]]
    for a in range(len(test)):
        for c in range(a + 1, len(test)):
            (va, fa, _, ia), (vc, fc, _, ic) = test[a], test[c]
            if va == vc and abs(fa - fc) < 40:
                assert not set(ia) & set(ic), (test[a], test[c])
    assert _tree_digest(tiny_dataset) == before, "the source dataset is untouched"
    # gaps: with --min-visible a subject may be unseen on some frames, written as -1
    sm2 = export_oostraj_pkl(tiny_dataset, tmp_path / "gaps.pkl", length=40, stride=20, min_visible=0.5)
    raw2 = load_restricted(tmp_path / "gaps.pkl")
    miss = np.concatenate([(x.numpy() == -1).all(-1).ravel() for x in raw2["bbx"]])
    assert sm2.n_windows >= n and 0 < miss.mean() <= 0.5
    assert ((np.concatenate([x.numpy().reshape(-1, 4) for x in raw2["bbx"]]) == -1).any(-1) == miss).all()
    # other types only when asked
    sm3 = export_oostraj_pkl(tiny_dataset, tmp_path / "all.pkl", length=40, stride=20, types=("pedestrian", "vehicle"))
    raw3 = load_restricted(tmp_path / "all.pkl")
    kinds = {types[a] for w in _exported_agents(ds, raw3, 1280, 720) for a in w[3]}
    assert "vehicle" in kinds and sm3.n_windows >= n


def test_export_round_trip_and_import_checks_boxes(tmp_path: Path, tiny_dataset: Path) -> None:
    sm = export_oostraj_pkl(tiny_dataset, tmp_path / "vifi_data.pkl", length=40, stride=20)
    raw = load_restricted(tmp_path / "vifi_data.pkl")
    n = sm.n_windows
    cfg = import_config("vifi")
    cfg["windows"] = {**cfg["windows"], "t_obs": 20, "t_pred": 20}
    run_import("oostraj-pkl", tmp_path / "vifi_data.pkl", tmp_path / "back", cfg, kind="vifi", progress=False)
    back = read_dataset(tmp_path / "back")
    # the released split read back: its evaluation set is the export's test windows
    assert back.meta.splits["test"] == [f"w{i:05d}" for i in range(sm.n_test)] and back.meta.source == "oostraj-pkl"
    assert set(back.agents.column("type").to_pylist()) == {"pedestrian"}
    # boxes exactly; sensor tracks up to one constant offset for the whole export (one ENU origin)
    ds = read_dataset(tiny_dataset)
    tr = ds.tracks.to_pandas().set_index(["scene_id", "agent_id", "frame"])
    offsets = []
    for i, (v, f0, frames, ids) in enumerate(_exported_agents(ds, raw, 1280, 720)):
        for j, aid in enumerate(ids):
            w = _agent(back, f"w{i:05d}", f"subject{j}")
            got = np.stack([w["box_x"], w["box_y"], w["box_h"], w["box_w"]], axis=1)
            np.testing.assert_array_equal(got, raw["bbx"][i][:, j].numpy().astype(np.float64))
            src = tr.loc[[(v, aid, f) for f in frames], ["sensor_x", "sensor_y"]].to_numpy()
            offsets.append(np.stack([w["sensor_x"], w["sensor_y"]], axis=1) - src)
    off = np.concatenate(offsets)
    assert np.ptp(off, axis=0).max() < 0.01, np.ptp(off, axis=0)  # tangent planes a few hundred m apart: mm
    assert back.meta.extra["enu_origin"][0] == pytest.approx(40.498, abs=0.01)
    # float32 GPS, as the released code stores it: about 0.33 m of rounding at the Vi-Fi site
    raw32 = dict(raw, interl_gps=[g.float() for g in raw["interl_gps"]], nearst_gps=[g.float() for g in raw["nearst_gps"]])
    (tmp_path / "f32.pkl").write_bytes(pickle.dumps(raw32))
    run_import("oostraj-pkl", tmp_path / "f32.pkl", tmp_path / "f32", cfg, kind="vifi", progress=False)
    a, c = read_dataset(tmp_path / "back").tracks, read_dataset(tmp_path / "f32").tracks
    err = np.abs(np.stack([a.column(k).to_numpy() - c.column(k).to_numpy() for k in ("sensor_x", "sensor_y")], 1))
    assert 0.1 < err[:, 0].max() <= 0.34 and err[:, 1].max() <= 0.22, err.max(axis=0)
    # a box outside the image is not in the image and not visible
    bad = dict(raw, bbx=[x.clone() for x in raw["bbx"]])
    bad["bbx"][0][5, 0] = torch.tensor([5000.0, 100.0, 80.0, 30.0])  # [left, top, height, width]
    bad["bbx"][0][6, 0] = torch.tensor([-900.0, 100.0, 80.0, 30.0])
    (tmp_path / "out.pkl").write_bytes(pickle.dumps(bad))
    run_import("oostraj-pkl", tmp_path / "out.pkl", tmp_path / "out", cfg, kind="vifi", progress=False)
    w0 = _agent(read_dataset(tmp_path / "out"), "w00000", "subject0")
    assert not w0["in_image"][5] and not w0["visible"][5] and not w0["in_image"][6] and not w0["visible"][6]
    assert w0["box_x"][5] == 5000.0 and w0["in_image"][4] and w0["visible"][4]
    # the released preprocessing's defect (every subject the same stream) is detected
    raw["interl_gps"] = [g[:, :1].repeat(1, 3, 1) for g in raw["interl_gps"]]
    (tmp_path / "same.pkl").write_bytes(pickle.dumps(raw))
    run_import("oostraj-pkl", tmp_path / "same.pkl", tmp_path / "same", cfg, kind="vifi", progress=False)
    assert "stacking defect" in read_dataset(tmp_path / "same").meta.extra["warning"]
    (tmp_path / "evil.pkl").write_bytes(pickle.dumps({"bbx": [_Evil()]}))
    with pytest.raises(DataError, match="refused to unpickle"):
        run_import("oostraj-pkl", tmp_path / "evil.pkl", tmp_path / "e", cfg, kind="vifi", progress=False)
    assert not (tmp_path / "e").exists()


def test_cli_import_evaluate_and_refusals(tmp_path: Path, capsys, monkeypatch) -> None:
    monkeypatch.setenv("OOSTRAJ_HOME", str(tmp_path / "home"))
    root = write_vifi(tmp_path / "vifi", n_sequences=3)
    cfg = tmp_path / "vifi.toml"
    body = ('seed = 1\n[protocol]\nname = "clean"\nsplit_fractions = [0.34, 0.0, 0.66]\n'
            '[source]\nkind = "vifi"\n[windows]\nt_obs = 20\nt_pred = 20\nstride = 10\nmax_context = 2\n'
            'min_context = 2\nprotocol = "masked"\n')
    cfg.write_text('[task]\nname = "vifi-clean"\n' + body)  # an edited config under the official name: refused
    assert main(["import", "vifi", str(root), "--out", str(tmp_path / "ds"), "--config", str(cfg), "--no-progress"]) == 2
    assert "a registered task, but its config" in capsys.readouterr().err and not (tmp_path / "ds").exists()
    cfg.write_text('[task]\nname = "vifi-small"\n' + body)  # a custom task, with its own name
    assert main(["import", "vifi", str(root), "--out", str(tmp_path / "ds"), "--config", str(cfg), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "task vifi-small" in out
    code = main(["evaluate", "--data", str(tmp_path / "ds"), "--model",  # the dataset names its (unregistered) task
                 "baselines.constant:SensorConstant", "--results", str(tmp_path / "res"), "--n-boot", "20", "--no-progress"])
    assert code == 0, capsys.readouterr().err
    assert "vifi-small SensorConstant seed 0: SUM" in capsys.readouterr().out
    assert main(["evaluate", "--task", "vifi-paper", "--model", "baselines.constant:SensorConstant"]) == 2
    assert "oostraj import vifi ROOT --out DIR --protocol paper" in capsys.readouterr().err
    cfg.write_text(cfg.read_text() + "[extra]\nx = 1\n")
    assert main(["import", "vifi", str(root), "--out", str(tmp_path / "ds2"), "--config", str(cfg)]) == 2
    assert "unknown table" in capsys.readouterr().err and not (tmp_path / "ds2").exists()
    assert main(["import", "vifi", str(root), "--out", str(tmp_path / "ds"), "--protocol", "clean"]) == 2
    assert "already exists" in capsys.readouterr().err
    assert main(["tasks"]) == 0
    listed = capsys.readouterr().out
    assert all(t in listed for t in ("vifi-paper", "vifi-clean", "jrdb-paper", "jrdb-clean"))
    assert main(["export", "oostraj-pkl", str(tmp_path / "ds"), "--out", str(tmp_path / "x.pkl")]) == 2
    assert "no window of 200 frames" in capsys.readouterr().err and not (tmp_path / "x.pkl").exists()


def test_import_the_jrdb_pickle_layout(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    boxes = [np.concatenate([rng.uniform(0, 3000, (60, 3, 1)), rng.uniform(0, 400, (60, 3, 1)), np.full((60, 3, 2), 40.0)], -1)
             for _ in range(5)]
    boxes[0][10, 2] = -1  # a missing subject
    pos = [rng.normal(0, 5, (60, 3, 3)) for _ in range(5)]
    (tmp_path / "jrdb.pkl").write_bytes(pickle.dumps((boxes, [torch.tensor(p) for p in pos])))
    cfg = import_config("jrdb")
    run_import("oostraj-pkl", tmp_path / "jrdb.pkl", tmp_path / "ds", cfg, kind="jrdb", progress=False)
    ds = read_dataset(tmp_path / "ds")
    assert ds.meta.splits["test"] == ["w00000", "w00001", "w00002", "w00003"] and ds.meta.extra["image_size"] == [3760, 480]
    s2 = _agent(ds, "w00000", "subject2")
    assert np.isnan(s2["box_x"][10]) and not s2["visible"][10] and s2["visible"][11]
    np.testing.assert_allclose(s2["sensor_x"], pos[0][:, 2, 0])
    (tmp_path / "bad.pkl").write_bytes(pickle.dumps((boxes, pos[:2])))
    with pytest.raises(DataError, match="5 box windows but 2 position windows"):
        run_import("oostraj-pkl", tmp_path / "bad.pkl", tmp_path / "ds2", cfg, kind="jrdb", progress=False)
