"""Real-data fidelity (issue 13): JRDB's panorama seam and sampling, Vi-Fi's phone clocks, its
camera pose, unknown sensor tags, and imports that give no window. Fixtures in the real formats."""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path

import numpy as np
import pyarrow.compute as pc
import pytest

from oostraj_bench.cli import main
from oostraj_bench.datasets.registry import run_import
from oostraj_bench.datasets.panorama import wrap_x
from oostraj_bench.infra.errors import DataError
from oostraj_bench.data.storage import read_dataset
from real_fixtures import (NY, SITE, camera_box, import_config, seam_centre_x, subject_enu, vifi_camera, write_jrdb,
                           write_vifi_sequence)


def _agent(ds, scene: str, agent: str) -> dict[str, np.ndarray]:
    tr = ds.tracks.filter(pc.and_(pc.equal(ds.tracks.column("scene_id"), scene), pc.equal(ds.tracks.column("agent_id"), agent)))
    return {c: tr.column(c).to_numpy(zero_copy_only=False) for c in tr.column_names}


def _nothing_written(tmp_path: Path, name: str = "ds") -> bool:
    return not (tmp_path / name).exists() and not any(p.name.startswith(f".{name}") for p in tmp_path.iterdir())


# --- JRDB ---------------------------------------------------------------------------------------

def test_jrdb_track_across_the_seam_is_continuous(tmp_path: Path) -> None:
    root = write_jrdb(tmp_path / "jrdb", seqs=("a",), n_frames=90, seam=True)
    raw = json.loads((root / "labels" / "labels_2d_stitched" / "a.json").read_text())["labels"]
    written = np.array([[o["box"][0], o["box"][2]] for f in sorted(raw) for o in raw[f] if o["label_id"] == "pedestrian:4"])
    assert (written[:, 0] + written[:, 1] > 3760).any() and (written[:, 0] < 3760).all()  # JRDB's way: x in [0, 3760)
    assert np.abs(np.diff(written[:, 0])).max() > 3000  # the raw labels jump across the seam
    run_import("jrdb", root, tmp_path / "ds", import_config("jrdb", "clean"), progress=False)
    ds = read_dataset(tmp_path / "ds")
    p4 = _agent(ds, "a", "pedestrian:4")
    centre = p4["box_x"] + p4["box_w"] / 2
    # stored unwrapped: the walker's true centre, continuous, across the seam both ways
    np.testing.assert_allclose(centre, seam_centre_x(p4["frame"] / 15.0), atol=1e-6)
    assert np.abs(np.diff(centre)).max() < 20
    above = centre > 3760
    assert above.any() and (~above).any() and np.abs(np.diff(above.astype(int))).sum() >= 2
    assert p4["in_image"].all() and p4["visible"].all()
    np.testing.assert_allclose(wrap_x(p4["box_x"], 3760), written[:, 0], atol=1e-6)  # wrapped for display
    assert ds.meta.extra["panorama"] is True
    # the other walkers are untouched
    p1 = _agent(ds, "a", "pedestrian:1")
    np.testing.assert_allclose(p1["box_x"], [o["box"][0] for f in sorted(raw) for o in raw[f] if o["label_id"] == "pedestrian:1"])


def test_jrdb_every_sixth_frame_is_read_at_its_true_times(tmp_path: Path) -> None:
    root = write_jrdb(tmp_path / "jrdb", seqs=("a", "b"), n_frames=50, frame_step=6, first_id=3)
    run_import("jrdb", root, tmp_path / "ds", import_config("jrdb", "clean"), progress=False)
    ds = read_dataset(tmp_path / "ds")
    assert ds.meta.hz == pytest.approx(2.5) and ds.meta.extra["label_step"] == 6
    p1 = _agent(ds, "a", "pedestrian:1")
    ids = 3 + 6 * np.arange(50)
    assert p1["frame"].tolist() == list(range(50))  # one scene frame per labelled frame
    stamp = ids / 15.0 + 0.001 * (ids % 7)  # the timestamps file's times of those frames
    np.testing.assert_allclose(p1["t"], stamp - stamp[0], atol=1e-6)  # epoch seconds in float64
    np.testing.assert_allclose(p1["sensor_x"], subject_enu(0, ids / 15.0)[:, 0] - 10.0, atol=1e-9)
    # the window spec stays in labelled frames: 20 + 20 of them = 16 s at 2.5 Hz
    from oostraj_bench.data.samples import WindowSpec
    from oostraj_bench.data.windows import build_windows

    ws = build_windows(ds, "train", WindowSpec(**import_config("jrdb")["windows"]), 3)
    assert len(ws) > 0 and ws.inputs.dt == pytest.approx(0.4)
    # without the timestamps files: frame id / 15 Hz
    root2 = write_jrdb(tmp_path / "jrdb2", seqs=("a",), n_frames=80, frame_step=6, timestamps=False)
    run_import("jrdb", root2, tmp_path / "ds2", import_config("jrdb", "clean"), progress=False)
    np.testing.assert_allclose(np.diff(_agent(read_dataset(tmp_path / "ds2"), "a", "pedestrian:2")["t"]), 0.4)
    # a labelled frame missing in the middle is a frame without labels, not a shift of the rest
    for kind in ("labels_3d", "labels_2d_stitched"):
        f = root2 / "labels" / kind / "a.json"
        d = json.loads(f.read_text())
        del d["labels"][f"{6 * 10:06d}." + ("pcd" if kind == "labels_3d" else "jpg")]
        f.write_text(json.dumps(d))
    run_import("jrdb", root2, tmp_path / "ds3", import_config("jrdb", "clean"), progress=False)
    p = _agent(read_dataset(tmp_path / "ds3"), "a", "pedestrian:2")
    assert 10 not in p["frame"].tolist() and p["frame"][-1] == 79
    np.testing.assert_allclose(p["t"], p["frame"] * 0.4, atol=1e-9)


def test_jrdb_rates_that_differ_and_imports_without_windows_are_refused(tmp_path: Path, capsys) -> None:
    root = write_jrdb(tmp_path / "mixed", seqs=("a",), n_frames=50, frame_step=6)
    write_jrdb(tmp_path / "other", seqs=("b",), n_frames=60)
    for kind in ("labels_3d", "labels_2d_stitched"):
        (root / "labels" / kind / "b.json").write_text((tmp_path / "other" / "labels" / kind / "b.json").read_text())
    with pytest.raises(DataError, match="labelled at different rates: .* every 1 frame.*every 6"):
        run_import("jrdb", root, tmp_path / "ds", import_config("jrdb", "clean"), progress=False)
    # too short for a window: one line naming the longest track, exit 2, nothing written
    short = write_jrdb(tmp_path / "short", seqs=("a", "b"), n_frames=30)
    cfg = tmp_path / "c.toml"
    cfg.write_text('[task]\nname = "jrdb-short"\n[protocol]\nname = "clean"\n[source]\nkind = "jrdb"\n'
                   '[windows]\nt_obs = 20\nt_pred = 20\nstride = 10\nmax_context = 2\nmin_context = 2\nprotocol = "masked"\n')
    assert main(["import", "jrdb", str(short), "--out", str(tmp_path / "ds"), "--config", str(cfg), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "no sequence has 40 frames (20 + 20)" in err and "the longest track is 30 frames (pedestrian:1 of a)" in err
    assert err.count("\n") == 1 and _nothing_written(tmp_path)
    # long enough, but no window has a target with 3 context agents (there are 3 walkers)
    cfg.write_text(cfg.read_text().replace("max_context = 2\nmin_context = 2", "max_context = 3\nmin_context = 3"))
    longer = write_jrdb(tmp_path / "longer", seqs=("a", "b"), n_frames=60)
    assert main(["import", "jrdb", str(longer), "--out", str(tmp_path / "ds"), "--config", str(cfg), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "gives no window of 20 + 20 frames with a target and 3 context agents" in err and "60 frames" in err
    assert _nothing_written(tmp_path)


def test_jrdb_box_wider_than_the_panorama_is_refused(tmp_path: Path) -> None:
    root = write_jrdb(tmp_path / "jrdb", seqs=("a",), n_frames=60)
    p2 = root / "labels" / "labels_2d_stitched" / "a.json"
    d = json.loads(p2.read_text())
    d["labels"]["000007.jpg"][0]["box"][2] = 4000.0
    p2.write_text(json.dumps(d))
    with pytest.raises(DataError, match=r"a.json: labels\[000007\]\[0\].box: 4000 px wide, wider than the 3760-px panorama") as e:
        run_import("jrdb", root, tmp_path / "ds", import_config("jrdb", "clean"), progress=False)
    assert "\n" not in str(e.value) and _nothing_written(tmp_path)


# --- Vi-Fi --------------------------------------------------------------------------------------

START = dt.datetime(2021, 10, 4, 14, 28, 3, 250000, tzinfo=NY)
SEQ = "20211004_142803"


def _offset_table(root: Path, rows: dict[str, dict[str, float]]) -> Path:
    """A ``meta_outdoor.csv`` as the Vi-Fi tools read it: a header, then one row per sequence with
    the phones' offsets (ms) in its last, quoted, multi-line cell."""
    import csv

    path = root / "meta_outdoor.csv"
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["sequence", "collector", "upload", "label", "checked", "valid span", "offsets"])
        for seq, offs in rows.items():
            w.writerow([seq, "Bo", "uploaded", "Labeled", "Yes", "2021-10-04 14:28:03.250000, 2021-10-04 14:28:09.250000",
                        "\n".join(f"{k}: {v:f}" for k, v in offs.items())])
    return path


def test_vifi_phone_clock_offsets_are_applied(tmp_path: Path) -> None:
    shift = {"Subject1": 1.5, "Subject6": -0.8}
    write_vifi_sequence(tmp_path / "true", SEQ, START, 60)
    run_import("vifi", tmp_path / "true", tmp_path / "ref", import_config("vifi", "clean"), progress=False)
    ref = read_dataset(tmp_path / "ref")
    root = tmp_path / "vifi"
    write_vifi_sequence(root, SEQ, START, 60, clock_offsets_s=shift)
    run_import("vifi", root, tmp_path / "raw", import_config("vifi", "clean"), progress=False)  # no table yet
    _offset_table(root, {SEQ: {k: 1000 * v for k, v in shift.items()}, "20211007_133041": {"Hansi": -1800.0}})
    run_import("vifi", root, tmp_path / "ds", import_config("vifi", "clean"), progress=False)
    ds, raw = read_dataset(tmp_path / "ds"), read_dataset(tmp_path / "raw")
    assert ds.meta.extra["clock_offsets_s"] == {SEQ: shift} and ds.meta.extra["clock_offset_table"] == "meta_outdoor.csv"
    def rel(d, s: str) -> dict[int, np.ndarray]:
        """Frame -> the subject's position relative to Subject7's (never shifted): the origin, the
        mean fix, moves with the shifts, so compare positions relative to one another."""
        a, b = _agent(d, SEQ, s), _agent(d, SEQ, "Subject7")
        pb = {int(f): np.array([x, y]) for f, x, y in zip(b["frame"], b["sensor_x"], b["sensor_y"])}
        return {int(f): np.array([x, y]) - pb[int(f)] for f, x, y in zip(a["frame"], a["sensor_x"], a["sensor_y"])
                if int(f) in pb}

    for s in ("Subject1", "Subject6"):
        got, want, uncorrected = rel(ds, s), rel(ref, s), rel(raw, s)
        common = sorted(set(got) & set(want) & set(uncorrected))
        assert len(common) > 40
        # corrected: the phone's track is where the camera saw it at that frame time
        np.testing.assert_allclose([got[f] for f in common], [want[f] for f in common], atol=0.02)
        # uncorrected, it is off by the walker's motion over the offset
        gap = np.hypot(*np.array([uncorrected[f] - want[f] for f in common]).T)
        np.testing.assert_allclose(gap, abs(shift[s]) * np.hypot(0.5, 0.3), atol=0.05)
    # an offset for a phone the sequence does not have: one line, nothing written
    _offset_table(root, {SEQ: {"Subject1": 1500.0, "Hansi": -1800.0}})
    with pytest.raises(DataError, match=r"meta_outdoor.csv: sequence 20211004_142803: phone 'Hansi' matches no phone") as e:
        run_import("vifi", root, tmp_path / "bad", import_config("vifi", "clean"), progress=False)
    assert "\n" not in str(e.value) and _nothing_written(tmp_path, "bad")
    _offset_table(root, {SEQ: {"A": 10.0}})  # 'A' is in every phone's file name
    with pytest.raises(DataError, match="phone 'A' matches 3 phones"):
        run_import("vifi", root, tmp_path / "bad", import_config("vifi", "clean"), progress=False)
    (root / "meta_outdoor.csv").write_text('s,x\n20211004_142803,"Subject1: soon"\n')
    with pytest.raises(DataError, match=r"meta_outdoor.csv: row 2: offsets: 'Subject1: soon': expected 'Name: milliseconds'"):
        run_import("vifi", root, tmp_path / "bad", import_config("vifi", "clean"), progress=False)


def test_vifi_unknown_sensor_tags_are_skipped_and_counted(tmp_path: Path, capsys) -> None:
    root = tmp_path / "vifi"
    rows = tuple(f"{1633372083250 + 100 * k},WiFi-FTM,aa:bb:cc:dd:ee:ff,{3000 + k},120" for k in range(4)) + \
        ("1633372084250,PRESSURE,1013.2",)
    seq = write_vifi_sequence(root, SEQ, START, 60, extra_rows=rows)
    # the first line is skipped as the Vi-Fi tools do, even a data row (here an absurd fix at 0, 0)
    csv = next((seq / "IMU").glob("A_Subject1_*.csv"))
    lines = csv.read_text().splitlines()
    csv.write_text("\n".join([lines[1].split(",")[0] + ",GPS,0.0,0.0,0.0,5.0"] + lines[1:]) + "\n")
    cfg = tmp_path / "c.toml"
    cfg.write_text('[task]\nname = "vifi-tags"\n[protocol]\nname = "clean"\n[source]\nkind = "vifi"\n'
                   '[windows]\nt_obs = 20\nt_pred = 20\nstride = 10\nmax_context = 2\nmin_context = 2\nprotocol = "masked"\n')
    assert main(["import", "vifi", str(root), "--out", str(tmp_path / "ds"), "--config", str(cfg), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "skipped 15 rows of unknown sensor tags (PRESSURE 3, WiFi-FTM 12)" in out
    ds = read_dataset(tmp_path / "ds")
    assert ds.meta.extra["skipped_sensor_rows"] == {"PRESSURE": 3, "WiFi-FTM": 12}
    s1 = _agent(ds, SEQ, "Subject1")
    assert np.abs(s1["sensor_x"]).max() < 100  # no fix at (0, 0): that is 8,000 km away


def test_vifi_camera_pose_gives_a_static_camera_and_the_reference_runs(tmp_path: Path, capsys) -> None:
    from oostraj_bench.geometry.camera import project_points
    from oostraj_bench.evaluation.harness import evaluate_reference
    from oostraj_bench.evaluation.task_data import load_task

    cam = vifi_camera()
    root = tmp_path / "vifi"
    for i in range(3):
        write_vifi_sequence(root, f"20211004_14{28 + 10 * i:02d}03", START + dt.timedelta(minutes=10 * i), 120, camera=cam)
    cfg = tmp_path / "c.toml"
    cfg.write_text('[task]\nname = "vifi-cam"\nseed = 3\n[protocol]\nname = "paper"\n[source]\nkind = "vifi"\n'
                   '[windows]\nt_obs = 20\nt_pred = 20\nstride = 10\nmax_context = 2\nmin_context = 2\nprotocol = "masked"\n'
                   '[reference]\ngps_sigma_white_m = 0.5\ngps_sigma_bias_m = 0.5\n')
    assert main(["import", "vifi", str(root), "--out", str(tmp_path / "ds"), "--config", str(cfg), "--no-progress"]) == 0
    ds = read_dataset(tmp_path / "ds")
    assert ds.meta.camera_mode == "static" and ds.cameras is not None
    assert sorted(ds.cameras.column("scene_id").to_pylist()) == sorted(sum(ds.meta.splits.values(), []))
    assert set(ds.cameras.column("frame").to_pylist()) == {-1}
    assert ds.meta.extra["reference"]["from"] == "the import config's [reference]"
    # the pose, moved from ECEF into the sequence's ENU frame, projects a walker where the fixture's
    # camera (ENU about the site) did; the sequence's origin is its mean GPS fix
    row = ds.cameras.filter(pc.equal(ds.cameras.column("scene_id"), "20211004_142803")).to_pylist()[0]
    K = np.array([[row["fx"], 0, row["cx"]], [0, row["fy"], row["cy"]], [0, 0, 1.0]])
    R = np.array([row[f"r{i}{j}"] for i in (1, 2, 3) for j in (1, 2, 3)]).reshape(3, 3)
    t = np.array([row["t1"], row["t2"], row["t3"]])
    tg = np.arange(-2.0, 12.0 + 2.0, 1.0)
    origin = np.mean([subject_enu(j, tg) for j in range(3)], axis=(0, 1))
    xy = subject_enu(1, np.linspace(0, 11, 12))
    got, _ = project_points(np.c_[xy - origin, np.zeros(len(xy))], K, R, t)
    want, _ = project_points(np.c_[xy, np.zeros(len(xy))], cam.K, cam.R, cam.t)
    np.testing.assert_allclose(got, want, atol=0.05)
    # the true-camera reference runs, with the given parameters, and beats a floor by far
    task = load_task(None, tmp_path / "ds", progress=False)
    rec = evaluate_reference(task, n_boot=20)
    assert "not tuned" in rec.config["parameters"] and rec.config["gps"]["sigma_white_m"] == 0.5
    assert rec.config["process_noise"] == {"pedestrian": 0.1}  # the default, not "tuned" on absent world truth
    ref_sum = rec.score.metrics["sum"].mean
    assert main(["evaluate", "--data", str(tmp_path / "ds"), "--model", "baselines.constant:SensorConstant",
                 "--results", str(tmp_path / "res"), "--n-boot", "20", "--no-progress"]) == 0
    floor = float(capsys.readouterr().out.split("SUM ")[1].split()[0])
    assert ref_sum < 0.05 * floor, (ref_sum, floor)
    # on the board, the reference says its parameters were given, not tuned
    assert main(["reference", "--data", str(tmp_path / "ds"), "--results", str(tmp_path / "res"), "--n-boot", "20",
                 "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["leaderboard", "--results", str(tmp_path / "res")]) == 0
    board = capsys.readouterr().out
    assert "reference with given, untuned noise parameters: no world truth" in board and "SensorConstant" in board


@pytest.mark.parametrize("breakage,match", [
    ("not_rotation", r"R_w2c: not a rotation"),
    ("mirror", r"R_w2c: not a rotation .*det -1"),
    ("t_mismatch", r"T_w2c: does not equal \[R_w2c \| t_w2c\]"),
    ("not_ecef", r"is \d+ m from the RSU position; expected the pose in ECEF metres"),
    ("shape", r"t_w2c: expected a 3 array of finite numbers"),
])
def test_vifi_bad_camera_pose_is_one_line_and_writes_nothing(tmp_path: Path, breakage: str, match: str) -> None:
    root = tmp_path / "vifi"
    seq = write_vifi_sequence(root, SEQ, START, 60, camera=vifi_camera())
    path = next(p for p in seq.glob("*.json"))
    d = json.loads(path.read_text())
    R = np.array(d["R_w2c"])
    if breakage == "not_rotation":
        d["R_w2c"] = (R * 1.01).tolist()
    elif breakage == "mirror":
        d["R_w2c"] = (R * np.array([1, 1, -1])[:, None]).tolist()
        d.pop("T_w2c"), d.pop("T_c2w")
    elif breakage == "t_mismatch":
        d["T_w2c"][0][3] += 1.0
    elif breakage == "not_ecef":  # a pose in some local frame, its centre near the Earth's
        d["t_w2c"] = [[1.0], [2.0], [3.0]]
        d.pop("T_w2c"), d.pop("T_c2w")
    elif breakage == "shape":
        d["t_w2c"] = [1.0, 2.0]
    path.write_text(json.dumps(d))
    with pytest.raises(DataError, match=match) as e:
        run_import("vifi", root, tmp_path / "ds", import_config("vifi", "clean"), progress=False)
    assert "\n" not in str(e.value) and str(path) in str(e.value) and _nothing_written(tmp_path)
