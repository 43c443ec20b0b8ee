"""Vi-Fi (Liu et al., IPSN 2022) raw sequences into the common schema.

A sequence folder (e.g. ``20211004_142306/``) holds:

- ``GND/vott-json-export/*.json``: the VoTT export of the camera's labels. ``assets`` maps an
  asset id to ``{"asset": {"name": "2021-10-04%2014_31_27.338290.png", "size": {...}},
  "regions": [{"tags": ["Subject1"], "boundingBox": {"height", "width", "left", "top"}}]}``.
  The asset name is the frame's local time (the ``:`` of the time written as ``_`` or ``:``,
  the space URL-encoded or not); it is read in the dataset's own time zone (America/New_York),
  never the machine's.
- ``IMU/*.csv``: one file per phone, named with its subject (``A_Subject1_Phone_....csv``); rows
  ``<epoch ms>,<TAG>,<values>`` with tags ACCEL, GYRO, MAG, GRAV, LINEAR (3 values), Quaternion
  (4), GPS (latitude, longitude, ...), STEPCOUNT and STEPDET (ignored). The first line is
  skipped, as the Vi-Fi tools do; rows of other tags are skipped and counted.
- optionally a camera pose JSON in the folder (:mod:`~oostraj_bench.datasets.camera_pose`), and
  a ``meta_outdoor.csv`` of the phones' clock offsets under the root
  (:mod:`~oostraj_bench.datasets.vifi_clocks`).

Each subject gets **its own** GPS and IMU streams, resampled to the camera's frame times (GPS
linearly and by nearest sample, IMU by nearest sample) over the frames its GPS covers; GPS is
converted to local ENU metres about the sequence's mean fix (pymap3d). A subject's box is its
region in that frame (``[left, top, width, height]``); ``Others`` (passers-by without a phone)
have no sensor track and are not imported. The ZED camera's intrinsics are recorded in
``dataset.json`` ``extra.camera_intrinsics``; with a pose file the dataset has a static camera
(``cameras.parquet``), else the camera is unknown.
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass
import re
import urllib.parse
from pathlib import Path
from typing import Any
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

import numpy as np

from oostraj_bench.datasets.scene import AgentTrack, ImportRead, SceneData, StaticCamera, resample_linear, resample_nearest
from oostraj_bench.datasets.parse import number, read_json
from oostraj_bench.datasets.import_config import ImportConfig
from oostraj_bench.infra.errors import DataError

#: The ZED camera of Vi-Fi (1280x720).
VIFI_INTRINSICS = {"fx": 528.365, "fy": 527.925, "cx": 638.925, "cy": 359.28, "width": 1280, "height": 720}

#: IMU tags and their value counts; GPS needs at least latitude and longitude.
IMU_TAGS = {"ACCEL": 3, "GYRO": 3, "MAG": 3, "GRAV": 3, "LINEAR": 3, "Quaternion": 4}
IGNORED_TAGS = ("STEPCOUNT", "STEPDET")
OTHERS_TAG = "Others"
_SUBJECT = re.compile(r"(Subject\d+)")


def find_sequences(root: Path) -> list[Path]:
    """Sequence folders under ``root`` (``root`` itself if it is one): folders with a ``GND/``."""
    if not root.is_dir():
        raise DataError(f"{root}: folder not found")
    if (root / "GND").is_dir():
        return [root]
    seqs = sorted(p.parent for p in root.rglob("GND") if p.is_dir())
    if not seqs:
        raise DataError(f"{root}: no Vi-Fi sequence folder (a folder with GND/vott-json-export/ and IMU/) under it")
    return seqs


def frame_time(name: str, tz: ZoneInfo, where: str) -> float:
    """Epoch seconds of a VoTT asset name such as ``2021-10-04%2014_31_27.338290.png``."""
    stem = urllib.parse.unquote(name).rsplit(".", 1)[0] if name.count(".") >= 2 else urllib.parse.unquote(name)
    date, _, clock = stem.strip().partition(" ")
    try:
        local = _dt.datetime.strptime(f"{date} {clock.replace('_', ':')}", "%Y-%m-%d %H:%M:%S.%f")
    except ValueError:
        raise DataError(f"{where}: asset name {name!r}: expected the frame's local time, e.g. "
                        "'2021-10-04 14_31_27.338290.png'") from None
    return local.replace(tzinfo=tz).timestamp()




def read_vott(path: Path, tz: ZoneInfo, allowed_tags: set[str]) -> tuple[np.ndarray, dict[str, dict[int, np.ndarray]], tuple[int, int]]:
    """Frame times (F,), boxes per tag per frame index, and the image size of a VoTT export."""
    raw = read_json(path)
    assets = raw.get("assets") if isinstance(raw, dict) else None
    if not isinstance(assets, dict) or not assets:
        raise DataError(f"{path}: assets: expected an object of labelled frames")
    frames: list[tuple[float, str, list]] = []
    size = None
    for aid, entry in assets.items():
        w = f"{path}: assets.{aid}"
        asset = entry.get("asset") if isinstance(entry, dict) else None
        if not isinstance(asset, dict) or not isinstance(asset.get("name"), str):
            raise DataError(f"{w}.asset.name: expected the frame's file name")
        regions = entry.get("regions", [])
        if not isinstance(regions, list):
            raise DataError(f"{w}.regions: expected a list")
        if size is None and isinstance(asset.get("size"), dict):
            sz = asset["size"]
            size = (int(number(sz.get("width"), f"{w}.asset.size.width")), int(number(sz.get("height"), f"{w}.asset.size.height")))
        frames.append((frame_time(asset["name"], tz, w), aid, regions))
    if not any(r for _, _, r in frames):
        raise DataError(f"{path}: no regions: the export has no labelled box")
    frames.sort(key=lambda f: (f[0], f[1]))
    times = np.array([f[0] for f in frames])
    keep = np.concatenate([[True], np.diff(times) > 0])  # one asset per frame time
    boxes: dict[str, dict[int, np.ndarray]] = {}
    fi = -1
    for (t, aid, regions), k in zip(frames, keep):
        fi += int(k)
        if not k:
            continue
        for j, reg in enumerate(regions):
            w = f"{path}: assets.{aid}.regions[{j}]"
            tags = reg.get("tags") if isinstance(reg, dict) else None
            if not isinstance(tags, list) or len(tags) != 1 or not isinstance(tags[0], str):
                raise DataError(f"{w}.tags: expected one subject tag, got {tags!r}")
            tag = tags[0]
            if tag not in allowed_tags:
                raise DataError(f"{w}.tags: unknown tag {tag!r} (expected {OTHERS_TAG!r} or a subject with an IMU file: "
                                f"{', '.join(sorted(allowed_tags - {OTHERS_TAG})) or 'none'})")
            bb = reg.get("boundingBox")
            if not isinstance(bb, dict):
                raise DataError(f"{w}.boundingBox: expected {{height, width, left, top}}")
            box = np.array([number(bb.get(k), f"{w}.boundingBox.{k}") for k in ("left", "top", "width", "height")])
            if box[2] <= 0 or box[3] <= 0:
                raise DataError(f"{w}.boundingBox: expected a positive width and height, got {bb}")
            boxes.setdefault(tag, {})[fi] = box
    return times[keep], boxes, size or (VIFI_INTRINSICS["width"], VIFI_INTRINSICS["height"])


def read_imu(path: Path, shift_s: float = 0.0) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], dict[str, int]]:
    """The streams of one phone's CSV and the rows skipped for an unknown sensor tag.

    Returns ``({tag: (times (K,) epoch s on the camera's clock, values (K, C))}, {tag: rows})``,
    each stream sorted in time. As the Vi-Fi tools do, the file's first line is skipped (a header),
    and so are further header lines before the first row; rows of tags other than
    :data:`IMU_TAGS`, GPS and :data:`IGNORED_TAGS` are skipped and counted. ``shift_s`` is the
    phone's clock offset (camera time = phone time + offset).
    """
    rows: dict[str, list[tuple[float, list[float]]]] = {}
    skipped: dict[str, int] = {}
    seen_data = False
    with path.open(encoding="utf-8", errors="replace") as fh:
        for ln, line in enumerate(fh, start=1):
            line = line.strip()
            if ln == 1 or not line:
                continue
            f = [x.strip() for x in line.split(",")]
            try:
                ms = int(f[0])
            except ValueError:
                if not seen_data and ln <= 3:
                    continue  # a header line
                raise DataError(f"{path}:{ln}: timestamp {f[0]!r}: expected milliseconds since the epoch") from None
            seen_data = True
            tag = f[1] if len(f) > 1 else ""
            if tag in IGNORED_TAGS:
                continue
            need = IMU_TAGS.get(tag, 2 if tag == "GPS" else None)
            if need is None:
                skipped[tag] = skipped.get(tag, 0) + 1
                continue
            if len(f) - 2 < need:
                raise DataError(f"{path}:{ln}: {tag}: expected {need} values, got {len(f) - 2}")
            vals = []
            for v in f[2:2 + need]:
                try:
                    x = float(v)
                except ValueError:
                    raise DataError(f"{path}:{ln}: {tag} value {v!r}: expected a number") from None
                if not np.isfinite(x):
                    raise DataError(f"{path}:{ln}: {tag} value {v!r}: expected a finite number")
                vals.append(x)
            if tag == "GPS" and not (abs(vals[0]) <= 90 and abs(vals[1]) <= 180):
                raise DataError(f"{path}:{ln}: GPS: expected latitude, longitude in degrees, got {vals[0]}, {vals[1]}")
            rows.setdefault(tag, []).append((ms / 1000.0 + shift_s, vals))
    out = {}
    for tag, rs in rows.items():
        t = np.array([r[0] for r in rs])
        v = np.array([r[1] for r in rs])
        order = np.argsort(t, kind="stable")
        t, v = t[order], v[order]
        keep = np.concatenate([[True], np.diff(t) > 0])
        out[tag] = (t[keep], v[keep])
    if "GPS" not in out:
        raise DataError(f"{path}: no GPS rows (the phone's position stream)")
    return out, skipped


def subject_of(path: Path) -> str:
    """``Subject<N>`` from a phone file's name."""
    m = _SUBJECT.search(path.name)
    if not m:
        raise DataError(f"{path}: cannot tell the subject from the file name (expected e.g. A_Subject1_Phone_Oct_4,_2021.csv)")
    return m.group(1)


@dataclass
class SequenceRead:
    """One sequence read: its scene, image size, the rows skipped per unknown sensor tag, the clock
    offsets applied (subject -> s) and the camera pose file used (None: no camera)."""

    scene: SceneData
    size: tuple[int, int]
    skipped: dict[str, int]
    offsets_s: dict[str, float]
    pose_file: Path | None


def _phone_files(imu_dir: Path) -> dict[str, Path]:
    csvs = sorted(imu_dir.glob("*.csv"))
    if not csvs:
        raise DataError(f"{imu_dir}: no phone CSV files")
    phones: dict[str, Path] = {}
    for c in csvs:
        s = subject_of(c)
        if s in phones:
            raise DataError(f"{c}: a second file for {s} (the first is {phones[s].name})")
        phones[s] = c
    return phones


def read_sequence(seq: Path, tz: ZoneInfo, offsets: dict[str, dict[str, float]] | None = None,
                  offsets_path: Path | None = None, pose_path: Path | None = None) -> SequenceRead:
    """One sequence folder as a scene, in ENU metres about its mean GPS fix.

    ``offsets``: the clock offset table (:func:`~oostraj_bench.datasets.vifi_clocks.read_offset_table`)
    read from ``offsets_path``; ``pose_path``: a camera pose file for a sequence that has none of
    its own (:func:`~oostraj_bench.datasets.camera_pose.find_camera_pose`).
    """
    import pymap3d

    from oostraj_bench.datasets.camera_pose import find_camera_pose, pose_in_enu, read_camera_pose
    from oostraj_bench.datasets.vifi_clocks import phone_offsets

    vott_dir, imu_dir = seq / "GND" / "vott-json-export", seq / "IMU"
    for d in (vott_dir, imu_dir):
        if not d.is_dir():
            raise DataError(f"{d}: folder not found")
    exports = sorted(vott_dir.glob("*.json"))
    if len(exports) != 1:
        raise DataError(f"{vott_dir}: expected one VoTT JSON export, found {len(exports)}")
    files = _phone_files(imu_dir)
    shift = phone_offsets(offsets[seq.name], files, seq.name, offsets_path) if offsets and seq.name in offsets else {}
    phones: dict[str, tuple[Path, dict]] = {}
    skipped: dict[str, int] = {}
    for s, c in files.items():
        streams, skip = read_imu(c, shift.get(s, 0.0))
        phones[s] = (c, streams)
        for tag, n in skip.items():
            skipped[tag] = skipped.get(tag, 0) + n
    t_frames, boxes, size = read_vott(exports[0], tz, set(phones) | {OTHERS_TAG})
    lat_lon = np.concatenate([p[1]["GPS"][1][:, :2] for p in phones.values()])
    lat0, lon0 = lat_lon.mean(axis=0)
    agents = []
    for subj, (csv, streams) in sorted(phones.items()):
        tg, ll = streams["GPS"]
        cover = np.flatnonzero((t_frames >= tg[0]) & (t_frames <= tg[-1]))
        if cover.size == 0:
            raise DataError(f"{csv}: GPS timestamps {tg[0]:.3f}..{tg[-1]:.3f} s do not overlap the camera frames "
                            f"{t_frames[0]:.3f}..{t_frames[-1]:.3f} s of {exports[0]}")
        e, n, _ = pymap3d.geodetic2enu(ll[:, 0], ll[:, 1], np.zeros(len(ll)), lat0, lon0, 0.0)
        enu = np.stack([np.asarray(e), np.asarray(n)], axis=1)
        tf = t_frames[cover]
        box = np.full((cover.size, 4), np.nan)
        mine = boxes.get(subj, {})
        if mine:
            idx = np.array(sorted(mine))
            pos = np.searchsorted(cover, idx)
            ok = (pos < cover.size) & (cover[np.minimum(pos, cover.size - 1)] == idx)
            box[pos[ok]] = np.stack([mine[i] for i in idx[ok]])
        imu = {}
        for tag, (ti, vi) in streams.items():
            if tag == "GPS":
                continue
            names = ("w", "x", "y", "z") if tag == "Quaternion" else ("x", "y", "z")
            res = resample_nearest(ti, vi, tf) if len(ti) > 1 else np.repeat(vi, len(tf), axis=0)
            for k, nm in enumerate(names):
                imu[f"imu_{tag.lower()}_{nm}"] = res[:, k]
        agents.append(AgentTrack(
            agent_id=subj, type="pedestrian", frames=cover, sensor=resample_linear(tg, enu, tf),
            sensor_nearest=resample_nearest(tg, enu, tf), box=box, visible=np.isfinite(box).all(axis=1),
            occlusion=np.full(cover.size, np.nan), imu=imu))
    pose_file = find_camera_pose(seq) or pose_path
    camera = None
    if pose_file is not None:
        R, t = pose_in_enu(read_camera_pose(pose_file), float(lat0), float(lon0), 0.0)
        f = VIFI_INTRINSICS
        K = np.array([[f["fx"], 0.0, f["cx"]], [0.0, f["fy"], f["cy"]], [0.0, 0.0, 1.0]])
        camera = StaticCamera(K, R, t, int(size[0]), int(size[1]))
    return SequenceRead(SceneData(seq.name, t_frames - t_frames[0], agents, camera), size, skipped, shift, pose_file)


def read_vifi(root: Path, cfg: ImportConfig, *, progress: bool = True, camera_pose: str | Path | None = None) -> ImportRead:
    """Every Vi-Fi sequence under ``root``, read under import config ``cfg``
    (``oostraj_bench/datasets/configs/vifi-paper.toml``: the task name and seed, the split
    protocol, the frame rate, the time zone and the window spec).

    A ``meta_outdoor.csv`` under ``root`` corrects the phones' clocks
    (:mod:`~oostraj_bench.datasets.vifi_clocks`); a camera pose in a sequence folder, or
    ``camera_pose`` for every sequence without one, gives the dataset its static camera
    (:mod:`~oostraj_bench.datasets.camera_pose`). ``dataset.json`` ``extra`` records what was
    applied and skipped.
    """
    from oostraj_bench.datasets.vifi_clocks import find_offset_table, read_offset_table
    from oostraj_bench.infra.progress import progress_bar

    try:
        tz = ZoneInfo(cfg.source.timezone)
    except (ZoneInfoNotFoundError, ValueError):
        raise DataError(f"source.timezone: unknown time zone {cfg.source.timezone!r}") from None
    pose_path = Path(camera_pose) if camera_pose is not None else None
    if pose_path is not None and not pose_path.is_file():
        raise DataError(f"{pose_path}: camera pose file not found")
    seqs = find_sequences(root)
    table_path = find_offset_table(root)
    table = read_offset_table(table_path) if table_path is not None else None
    reads: list[SequenceRead] = []
    bar = progress_bar(len(seqs), "import vifi", unit="seq", enabled=progress)
    for s in seqs:
        reads.append(read_sequence(s, tz, table, table_path, pose_path))
        bar.update(1)
    bar.close()
    scenes = [r.scene for r in reads]
    if len({s.scene_id for s in scenes}) != len(scenes):
        raise DataError(f"{root}: two sequence folders share a name; give each its own")
    skipped: dict[str, int] = {}
    for r in reads:
        for tag, n in r.skipped.items():
            skipped[tag] = skipped.get(tag, 0) + n
    extra: dict[str, Any] = {"camera_intrinsics": VIFI_INTRINSICS, "sequences": [s.name for s in seqs],
                             "timezone": cfg.source.timezone,
                             "clock_offsets_s": {r.scene.scene_id: r.offsets_s for r in reads if r.offsets_s},
                             "skipped_sensor_rows": dict(sorted(skipped.items()))}
    if table_path is not None:
        extra["clock_offset_table"] = table_path.name
    if any(r.pose_file for r in reads):
        extra["camera_pose"] = {r.scene.scene_id: r.pose_file.name for r in reads if r.pose_file}
        extra["reference"] = cfg.reference.as_meta(cfg.reference_given)
    return ImportRead(scenes, source_version="vott-2.1", hz=cfg.source.hz, image_size=reads[-1].size, extra=extra)
