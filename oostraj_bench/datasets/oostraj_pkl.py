"""The paper's preprocessed pickles, in and out.

``vifi_data.pkl`` (as the OOSTraj authors distribute it) is a dict of parallel lists, one entry
per window of 200 frames (stride 50): ``video`` (sequence name), ``timestamp`` (200,), ``bbx``
(200, S, 4) boxes ``[left, top, height, width]`` with -1 where a subject is missing, ``imu``
(200, S, 19), ``nearst_gps`` and ``interl_gps`` (200, S, 2) latitude/longitude in degrees,
nearest-sample and linearly resampled. Entries are torch tensors or numpy arrays.
``jrdb.pkl`` is a pair ``(boxes, positions)`` of such window lists: (200, S, 4) boxes
``[x, y, w, h]`` and (200, S, >= 2) 3D-box centres in metres (this layout is inferred from the
released loader; no file was available to check it against).

Both are read with :func:`oostraj_bench.infra.safe_pickle.load_restricted`: arrays and tensors only.
Each window becomes a scene ``w00000``, ...; with the ``paper`` protocol the first 80% of
windows are ``test`` and the rest ``train`` (the released split, whose windows overlap across it);
with ``clean``, whole videos go to one split.

:func:`export_oostraj_pkl` writes any dataset of this schema in the ``vifi_data.pkl`` layout,
as Vi-Fi holds its windows (subjects seen by the camera, boxes in the image, the test windows
first), so the released code can be trained and evaluated on synthetic data.
"""

from __future__ import annotations

import io
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from oostraj_bench.datasets.scene import AgentTrack, ImportRead, SceneData
from oostraj_bench.datasets.panorama import JRDB_STITCHED_SIZE as STITCHED_SIZE, unwrap_track_x
from oostraj_bench.datasets.import_config import ImportConfig
from oostraj_bench.infra.errors import DataError

VIFI_KEYS = ("video", "timestamp", "bbx", "imu", "nearst_gps", "interl_gps")
#: Where exported tracks are placed on the globe: the Vi-Fi site's surveyed RSU position.
EXPORT_ORIGIN = (40.49818389, -74.4472481, 0.0)


def _array(x: Any, where: str, ndim: int, last: int | None = None) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    a = np.asarray(x)
    if a.dtype.kind not in "fiu" or a.ndim != ndim or (last is not None and a.shape[-1] < last):
        want = f"{ndim} dimensions" + (f", last >= {last}" if last else "")
        raise DataError(f"{where}: expected a numeric array with {want}, got shape {a.shape} dtype {a.dtype}")
    return a.astype(np.float64)


def _windows_vifi(raw: Any, path: Path) -> list[dict[str, Any]]:
    if not isinstance(raw, dict):
        raise DataError(f"{path}: expected a dict with keys {', '.join(VIFI_KEYS)}, got {type(raw).__name__}")
    missing = [k for k in VIFI_KEYS if k not in raw]
    if missing:
        raise DataError(f"{path}: missing key {missing[0]!r} (expected {', '.join(VIFI_KEYS)})")
    n = len(raw["bbx"])
    for k in VIFI_KEYS:
        if len(raw[k]) != n:
            raise DataError(f"{path}: {k}: {len(raw[k])} windows, but bbx has {n}")
    out = []
    for i in range(n):
        w = f"{path}: window {i}"
        bbx = _array(raw["bbx"][i], f"{w}: bbx", 3, 4)
        L, S = bbx.shape[:2]
        gps = _array(raw["interl_gps"][i], f"{w}: interl_gps", 3, 2)
        near = _array(raw["nearst_gps"][i], f"{w}: nearst_gps", 3, 2)
        if gps.shape[:2] != (L, S) or near.shape[:2] != (L, S):
            raise DataError(f"{w}: interl_gps/nearst_gps: expected ({L}, {S}, 2) like bbx, got {gps.shape}, {near.shape}")
        ts = _array(raw["timestamp"][i], f"{w}: timestamp", 1) if np.ndim(raw["timestamp"][i]) == 1 else np.arange(L) / 10.0
        box = bbx[..., [0, 1, 3, 2]]  # [left, top, height, width] -> [left, top, width, height]
        box[(bbx == -1).all(axis=-1)] = np.nan
        out.append({"video": str(raw["video"][i]), "t": ts if len(ts) == L else np.arange(L) / 10.0, "box": box,
                    "gps": gps[..., :2], "near": near[..., :2], "degrees": True})
    return out


def _windows_jrdb(raw: Any, path: Path) -> list[dict[str, Any]]:
    if not (isinstance(raw, (tuple, list)) and len(raw) == 2):
        raise DataError(f"{path}: expected a pair (boxes, positions), got {type(raw).__name__}")
    boxes, pos = raw
    if len(boxes) != len(pos):
        raise DataError(f"{path}: {len(boxes)} box windows but {len(pos)} position windows")
    out = []
    for i in range(len(boxes)):
        b = _array(boxes[i], f"{path}: window {i}: boxes", 3, 4)[..., :4]
        p = _array(pos[i], f"{path}: window {i}: positions", 3, 2)[..., :2]
        if p.shape[:2] != b.shape[:2]:
            raise DataError(f"{path}: window {i}: positions {p.shape} do not match boxes {b.shape}")
        b = b.copy()
        b[(b == -1).all(axis=-1)] = np.nan
        out.append({"video": "jrdb", "t": np.arange(len(b)) / 15.0, "box": b, "gps": p, "near": p, "degrees": False})
    return out


def read_oostraj_pkl(path: Path, cfg: ImportConfig, *, progress: bool = True, kind: str = "vifi") -> ImportRead:
    """The paper's ``vifi_data.pkl`` (``kind = "vifi"``) or ``jrdb.pkl`` (``"jrdb"``), read under
    import config ``cfg``; one scene per window, split as the released code splits them.

    Every subject is a ``pedestrian`` (a pickle does not tell types; both hold people). Vi-Fi GPS
    goes to ENU metres about **one** origin for the whole pickle, the mean of its fixes (recorded
    in ``extra.enu_origin``), so that windows of one site share a frame; JRDB box ``x`` is
    unwrapped along each subject's track (:mod:`~oostraj_bench.datasets.panorama`). A box whose
    centre is outside the image is ``in_image = visible = False``.
    """
    import pymap3d

    from oostraj_bench.datasets.splits import clean_split
    from oostraj_bench.infra.safe_pickle import load_restricted

    p = Path(path)
    raw = load_restricted(p)
    wins = _windows_vifi(raw, p) if kind == "vifi" else _windows_jrdb(raw, p)
    if not wins:
        raise DataError(f"{p}: no windows")
    origin = (0.0, 0.0)
    if kind == "vifi":  # one ENU origin for the whole pickle: the mean of its fixes
        ll = np.concatenate([w["gps"].reshape(-1, 2) for w in wins])
        ll = ll[(ll != -1).all(axis=1) & np.isfinite(ll).all(axis=1)]
        origin = tuple(ll.mean(axis=0)) if len(ll) else origin
    scenes, same_stream = [], 0
    for i, w in enumerate(wins):
        L, S = w["box"].shape[:2]
        agents = []
        tracks = []
        for key in ("gps", "near"):
            xy = w[key]
            if w["degrees"]:
                lat0, lon0 = origin
                e, n, _ = pymap3d.geodetic2enu(xy[..., 0], xy[..., 1], np.zeros(xy.shape[:2]), lat0, lon0, 0.0)
                xy = np.stack([np.asarray(e), np.asarray(n)], axis=-1)
            tracks.append(xy)
        if S > 1 and all(np.array_equal(w["gps"][:, 0], w["gps"][:, j]) for j in range(1, S)):
            same_stream += 1
        for j in range(S):
            box = w["box"][:, j]
            if kind == "jrdb":
                box = unwrap_track_x(box, STITCHED_SIZE[0], f"{p}: window {i}: subject {j}")
            agents.append(AgentTrack(f"subject{j}", "pedestrian", np.arange(L), tracks[0][:, j], tracks[1][:, j], box,
                                     np.isfinite(box).all(axis=1), np.full(L, np.nan)))
        t = np.asarray(w["t"], dtype=np.float64)
        if not (np.isfinite(t).all() and (np.diff(t) > 0).all()):
            t = np.arange(L) / cfg.source.hz
        scenes.append(SceneData(f"w{i:05d}", t - t[0], agents))
    ids = [s.scene_id for s in scenes]
    if cfg.protocol.name == "paper":
        n_test = int(np.floor(cfg.protocol.test_fraction * len(ids)))
        splits = {"test": ids[:n_test], "train": ids[n_test:], "val": []}
    else:
        _, by_video = clean_split({w["video"]: 1 for w in wins}, tuple(cfg.protocol.split_fractions), cfg.task.seed)
        part = {v: split for split, vs in by_video.items() for v in vs}
        splits = {s: [sid for sid, w in zip(ids, wins) if part[w["video"]] == s] for s in ("train", "val", "test")}
    size = (1280, 720) if kind == "vifi" else STITCHED_SIZE
    extra: dict[str, Any] = {"pickle": p.name, "windows": len(wins),
                             "agent_types": "pedestrian (a pickle does not tell; Vi-Fi and JRDB's pickles hold people)"}
    if kind == "vifi":
        extra["enu_origin"] = [float(origin[0]), float(origin[1])]
    else:
        extra["panorama"] = True
    if same_stream:
        extra["warning"] = (f"{same_stream} of {len(wins)} windows give every subject the same sensor stream "
                            "(the released preprocessing's stacking defect); their context pairs carry no information")
    return ImportRead(scenes, source_version=kind, hz=cfg.source.hz, image_size=size, extra=extra,
                      panorama=kind == "jrdb", splits=splits)




@dataclass(frozen=True)
class ExportSummary:
    """What :func:`export_oostraj_pkl` wrote.

    Attributes:
        n_test: windows of the test split, written first (the released code's evaluation set).
        n_train: windows of the train split, written after them.
        test_available: test windows the cut found (``n_test`` unless some were dropped so that
            the released 80/20 split falls exactly between test and train).
        train_available: train windows the cut found (a seeded subset of ``n_train`` is written).
        length: frames per window; subjects: agents per window.
    """

    n_test: int
    n_train: int
    test_available: int
    train_available: int
    length: int
    subjects: int

    @property
    def n_windows(self) -> int:
        return self.n_test + self.n_train


def released_boundary(n_windows: int, test_fraction: float = 0.8) -> int:
    """How many of ``n_windows`` windows the released code evaluates on: the first
    ``floor(test_fraction * n_windows)`` (it trains on the rest)."""
    return int(np.floor(test_fraction * n_windows + 1e-9))


def balance_for_released_split(n_test: int, n_train: int, test_fraction: float = 0.8) -> tuple[int, int]:
    """``(test, train)`` window counts, at most ``(n_test, n_train)``, for which the released split
    of ``test + train`` windows (test written first) evaluates on exactly the test windows:
    the most test windows first, then the most train windows."""
    ratio = (1 - test_fraction) / test_fraction
    for nt in range(n_test, 0, -1):
        near = range(max(1, int(nt * ratio) - 2), min(n_train, int(np.ceil((nt + 1) * ratio)) + 2) + 1)
        fits = [nr for nr in near if released_boundary(nt + nr, test_fraction) == nt]
        if fits:
            return nt, max(fits)
    return 0, 0


def _clip_boxes(box: np.ndarray, W: int, H: int) -> np.ndarray:
    """Boxes (..., 4) ``[x, y, w, h]`` px clipped to the image ``[0, W] x [0, H]``, as an annotator
    draws the part of an agent inside the frame (NaN where nothing is left)."""
    x0, y0 = np.clip(box[..., 0], 0, W), np.clip(box[..., 1], 0, H)
    x1, y1 = np.clip(box[..., 0] + box[..., 2], 0, W), np.clip(box[..., 1] + box[..., 3], 0, H)
    out = np.stack([x0, y0, x1 - x0, y1 - y0], axis=-1)
    out[~((x1 > x0) & (y1 > y0))] = np.nan
    return out


def _export_windows(sc, length: int, stride: int, n_subjects: int, types: tuple[str, ...], min_visible: float,
                    leak_free: bool, W: int, H: int, rng: np.random.Generator) -> list[tuple[int, np.ndarray]]:
    """``(start, subjects)`` windows of one scene of :func:`oostraj_bench.data.dense.dense_scenes`.

    A subject has a sensor track on every frame of the window, is of one of ``types`` and is seen
    (visible, its box centre in the image) on at least ``min_visible`` of the window's frames.
    ``leak_free``: no subject is in two windows that share a frame (test split).
    """
    from oostraj_bench.data.eligibility import window_all

    F = sc.exists.shape[1]
    starts = np.arange(0, F - length + 1, stride)
    if starts.size == 0:
        return []
    typed = np.isin(sc.agent_types.astype(str), list(types))[:, None]
    tracked = window_all(sc.exists & np.isfinite(sc.sensor).all(-1) & np.isfinite(sc.nearest).all(-1), starts, length)
    seen = sc.exists & sc.visible & np.isfinite(_clip_boxes(sc.box, W, H)).all(-1) & typed
    cs = np.concatenate([np.zeros((seen.shape[0], 1), np.int64), np.cumsum(seen, axis=1)], axis=1)
    need = int(np.ceil(min_visible * length - 1e-9))
    ok = tracked & ((cs[:, starts + length] - cs[:, starts]) >= need)
    out: list[tuple[int, np.ndarray]] = []
    last_used = np.full(seen.shape[0], -10 ** 9)
    for si, s in enumerate(starts):
        cand = np.flatnonzero(ok[:, si])
        if leak_free:
            cand = cand[last_used[cand] + length <= s]
        if cand.size < n_subjects:
            continue
        pick = np.sort(rng.choice(cand, n_subjects, replace=False))
        last_used[pick] = s
        out.append((int(s), pick))
    return out


def export_oostraj_pkl(dataset: str | Path, out: str | Path, length: int = 200, stride: int = 50,
                       n_subjects: int = 3, seed: int = 0, types: tuple[str, ...] = ("pedestrian",),
                       min_visible: float = 1.0, test_fraction: float = 0.8) -> ExportSummary:
    """Write ``dataset`` in the ``vifi_data.pkl`` layout, as Vi-Fi holds its windows.

    A window (``length`` frames every ``stride``) holds ``n_subjects`` agents (a seeded choice) of
    ``types`` that are **seen** by the camera: visible (not occluded, centre in the image) on at
    least ``min_visible`` of its frames (1: all), with a sensor track throughout. The released
    code masks one of them as the out-of-sight target. Boxes are clipped to the image, as VoTT
    boxes are, and ``-1`` where a subject is not seen. The **test** windows come first, cut
    leak-free (a subject is never in two test windows that share a frame), then a seeded subset of
    the **train** windows so that the released split (evaluate on the first ``test_fraction`` of
    the windows, train on the rest) evaluates on exactly this dataset's test windows (if train is
    short, test windows are dropped, seeded). GPS is written in degrees about
    :data:`EXPORT_ORIGIN` (float64), boxes as float32 ``[left, top, height, width]``, IMU as zeros
    (synthetic phones have none), timestamps as seconds. Written atomically, torch tensors, as the
    released loader expects.
    """
    import pymap3d
    import torch

    from oostraj_bench.infra.atomic import write_bytes_atomic
    from oostraj_bench.infra.config import require
    from oostraj_bench.data.storage import read_dataset
    from oostraj_bench.data.dense import dense_scenes

    require(length >= 2, "--length", "at least 2 frames", length)
    require(stride >= 1, "--stride", "at least 1 frame", stride)
    require(n_subjects >= 1, "--subjects", "at least 1", n_subjects)
    require(0 < min_visible <= 1, "--min-visible", "a fraction in (0, 1]", min_visible)
    require(0 < test_fraction < 1, "test_fraction", "a fraction in (0, 1)", test_fraction)
    ds = read_dataset(dataset)
    known = set(ds.agents.column("type").to_pylist())
    bad = sorted(set(types) - {"pedestrian", "vehicle", "cyclist"})
    require(not bad and bool(types), "--types", "pedestrian, vehicle and/or cyclist", ",".join(types))
    W, H = ds.meta.image_size
    per_split: dict[str, list[dict[str, Any]]] = {}
    for split in ("test", "train"):
        rows = []
        for k, sid, sc in dense_scenes(ds, ds.meta.splits[split], length):
            rng = np.random.default_rng([seed, 0 if split == "test" else 1, k])
            for s, pick in _export_windows(sc, length, stride, n_subjects, types, min_visible, split == "test", W, H, rng):
                rows.append({"scene": sid, "sc": sc, "s": s, "pick": pick})
        per_split[split] = rows
    n_te, n_tr = balance_for_released_split(len(per_split["test"]), len(per_split["train"]), test_fraction)
    if n_te == 0:
        raise DataError(f"{dataset}: no window of {length} frames with {n_subjects} {'/'.join(types)} agents seen "
                        f"throughout (test: {len(per_split['test'])}, train: {len(per_split['train'])} windows; "
                        f"found types: {', '.join(sorted(known))})")
    chosen = []
    for split, n in (("test", n_te), ("train", n_tr)):
        rows = per_split[split]
        if n < len(rows):
            keep = np.sort(np.random.default_rng([seed, 2, 0 if split == "test" else 1]).choice(len(rows), n, replace=False))
            rows = [rows[i] for i in keep]
        chosen.extend(rows)
    res: dict[str, list] = {k: [] for k in VIFI_KEYS}
    for r in chosen:
        sc, s, pick = r["sc"], r["s"], r["pick"]
        sl = slice(s, s + length)
        seen = (sc.visible[pick, sl] & sc.exists[pick, sl]).T
        box = _clip_boxes(sc.box[pick, sl].astype(np.float64), W, H).transpose(1, 0, 2)
        box = np.where((seen & np.isfinite(box).all(-1))[..., None], box[..., [0, 1, 3, 2]], -1.0)
        deg = []
        for arr in (sc.nearest, sc.sensor):
            xy = arr[pick, sl].transpose(1, 0, 2).astype(np.float64)
            lat, lon, _ = pymap3d.enu2geodetic(xy[..., 0], xy[..., 1], np.zeros(xy.shape[:2]), *EXPORT_ORIGIN)
            deg.append(np.stack([np.asarray(lat), np.asarray(lon)], axis=-1))
        res["video"].append(r["scene"])
        res["timestamp"].append(torch.tensor(sc.t[sl], dtype=torch.float64))
        res["bbx"].append(torch.tensor(box, dtype=torch.float32))
        res["imu"].append(torch.zeros(length, n_subjects, 19))
        res["nearst_gps"].append(torch.tensor(deg[0], dtype=torch.float64))
        res["interl_gps"].append(torch.tensor(deg[1], dtype=torch.float64))
    buf = io.BytesIO()
    pickle.dump(res, buf, protocol=4)
    write_bytes_atomic(out, buf.getvalue())
    return ExportSummary(n_te, n_tr, len(per_split["test"]), len(per_split["train"]), length, n_subjects)
