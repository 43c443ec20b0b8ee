"""JRDB (JackRabbot dataset) label files into the common schema.

Under the data root:

- ``labels/labels_3d/<seq>.json``: ``{"labels": {"000123.pcd": [{"label_id": "pedestrian:12",
  "box": {"cx", "cy", "cz", "l", "w", "h", "rot_z"}, "attributes": {...}}]}}``: 3D boxes in the
  robot's frame (metres). Their centres ``(cx, cy)`` are the **sensor track**, as in the paper
  (JRDB has no GPS; an import config's ``[noise.gps]`` adds the generator's GPS noise on top).
- ``labels/labels_2d_stitched/<seq>.json``: ``{"labels": {"000123.jpg": [{"label_id": ...,
  "box": [x, y, w, h], "attributes": {"occlusion": "Fully_visible", "truncated": "false"}}]}}``
  on the 3760x480 stitched image: the **visual track**. ``occlusion`` is one of
  Fully_visible, Mostly_visible, Severely_occluded, Fully_occluded, stored as the fractions
  0, 0.25, 0.75, 1; a box is ``visible`` when it is at most mostly visible.
- ``timestamps/<seq>/frames_pc.json`` or ``frames_img.json`` (optional): ``{"data":
  [{"frame_id": 123, "timestamp": ...}]}``, the frame times; without them a frame's time is
  ``frame_id / hz``.

A sequence is read as a sequence of its labelled frames (a release may keep every 6th frame:
the dataset's rate is then ``hz / 6``). The stitched image is a cylindrical panorama, not a
pinhole image: the camera is ``unknown``, and box ``x`` is stored unwrapped along each track
(:mod:`~oostraj_bench.datasets.panorama`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from oostraj_bench.datasets.scene import AgentTrack, ImportRead, SceneData
from oostraj_bench.datasets.panorama import JRDB_STITCHED_SIZE, unwrap_track_x
from oostraj_bench.datasets.parse import number, read_json
from oostraj_bench.datasets.import_config import ImportConfig
from oostraj_bench.infra.errors import DataError

STITCHED_SIZE = JRDB_STITCHED_SIZE
OCCLUSION = {"Fully_visible": 0.0, "Mostly_visible": 0.25, "Severely_occluded": 0.75, "Fully_occluded": 1.0}
TYPES = {"pedestrian": "pedestrian"}




def _labels(path: Path) -> dict[int, list]:
    raw = read_json(path)
    labels = raw.get("labels") if isinstance(raw, dict) else None
    if not isinstance(labels, dict):
        raise DataError(f"{path}: labels: expected an object of frames")
    out = {}
    for key, objs in labels.items():
        try:
            frame = int(Path(key).stem)
        except ValueError:
            raise DataError(f"{path}: labels.{key}: expected a frame file name like '000123.pcd'") from None
        if not isinstance(objs, list):
            raise DataError(f"{path}: labels.{key}: expected a list of boxes")
        out[frame] = objs
    return out




def _label_id(obj: Any, where: str) -> str:
    lid = obj.get("label_id") if isinstance(obj, dict) else None
    if not isinstance(lid, str) or ":" not in lid:
        raise DataError(f"{where}.label_id: expected an id like 'pedestrian:12', got {lid!r}")
    kind = lid.split(":", 1)[0]
    if kind not in TYPES:
        raise DataError(f"{where}.label_id: unknown kind {kind!r} in {lid!r} (expected {', '.join(TYPES)})")
    return lid


def label_step(frame_ids: np.ndarray) -> int:
    """The labelling step of a sequence: the greatest common divisor of the gaps between its
    labelled frame ids (n,), increasing (6 for a release that keeps every 6th frame; 1 for one frame)."""
    gaps = np.diff(frame_ids)
    return int(np.gcd.reduce(gaps)) if gaps.size else 1


def frame_times(root: Path, seq: str, frame_ids: np.ndarray, hz: float) -> np.ndarray:
    """(n,) seconds from the first labelled frame at the labelled frame ids (n,): the timestamps
    file's where present, else ``frame_id / hz`` (the camera's true frame times either way)."""
    for name in ("frames_pc.json", "frames_img.json"):
        p = root / "timestamps" / seq / name
        if not p.is_file():
            continue
        raw = read_json(p)
        data = raw.get("data") if isinstance(raw, dict) else None
        if not isinstance(data, list):
            raise DataError(f"{p}: data: expected a list of frames")
        by_id: dict[int, float] = {}
        for i, d in enumerate(data):
            w = f"{p}: data[{i}]"
            if not isinstance(d, dict):
                raise DataError(f"{w}: expected an object")
            by_id[int(number(d.get("frame_id"), f"{w}.frame_id"))] = number(d.get("timestamp"), f"{w}.timestamp")
        missing = [int(f) for f in frame_ids if int(f) not in by_id]
        if missing:
            raise DataError(f"{p}: no timestamp for labelled frame {missing[0]}")
        t = np.array([by_id[int(f)] for f in frame_ids])
        if (np.diff(t) <= 0).any():
            raise DataError(f"{p}: timestamps do not increase (frame {int(frame_ids[np.flatnonzero(np.diff(t) <= 0)[0] + 1])})")
        return t - t[0]
    return (frame_ids - frame_ids[0]) / hz


def read_sequence(root: Path, seq: str, hz: float) -> tuple[SceneData, int]:
    """One JRDB sequence as a scene of its labelled frames, and its labelling step.

    Frames are the labelled frame ids (3D or 2D) on their step's grid: scene frame
    ``(frame_id - first) // step``, at the frame's true time (:func:`frame_times`); a labelled id
    missing from the grid is a frame without labels. Box ``x`` is unwrapped along each track
    (:func:`~oostraj_bench.datasets.panorama.unwrap_track_x`).
    """
    p3 = root / "labels" / "labels_3d" / f"{seq}.json"
    p2 = root / "labels" / "labels_2d_stitched" / f"{seq}.json"
    l3, l2 = _labels(p3), _labels(p2)
    if not l3:
        raise DataError(f"{p3}: labels: no frames")
    ids = np.array(sorted(set(l3) | set(l2)), dtype=np.int64)
    step = label_step(ids)
    grid = np.arange(ids[0], ids[-1] + 1, step)
    sensor: dict[str, dict[int, tuple[float, float]]] = {}
    dims: dict[str, list[tuple[float, float, float]]] = {}
    for f, objs in l3.items():
        for j, o in enumerate(objs):
            w = f"{p3}: labels[{f:06d}][{j}]"
            lid = _label_id(o, w)
            box = o.get("box")
            if not isinstance(box, dict):
                raise DataError(f"{w}.box: expected {{cx, cy, cz, l, w, h, rot_z}}")
            sensor.setdefault(lid, {})[f] = (number(box.get("cx"), f"{w}.box.cx"), number(box.get("cy"), f"{w}.box.cy"))
            dims.setdefault(lid, []).append(tuple(number(box.get(k), f"{w}.box.{k}") for k in ("l", "w", "h")))
    boxes: dict[str, dict[int, tuple[np.ndarray, float]]] = {}
    for f, objs in l2.items():
        for j, o in enumerate(objs):
            w = f"{p2}: labels[{f:06d}][{j}]"
            lid = _label_id(o, w)
            b = o.get("box")
            if not (isinstance(b, list) and len(b) == 4):
                raise DataError(f"{w}.box: expected [x, y, w, h], got {b!r}")
            bb = np.array([number(v, f"{w}.box[{k}]") for k, v in enumerate(b)])
            if bb[2] <= 0 or bb[3] <= 0:
                raise DataError(f"{w}.box: expected a positive width and height, got {b!r}")
            if bb[2] > STITCHED_SIZE[0]:
                raise DataError(f"{w}.box: {bb[2]:g} px wide, wider than the {STITCHED_SIZE[0]}-px panorama")
            attributes = o.get("attributes") or {}
            if not isinstance(attributes, dict):
                raise DataError(f"{w}.attributes: expected an object, got {attributes!r}")
            occ_name = attributes.get("occlusion")
            if occ_name is None:
                occ = np.nan
            elif isinstance(occ_name, str) and occ_name in OCCLUSION:
                occ = OCCLUSION[occ_name]
            else:
                raise DataError(f"{w}.attributes.occlusion: unknown value {occ_name!r} (expected one of {', '.join(OCCLUSION)})")
            boxes.setdefault(lid, {})[f] = (bb, occ)
    t_lab = frame_times(root, seq, ids, hz)
    t = np.interp(grid, ids, t_lab)  # grid frames without labels: times between their neighbours'
    agents = []
    for lid in sorted(sensor):
        fr = np.array(sorted(sensor[lid]))
        xy = np.array([sensor[lid][f] for f in fr])
        box = np.full((len(fr), 4), np.nan)
        occ = np.full(len(fr), np.nan)
        for k, f in enumerate(fr):
            if f in boxes.get(lid, {}):
                box[k], occ[k] = boxes[lid][f]
        box = unwrap_track_x(box, STITCHED_SIZE[0], f"{p2}: {lid}")
        visible = np.isfinite(box).all(axis=1) & ~(np.nan_to_num(occ, nan=0.0) > 0.5)
        agents.append(AgentTrack(lid, TYPES[lid.split(":", 1)[0]], (fr - ids[0]) // step, xy, xy.copy(), box, visible, occ,
                                 tuple(np.median(np.array(dims[lid]), axis=0)), world=xy.copy()))
    return SceneData(seq, t, agents), step


def read_jrdb(root: Path, cfg: ImportConfig, *, progress: bool = True) -> ImportRead:
    """Every JRDB sequence of ``root/labels``, read under import config ``cfg``."""
    from oostraj_bench.infra.progress import progress_bar

    d3, d2 = root / "labels" / "labels_3d", root / "labels" / "labels_2d_stitched"
    for d in (d3, d2):
        if not d.is_dir():
            raise DataError(f"{d}: folder not found")
    seqs = sorted(p.stem for p in d3.glob("*.json"))
    if not seqs:
        raise DataError(f"{d3}: no sequence label files (*.json)")
    for s in seqs:
        if not (d2 / f"{s}.json").is_file():
            raise DataError(f"{d2 / (s + '.json')}: file not found (the 2D labels of sequence {s})")
    scenes, steps = [], {}
    bar = progress_bar(len(seqs), "import jrdb", unit="seq", enabled=progress)
    for s in seqs:
        sc, steps[s] = read_sequence(root, s, cfg.source.hz)
        scenes.append(sc)
        bar.update(1)
    bar.close()
    if len(set(steps.values())) > 1:
        (a, sa), (b, sb) = sorted({v: k for k, v in steps.items()}.items())[:2]
        raise DataError(f"{d2}: sequences labelled at different rates: {sa} every {a} frame(s), {sb} every {b}; "
                        "import them as separate tasks")
    step = steps[seqs[0]]
    return ImportRead(scenes, source_version="labels", hz=cfg.source.hz / step, image_size=STITCHED_SIZE, panorama=True,
                      extra={"sequences": seqs, "sensor": "3D box centres (robot frame)" +
                             (" + synthetic GPS noise" if cfg.noise else ""), "panorama": True, "label_step": step})
