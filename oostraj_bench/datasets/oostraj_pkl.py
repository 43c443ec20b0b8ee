"""The paper's preprocessed pickles, in and out.

``vifi_data.pkl`` (as the OOSTraj authors distribute it) is a dict of parallel lists, one entry
per window of 200 frames (stride 50): ``video`` (sequence name), ``timestamp`` (200,), ``bbx``
(200, S, 4) boxes ``[left, top, height, width]`` with -1 where a subject is missing, ``imu``
(200, S, 19), ``nearst_gps`` and ``interl_gps`` (200, S, 2) latitude/longitude in degrees,
nearest-sample and linearly resampled. Entries are torch tensors or numpy arrays.
``jrdb.pkl`` is a pair ``(boxes, positions)`` of such window lists: (200, S, 4) boxes
``[x, y, w, h]`` and (200, S, >= 2) 3D-box centres in metres (this layout is inferred from the
released loader; no file was available to check it against).

Both are read with :func:`oostraj_bench.safe_pickle.load_restricted`: arrays and tensors only.
Each window becomes a scene ``w00000``, ...; with the ``paper`` protocol the first 80% of
windows are ``test`` and the rest ``train`` (the released split, whose windows overlap across it);
with ``clean``, whole videos go to one split.

:func:`export_oostraj_pkl` writes any dataset of this schema in the ``vifi_data.pkl`` layout,
so the released code can be trained on synthetic data.
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path
from typing import Any

import numpy as np

from oostraj_bench.datasets.assemble import AgentTrack, SceneData
from oostraj_bench.errors import DataError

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


def import_oostraj_pkl(path: str | Path, out: str | Path, config: dict[str, Any], kind: str = "vifi",
                       overwrite: bool = False, progress: bool = True) -> str:
    """Import the paper's ``vifi_data.pkl`` (``kind = "vifi"``) or ``jrdb.pkl`` (``"jrdb"``)."""
    import pymap3d

    from oostraj_bench.datasets.assemble import build_dataset
    from oostraj_bench.datasets.import_config import parse_import_config
    from oostraj_bench.datasets.splits import clean_split
    from oostraj_bench.safe_pickle import load_restricted
    from oostraj_bench.storage import write_dataset

    if kind not in ("vifi", "jrdb"):
        raise DataError(f"--kind {kind!r}: expected 'vifi' or 'jrdb'")
    cfg = parse_import_config(config, kind)
    p = Path(path)
    raw = load_restricted(p)
    wins = _windows_vifi(raw, p) if kind == "vifi" else _windows_jrdb(raw, p)
    if not wins:
        raise DataError(f"{p}: no windows")
    origins: dict[str, tuple[float, float]] = {}
    if kind == "vifi":
        for v in sorted({w["video"] for w in wins}):
            ll = np.concatenate([w["gps"].reshape(-1, 2) for w in wins if w["video"] == v])
            ll = ll[(ll != -1).all(axis=1) & np.isfinite(ll).all(axis=1)]
            origins[v] = tuple(ll.mean(axis=0)) if len(ll) else (0.0, 0.0)
    scenes, same_stream = [], 0
    for i, w in enumerate(wins):
        L, S = w["box"].shape[:2]
        agents = []
        tracks = []
        for key in ("gps", "near"):
            xy = w[key]
            if w["degrees"]:
                lat0, lon0 = origins[w["video"]]
                e, n, _ = pymap3d.geodetic2enu(xy[..., 0], xy[..., 1], np.zeros(xy.shape[:2]), lat0, lon0, 0.0)
                xy = np.stack([np.asarray(e), np.asarray(n)], axis=-1)
            tracks.append(xy)
        if S > 1 and all(np.array_equal(w["gps"][:, 0], w["gps"][:, j]) for j in range(1, S)):
            same_stream += 1
        for j in range(S):
            box = w["box"][:, j]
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
    size = (1280, 720) if kind == "vifi" else (3760, 480)
    extra = {"pickle": p.name, "windows": len(wins)}
    if same_stream:
        extra["warning"] = (f"{same_stream} of {len(wins)} windows give every subject the same sensor stream "
                            "(the released preprocessing's stacking defect); their context pairs carry no information")
    ds = build_dataset(scenes, name=cfg.task.name, source="oostraj-pkl", source_version=kind, hz=cfg.source.hz,
                       splits=splits, config=config, noise=cfg.noise, image_size=size, extra=extra)
    return write_dataset(out, ds, overwrite=overwrite)


def export_oostraj_pkl(dataset: str | Path, out: str | Path, length: int = 200, stride: int = 50,
                       n_subjects: int = 3, seed: int = 0) -> int:
    """Write ``dataset`` in the ``vifi_data.pkl`` layout; return the number of windows.

    Windows of ``length`` frames every ``stride`` in each scene (splits in train, val, test
    order); each takes ``n_subjects`` agents (a seeded choice) among those with a sensor track and
    a box on every frame. GPS is written in degrees about :data:`EXPORT_ORIGIN`, boxes as
    ``[left, top, height, width]``, IMU as zeros (synthetic phones have none), timestamps as
    seconds. The file is written atomically with torch tensors, as the released loader expects.
    """
    import pymap3d
    import torch

    from oostraj_bench.atomic import write_bytes_atomic
    from oostraj_bench.storage import read_dataset
    from oostraj_bench.windows import _window_all, dense_scenes

    ds = read_dataset(dataset)
    res: dict[str, list] = {k: [] for k in VIFI_KEYS}
    for split in ("train", "val", "test"):
        for k, sid, sc in dense_scenes(ds, ds.meta.splits[split], length):
            F = sc.exists.shape[1]
            starts = np.arange(0, F - length + 1, stride)
            ok = _window_all(sc.exists & np.isfinite(sc.box).all(-1) & np.isfinite(sc.sensor).all(-1), starts, length)
            t_all = sc.t
            for si, s in enumerate(starts):
                cand = np.flatnonzero(ok[:, si])
                if cand.size < n_subjects:
                    continue
                pick = np.sort(np.random.default_rng([seed, k, int(s)]).choice(cand, n_subjects, replace=False))
                sl = slice(s, s + length)
                box = sc.box[pick, sl].transpose(1, 0, 2)[..., [0, 1, 3, 2]]
                deg = []
                for arr in (sc.nearest, sc.sensor):
                    xy = arr[pick, sl].transpose(1, 0, 2).astype(np.float64)
                    lat, lon, _ = pymap3d.enu2geodetic(xy[..., 0], xy[..., 1], np.zeros(xy.shape[:2]), *EXPORT_ORIGIN)
                    deg.append(np.stack([np.asarray(lat), np.asarray(lon)], axis=-1))
                res["video"].append(sid)
                res["timestamp"].append(torch.tensor(t_all[sl], dtype=torch.float64))
                res["bbx"].append(torch.tensor(box, dtype=torch.float32))
                res["imu"].append(torch.zeros(length, n_subjects, 19))
                res["nearst_gps"].append(torch.tensor(deg[0], dtype=torch.float64))
                res["interl_gps"].append(torch.tensor(deg[1], dtype=torch.float64))
    if not res["bbx"]:
        raise DataError(f"{dataset}: no window of {length} frames with {n_subjects} agents tracked throughout")
    buf = io.BytesIO()
    pickle.dump(res, buf, protocol=4)
    write_bytes_atomic(out, buf.getvalue())
    return len(res["bbx"])

