"""Dataset statistics: what ``oostraj info DATASET`` prints.

Scenes and agents by split and type, windows per split, sensor error, out-of-sight reasons, the
speed distribution, how far val/test cameras stand from the training cameras (static cameras)
and whether the test split was drawn with a held-out seed: the figures to check before training
on a dataset.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyarrow.compute as pc

from oostraj_bench.infra.provenance import describe
from oostraj_bench.geometry.camera_separation import closest, pose_of
from oostraj_bench.data.schema import CAMERA_ROTATION
from oostraj_bench.data.storage import Dataset
from oostraj_bench.data.windows import window_census


def _col(table, name: str) -> np.ndarray:
    return table.column(name).to_numpy(zero_copy_only=False)


def agent_speeds(ds: Dataset) -> dict[str, np.ndarray]:
    """Per-agent mean speed (m/s) by agent type, from consecutive frames of the world tracks."""
    tr = ds.tracks
    scene, agent = _col(tr, "scene_id").astype(str), _col(tr, "agent_id").astype(str)
    key = np.char.add(np.char.add(scene, "/"), agent)
    x, y, t = _col(tr, "world_x"), _col(tr, "world_y"), _col(tr, "t")
    same = key[1:] == key[:-1]
    with np.errstate(invalid="ignore", divide="ignore"):
        step = np.hypot(np.diff(x), np.diff(y)) / np.diff(t)
    ok = same & np.isfinite(step)
    ids, inv = np.unique(key[1:][ok], return_inverse=True)
    mean = np.bincount(inv, weights=step[ok]) / np.bincount(inv)
    types = dict(zip(np.char.add(np.char.add(_col(ds.agents, "scene_id").astype(str), "/"),
                                 _col(ds.agents, "agent_id").astype(str)), _col(ds.agents, "type").astype(str)))
    kinds = np.array([types.get(i, "?") for i in ids])
    return {k: mean[kinds == k] for k in sorted(set(kinds.tolist()))}


def camera_separation(ds: Dataset) -> dict[str, Any] | None:
    """The closest val/test camera to a training camera of a static-camera dataset, or None.

    ``distance_m`` (m) and ``yaw_deg`` (deg) are that pair's gaps, ``scene`` and
    ``training_scene`` its scenes. Where the generator transformed every scene's world frame, the
    stored cameras cannot be compared, and the figure is the generator's (``extra``, in the
    street grid's frame under its quarter turns); else it is computed from the stored cameras
    (the closest pair ranks by ``max(distance / 10 m, yaw gap / 20 deg)``).
    """
    if ds.meta.camera_mode != "static":
        return None
    stored = (ds.meta.extra or {}).get("camera_separation")
    if stored is not None:
        return dict(stored)
    if ds.cameras is None:
        return None
    cams = ds.cameras
    sid = _col(cams, "scene_id").astype(str)
    R = np.stack([_col(cams, n) for n in CAMERA_ROTATION], axis=-1).reshape(-1, 3, 3)
    t = np.stack([_col(cams, f"t{k}") for k in (1, 2, 3)], axis=-1)
    pose = {s: pose_of(R[i], t[i]) for i, s in enumerate(sid)}
    train = [s for s in ds.meta.splits["train"] if s in pose]
    other = [s for s in ds.meta.splits["val"] + ds.meta.splits["test"] if s in pose]
    sep = closest(np.array([pose[s] for s in other]), np.array([pose[s] for s in train]))
    if sep is None:
        return None
    return {"distance_m": round(sep.distance_m, 3), "yaw_deg": round(sep.yaw_deg, 3), "scene": other[sep.index],
            "training_scene": train[sep.other], "frame": "stored world frame"}


def map_split(ds: Dataset) -> dict[str, Any] | None:
    """The road networks of each split (``extra.maps`` of a task drawn on several maps): per split
    the number of maps, grids and irregular networks, and their scenes; ``shared``: the maps whose
    scenes are in more than one split (none by construction). None for a dataset on one network."""
    maps = (ds.meta.extra or {}).get("maps")
    if not maps:
        return None
    split_of = {sid: split for split, ids in ds.meta.splits.items() for sid in ids}
    out: dict[str, Any] = {}
    for split in ("train", "val", "test"):
        mine = {k: m for k, m in maps.items() if m["split"] == split}
        out[split] = {"maps": len(mine), "irregular": sum(m["kind"] == "irregular" for m in mine.values()),
                      "scenes": sum(len(m["scenes"]) for m in mine.values())}
    out["shared"] = sorted(k for k, m in maps.items() if len({split_of.get(s) for s in m["scenes"]}) > 1
                           or any(split_of.get(s) != m["split"] for s in m["scenes"]))
    return out


def receivers(ds: Dataset) -> dict[str, int]:
    """How many agents of each type report a sensor track (a receiver), and how many there are."""
    tr = ds.tracks
    has = np.isfinite(_col(tr, "sensor_x"))
    ids = np.char.add(_col(tr, "scene_id").astype(str), np.char.add("/", _col(tr, "agent_id").astype(str)))
    with_sensor = set(ids[has].tolist())
    a_ids = np.char.add(_col(ds.agents, "scene_id").astype(str), np.char.add("/", _col(ds.agents, "agent_id").astype(str)))
    types = _col(ds.agents, "type").astype(str)
    out: dict[str, int] = {}
    for k in sorted(set(types.tolist())):
        sel = a_ids[types == k]
        out[k] = int(sum(i in with_sensor for i in sel.tolist()))
    return out


def dataset_info(ds: Dataset) -> dict[str, Any]:
    """The statistics of ``ds`` as a JSON-ready dict."""
    tr = ds.tracks
    types = _col(ds.agents, "type").astype(str)
    err = np.hypot(_col(tr, "sensor_x") - _col(tr, "world_x"), _col(tr, "sensor_y") - _col(tr, "world_y"))
    known = np.isfinite(err)
    spec, seed = ds.meta.window_spec, ds.meta.task_seed
    windows: dict[str, Any] = {}
    for split in ("train", "val", "test"):
        scenes = ds.meta.splits[split]
        windows[split] = {"scenes": len(scenes), **window_census(ds, split, spec, seed)}
    speeds = agent_speeds(ds)
    return {
        "name": ds.meta.name,
        "source": f"{ds.meta.source} {ds.meta.source_version}",
        "hz": ds.meta.hz,
        "camera_mode": ds.meta.camera_mode,
        "content_hash": ds.meta.content_hash,
        "created_with": ds.meta.created_with,
        "protocol": spec.protocol,
        "rows": tr.num_rows,
        "agents": {str(k): int((types == k).sum()) for k in sorted(set(types.tolist()))},
        "visible_rows": int(pc.sum(tr["visible"]).as_py() or 0),
        "in_image_rows": int(pc.sum(tr["in_image"]).as_py() or 0),
        "sensor": ds.meta.noise.get("sensor", "gps"),
        "sensor_error_rms_m": float(np.sqrt(np.mean(err[known] ** 2))) if known.any() else None,
        "sensor_error_p95_m": float(np.percentile(err[known], 95)) if known.any() else None,
        "windows": windows,
        "camera_separation": None if (ds.meta.extra or {}).get("maps") else camera_separation(ds),
        "maps": map_split(ds),
        "receivers": receivers(ds),
        "held_out_test": bool((ds.meta.extra or {}).get("held_out_test", False)),
        "speed_m_s": {k: {"p10": float(np.percentile(v, 10)), "median": float(np.median(v)),
                          "p90": float(np.percentile(v, 90))} for k, v in speeds.items() if v.size},
    }


def plural(n: int, word: str) -> str:
    """``1 scene``, ``2 scenes``, ``0 scenes``: ``n`` and ``word``, with an ``s`` unless ``n`` is 1."""
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def format_info(info: dict[str, Any]) -> str:
    """``dataset_info`` as aligned text lines."""
    lines = [
        f"dataset      {info['name']}  ({info['source']}, {info['hz']:g} Hz, camera {info['camera_mode']}, "
        f"protocol {info['protocol']})",
        f"content hash {info['content_hash']}",
        *(f"{'made with' if i == 0 else '':<12} {line}" for i, line in enumerate(describe(info["created_with"]))),
        f"rows         {info['rows']} ({info['in_image_rows']} in the image, {info['visible_rows']} visible)",
        "agents       " + ", ".join(plural(n, k) for k, n in info["agents"].items()),
    ]
    if info["sensor_error_rms_m"] is not None:
        lines.append(f"sensor       {info['sensor']}: error RMS {info['sensor_error_rms_m']:.2f} m, "
                     f"95th percentile {info['sensor_error_p95_m']:.2f} m")
    for split, w in info["windows"].items():
        reasons = ", ".join(f"{r} {n}" for r, n in w["reasons"].items()) or "none"
        some = w.get("scenes_with_windows", w["scenes"])
        scenes = plural(w["scenes"], "scene") + (f" ({some} with windows)" if some != w["scenes"] else "")
        lines.append(f"{split:<12} {scenes}, {plural(w['windows'], 'window')} ({reasons})")
    maps = info.get("maps")
    if maps:
        parts = [f"{split} {plural(m['maps'], 'map')} ({m['irregular']} irregular, {plural(m['scenes'], 'scene')})"
                 for split, m in maps.items() if split != "shared"]
        shared = ", ".join(maps["shared"]) or "no map shared between splits"
        lines.append(f"maps         {'; '.join(parts)}; {shared}")
    rec = info.get("receivers")
    if rec and any(rec[k] < info["agents"].get(k, 0) for k in rec):
        lines.append("receivers    " + ", ".join(f"{rec[k]} of {plural(n, k)}" for k, n in info["agents"].items()
                                               if k in rec) + " carry one (the others have no sensor track)")
    if info.get("held_out_test"):
        lines.append("held-out     the test scenes were drawn with a held-out test seed (the maintainer's; not stored here)")
    sep = info.get("camera_separation")
    if sep is not None:
        rule = f"; rule: >= {sep['rule_m']:g} m or {sep['rule_deg']:g} deg" if sep.get("rule_m") else ""
        lines.append(f"cameras      closest val/test camera to a training camera: {sep['distance_m']:.1f} m, "
                     f"{sep['yaw_deg']:.1f} deg ({sep['scene']} vs {sep['training_scene']}; {sep['frame']}{rule})")
    for k, s in info["speed_m_s"].items():
        lines.append(f"speed        {k}: median {s['median']:.2f} m/s (p10 {s['p10']:.2f}, p90 {s['p90']:.2f})")
    return "\n".join(lines)
