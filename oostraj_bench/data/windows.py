"""Windows: (scene, start frame, target agent) cut from a dataset, as model ``Inputs`` and ``Truth``
(:mod:`~oostraj_bench.data.samples`), from dense scenes (:mod:`~oostraj_bench.data.dense`) and
the eligibility rules (:mod:`~oostraj_bench.data.eligibility`).

A window observes frames ``[s, s + t_obs)`` and predicts ``[s + t_obs, s + t_obs + t_pred)``.
An eligible target exists for the whole window, stays in front of the camera with its box centre
inside the extended image plane (x in [-width, 2 width], y in [-height, 2 height] px) (and, where ``max_box_scale`` > 0,
its box no larger than that many images; where ``max_target_range_m`` > 0, within that range of
the camera at the last observed frame) and, under the ``out-of-sight``
protocol, is not visible in any observation frame; under the ``masked`` protocol (the paper's,
on Vi-Fi and JRDB) it is visible throughout the observation and masked: the model sees only its
sensor track, as for any out-of-sight target. Context agents are visible (both modalities)
throughout the observation. Target and context choices are seeded and deterministic.

``Inputs`` carries nothing of the target's truth: no boxes, no world track, no camera, and no
readable ids: each window has an opaque ``window_id`` (a keyed hash of scene, start and target).
The harness keeps ``Truth`` separately, with the ids (``scene_id``, ``start``, ``target_id``) and
the context agents' ids.

Leak-free cutting (``WindowSpec.leak_free``, val and test only; train windows may overlap):
windows of one target never overlap in time, and an agent that is the target of a window is never
a context agent of a window whose frames overlap that window's frames (it is dropped from that
context; a candidate window whose acceptance would leave itself or a kept window with fewer than
``min_context`` context agents is not kept). Conflicting candidates are resolved by a greedy pass
over a seeded order. :func:`oostraj_bench.data.leakage.leak_violations` checks both properties on a cut.

Calibration history (``WindowSpec.calib_history_s`` > 0, every split): each window carries up to
``calib_max_agents`` other agents seen by the camera in the ``history`` frames before its start, sampled
every ``calib_stride`` frames (``Tc = history // calib_stride`` samples, the last ``calib_stride``
frames before the start), never the target, never a target of a val/test window overlapping
``[s - history, s + L)``, never a frame at or after ``s``.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from typing import Any

import numpy as np

from oostraj_bench.data.dense import DenseScene, dense_scenes, has_ego_inputs
from oostraj_bench.data.eligibility import eligibility, reasons_of
from oostraj_bench.data.samples import Inputs, Truth, WindowSet, WindowSpec, opaque_window_ids
from oostraj_bench.data.storage import Dataset
from oostraj_bench.infra.errors import DataError

#: The splits that leak-free cutting and the calibration exclusions apply to.
HELD_OUT = ("val", "test")


@dataclass
class _Cut:
    """The windows chosen in one scene (B of them), before their arrays are gathered."""

    s: np.ndarray        # (B,) int64 first observed frame, scene-local
    target: np.ndarray   # (B,) int64 agent index
    ctx: np.ndarray      # (B, N) int64 context agent indices, -1 where the slot is empty


@dataclass(frozen=True)
class _Cutting:
    """What every scene of a split is cut with: the split, the window spec, the task seed, the
    calibration history (frames before a window's start), the image size (px) and the
    visibility rule's largest occlusion of a visible box."""

    split: str
    spec: WindowSpec
    seed: int
    history: int
    width: int
    height: int
    max_occlusion: float

    @classmethod
    def of(cls, ds: Dataset, split: str, spec: WindowSpec, seed: int) -> "_Cutting":
        if split not in ds.meta.splits:
            raise DataError(f"dataset.json: splits: no split {split!r}")
        width, height = ds.meta.image_size
        return cls(split, spec, seed, _check_history(ds, spec), width, height, ds.meta.visibility.max_occlusion)


def _start_targets(eligible: np.ndarray, si: int, spec: WindowSpec, rng: np.random.Generator) -> np.ndarray:
    """The targets considered at start ``si``: every eligible agent, or a seeded choice of
    ``max_targets_per_start`` of them (drawn from ``rng``, the start's generator)."""
    targets = np.flatnonzero(eligible[:, si])
    if spec.max_targets_per_start and targets.size > spec.max_targets_per_start:
        targets = np.sort(rng.choice(targets, spec.max_targets_per_start, replace=False))
    return targets


def _pack(rows: list[tuple[int, int, np.ndarray]], N: int) -> _Cut:
    ctx = np.full((len(rows), N), -1, np.int64)
    for i, (_, _, c) in enumerate(rows):
        ctx[i, : c.size] = c
    return _Cut(np.array([r[0] for r in rows], np.int64), np.array([r[1] for r in rows], np.int64), ctx)


def _cut_overlapping(starts: np.ndarray, eligible: np.ndarray, ctx_ok: np.ndarray, spec: WindowSpec,
                     k: int, seed: int) -> _Cut:
    """Every eligible (start, target) with enough context, windows free to overlap (the v1 cut,
    unchanged: the same generator draws in the same order)."""
    N = spec.max_context
    rows: list[tuple[int, int, np.ndarray]] = []
    for si, s in enumerate(starts):
        if not eligible[:, si].any():
            continue
        rng = np.random.default_rng([seed, k, int(s)])
        targets = _start_targets(eligible, si, spec, rng)
        cands = np.flatnonzero(ctx_ok[:, si])
        for a in targets:
            c = cands[cands != a]
            if c.size < spec.min_context:
                continue
            if c.size > N:
                c = np.sort(rng.choice(c, N, replace=False))
            rows.append((int(s), int(a), c))
    return _pack(rows, N)


def _leak_free_keep(si: np.ndarray, a: np.ndarray, ctx_ok: np.ndarray, reach: int, min_context: int,
                    rng: np.random.Generator) -> tuple[np.ndarray, dict[int, set[int]]]:
    """Choose leak-free windows among candidates ``(si[c], a[c])`` of one scene.

    Two windows overlap in time when their start indices differ by at most ``reach``. A
    candidate is kept, in a seeded greedy order, when (1) no kept window of its target overlaps
    it, (2) its context, without the targets of the kept windows overlapping it, keeps at least
    ``min_context`` agents, and (3) removing its target from the contexts of the kept windows
    overlapping it leaves each of them at least ``min_context``. The order (seeded otherwise)
    puts first, for each target, the starts of one phase (every ``reach + 1``-th start index,
    which never overlap each other: the phase that holds most of the target's candidates, ties
    seeded), so that a target's windows tile its time instead of blocking each other at random.

    Args:
        si: (C,) start indices of the candidates; a: (C,) their targets (agent indices).
        ctx_ok: (A, S) may agent be context at start index.

    Returns:
        ``(keep, forbidden)``: (C,) bool, and for each kept candidate the agents removed from
        its context (targets of overlapping kept windows).
    """
    C = len(si)
    keep = np.zeros(C, bool)
    forbidden: dict[int, set[int]] = {}
    if C == 0:
        return keep, forbidden
    period = reach + 1
    # each target's phase: the residue of most of its candidate starts (ties seeded)
    per_phase = np.zeros((ctx_ok.shape[0], period))
    np.add.at(per_phase, (a, si % period), 1.0)
    phase = np.argmax(per_phase + 0.5 * rng.random(per_phase.shape), axis=1)
    order = np.lexsort((rng.random(C), (si - phase[a]) % period != 0))
    n_ctx = ctx_ok.sum(axis=0)
    room: dict[int, int] = {}                                   # kept candidate -> context agents left
    kept_at: dict[int, list[int]] = defaultdict(list)           # start index -> kept candidates
    kept_of: dict[int, list[int]] = defaultdict(list)           # agent -> start indices of its kept windows
    for c in order.tolist():
        s, t = int(si[c]), int(a[c])
        if any(abs(x - s) <= reach for x in kept_of[t]):
            continue
        over = [w for x in range(s - reach, s + reach + 1) for w in kept_at.get(x, ())]
        mine = {int(a[w]) for w in over if ctx_ok[a[w], s]}
        left = int(n_ctx[s]) - int(ctx_ok[t, s]) - len(mine)
        if left < min_context:
            continue
        hit = [w for w in over if ctx_ok[t, si[w]] and t not in forbidden[w]]
        if any(room[w] - 1 < min_context for w in hit):
            continue
        for w in hit:
            forbidden[w].add(t)
            room[w] -= 1
        forbidden[c], room[c] = mine, left
        keep[c] = True
        kept_at[s].append(c)
        kept_of[t].append(s)
    return keep, forbidden


def _cut_leak_free(starts: np.ndarray, eligible: np.ndarray, ctx_ok: np.ndarray, spec: WindowSpec,
                   k: int, seed: int) -> _Cut:
    """The leak-free cut of one scene (see :func:`_leak_free_keep`); the kept windows' contexts are
    seeded choices among their allowed agents."""
    N, L = spec.max_context, spec.t_obs + spec.t_pred
    cand_si, cand_a = [], []
    for si, s in enumerate(starts):
        if not eligible[:, si].any():
            continue
        targets = _start_targets(eligible, si, spec, np.random.default_rng([seed, k, int(s)]))
        n_c = int(ctx_ok[:, si].sum()) - ctx_ok[targets, si].astype(int)
        targets = targets[n_c >= spec.min_context]
        cand_si.extend([si] * targets.size)
        cand_a.extend(targets.tolist())
    si_arr, a_arr = np.array(cand_si, np.int64), np.array(cand_a, np.int64)
    # starts are every ``stride`` frames (from a full history on): overlap within (L - 1) // stride
    keep, forbidden = _leak_free_keep(si_arr, a_arr, ctx_ok, (L - 1) // spec.stride, spec.min_context,
                                      np.random.default_rng([seed, k, 0x1EAF]))
    rows: list[tuple[int, int, np.ndarray]] = []
    rng_at: dict[int, np.random.Generator] = {}
    for c in np.flatnonzero(keep):       # candidates are in (start, target) order
        si, t = int(si_arr[c]), int(a_arr[c])
        allowed = ctx_ok[:, si].copy()
        allowed[t] = False
        allowed[list(forbidden[int(c)])] = False
        cidx = np.flatnonzero(allowed)
        if cidx.size > N:
            if si not in rng_at:
                rng_at[si] = np.random.default_rng([seed, k, int(starts[si]), 1])
            cidx = np.sort(rng_at[si].choice(cidx, N, replace=False))
        rows.append((int(starts[si]), t, cidx))
    return _pack(rows, N)


def _starts(n_frames: int, spec: WindowSpec, history: int) -> np.ndarray:
    """(S,) the scene-local start frames: every ``stride`` from 0 for a whole window, from
    ``history`` on (a full calibration history) where there is one."""
    starts = np.arange(0, n_frames - (spec.t_obs + spec.t_pred) + 1, spec.stride)
    return starts[starts >= history]


def _history_samples(s: int, history: int, stride: int) -> np.ndarray:
    """(Tc,) scene-local frames of the calibration samples of a window starting at ``s``: every
    ``stride`` frames, the last one ``stride`` frames before ``s``, all in ``[s - history, s)``."""
    tc = history // stride
    return s - stride * np.arange(tc, 0, -1)


def _calibration(sc: DenseScene, cut: _Cut, spec: WindowSpec, history: int, excluded_cut: _Cut | None,
                 k: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The calibration history of the windows of ``cut``.

    For a window starting at ``s``: up to ``calib_max_agents`` agents, never its target, never a
    target of a window of ``excluded_cut`` (the split's val/test windows, or None) whose frames
    overlap ``[s - history, s + L)``, with at least one sample in ``[s - history, s)`` on which
    they are visible with both modalities; those with most such samples first, ties in a seeded
    order.

    Returns:
        ``(sensor (B, M, Tc, 2), box (B, M, Tc, 4), mask (B, M, Tc), agent (B, M))``: float32,
        float32, bool, int64 (-1 where the slot is empty); zeros where masked.
    """
    M, cs, L = spec.calib_max_agents, spec.calib_stride, spec.t_obs + spec.t_pred
    tc = history // cs
    B = len(cut.s)
    sensor = np.zeros((B, M, tc, 2), np.float32)
    box = np.zeros((B, M, tc, 4), np.float32)
    mask = np.zeros((B, M, tc), bool)
    agent = np.full((B, M), -1, np.int64)
    seen = sc.exists & sc.visible & np.isfinite(sc.sensor).all(-1) & np.isfinite(sc.box).all(-1)
    for s in np.unique(cut.s).tolist():
        fr = _history_samples(s, history, cs)
        ok = seen[:, fr]                                             # (A, Tc)
        count = ok.sum(axis=1)
        usable = count > 0
        if excluded_cut is not None:
            near = (excluded_cut.s > s - history - L) & (excluded_cut.s < s + L)
            usable[excluded_cut.target[near]] = False
        u = np.random.default_rng([seed, k, s, 2]).random(len(count))
        ranked = np.lexsort((u, -count))
        ranked = ranked[usable[ranked]]
        for w in np.flatnonzero(cut.s == s):
            pick = ranked[ranked != cut.target[w]][:M]
            m = ok[pick]                                              # (m, Tc)
            agent[w, : pick.size] = pick
            mask[w, : pick.size] = m
            sensor[w, : pick.size] = np.where(m[..., None], sc.sensor[pick[:, None], fr[None, :]], 0.0)
            box[w, : pick.size] = np.where(m[..., None], sc.box[pick[:, None], fr[None, :]], 0.0)
    return sensor, box, mask, agent


def _cut_scene(sc: DenseScene, k: int, how: _Cutting) -> _Cut:
    """The windows of the ``k``-th scene of the split: eligibility, then the leak-free cut (val
    and test, where the spec asks for it) or the overlapping one."""
    spec = how.spec
    starts = _starts(sc.n_frames, spec, how.history)
    centres = sc.camera_centre if spec.max_target_range_m > 0 else None
    eligible, ctx_ok = eligibility(sc, spec, how.width, how.height, starts, centres)
    if spec.leak_free and how.split in HELD_OUT:
        return _cut_leak_free(starts, eligible, ctx_ok, spec, k, how.seed)
    return _cut_overlapping(starts, eligible, ctx_ok, spec, k, how.seed)


def _check_history(ds: Dataset, spec: WindowSpec) -> int:
    history = spec.history_frames(ds.meta.hz)
    if spec.calib_history_s > 0 and history < spec.calib_stride:
        raise DataError(f"windows.calib_history_s: {spec.calib_history_s:g} s is {history} frames at "
                        f"{ds.meta.hz:g} Hz, fewer than calib_stride ({spec.calib_stride}): no calibration sample")
    return history


def _gather(sc: DenseScene, cut: _Cut, k: int, how: _Cutting) -> dict:
    """The arrays of the windows of ``cut`` in the ``k``-th scene: a dict keyed by the
    :class:`Inputs` and :class:`Truth` field names, each array with the B windows first,
    vectorised over the windows."""
    spec, t_obs = how.spec, how.spec.t_obs
    length = t_obs + spec.t_pred
    starts, targets = cut.s, cut.target
    obs = starts[:, None] + np.arange(t_obs)[None, :]                  # (B, T) scene-local frames
    fut = starts[:, None] + np.arange(t_obs, length)[None, :]          # (B, T_pred)
    filled = cut.ctx >= 0                                              # (B, N)
    ctx = np.where(filled, cut.ctx, 0)
    ctx_obs = obs[:, None, :]
    target_sensor = sc.sensor[targets[:, None], obs]
    target_world = sc.world[targets[:, None], obs]
    err = target_sensor - target_world
    P = sc.camera_P
    out = {
        "target_sensor": target_sensor, "target_sensor_nearest": sc.nearest[targets[:, None], obs],
        "target_type": sc.agent_types[targets],
        "context_sensor": np.where(filled[..., None, None], sc.sensor[ctx[..., None], ctx_obs], np.float32(0)),
        "context_box": np.where(filled[..., None, None], sc.box[ctx[..., None], ctx_obs], np.float32(0)),
        "context_mask": filled, "context_type": np.where(filled, sc.agent_types[ctx], ""),
        "context_id": np.where(filled, sc.agent_ids[ctx], ""),
        "scene_id": np.full(len(starts), sc.scene_id, dtype=object), "start": starts + sc.frame0,
        "target_id": sc.agent_ids[targets],
        "box_obs": sc.box[targets[:, None], obs], "box_future": sc.box[targets[:, None], fut],
        "world_obs": target_world, "world_future": sc.world[targets[:, None], fut],
        "camera_P": None if P is None else P[starts[:, None] + np.arange(length)[None, :]],
        "reason": (np.full(len(starts), "masked", dtype=object) if spec.protocol == "masked"
                   else reasons_of(sc, targets, starts, t_obs, how.max_occlusion)),
        "noise_rms": np.array([float(np.sqrt(np.mean(np.sum(e * e, axis=-1)))) for e in err], dtype=np.float64),
    }
    ego = sc.ego
    if ego is not None:
        if ego.plan.shape[1] < spec.t_pred:
            raise DataError(f"cameras.parquet: scene {sc.scene_id!r}: column 'ego_plan': plans of {ego.plan.shape[1]} "
                            f"frames, fewer than windows.t_pred = {spec.t_pred}")
        out.update({"ego_sensor": ego.sensor[obs], "ego_odometry": ego.odometry[obs],
                    "ego_plan": ego.plan[starts + t_obs - 1, :spec.t_pred]})
    if spec.intrinsics:
        if sc.camera_K is None:
            raise DataError(f"windows.intrinsics: scene {sc.scene_id!r} has no known camera to give the intrinsics "
                            "of (set it to false for this dataset)")
        out["camera_K"] = sc.camera_K[starts + t_obs - 1]
    if how.history:
        excluded = cut if how.split in HELD_OUT else None
        calib_sensor, calib_box, calib_mask, calib_agent = _calibration(sc, cut, spec, how.history, excluded, k,
                                                                        how.seed)
        out.update({"calib_sensor": calib_sensor, "calib_box": calib_box, "calib_mask": calib_mask,
                    "calib_id": np.where(calib_agent >= 0, sc.agent_ids[np.where(calib_agent >= 0, calib_agent, 0)],
                                         "")})
    return out


def build_windows(ds: Dataset, split: str, spec: WindowSpec, seed: int) -> WindowSet:
    """Cut the windows of ``split`` (train/val/test) from ``ds``.

    Deterministic in ``seed``: the same dataset, spec and seed give the same windows in the
    same order (scenes in split order, then start frame, then target id). Val and test are cut
    leak-free where ``spec.leak_free``; every split carries a calibration history where
    ``spec.calib_history_s`` > 0 (and then no window starts before a full history).
    """
    how = _Cutting.of(ds, split, spec, seed)
    parts: list[dict] = []
    for k, _, sc in dense_scenes(ds, ds.meta.splits[split], spec.t_obs + spec.t_pred + how.history):
        cut = _cut_scene(sc, k, how)
        if len(cut.s):
            parts.append(_gather(sc, cut, k, how))
    return _assemble(parts, spec, (how.width, how.height), ds.meta.hz, ds.meta.content_hash, how.history,
                     has_ego_inputs(ds))


def count_windows(ds: Dataset, split: str, spec: WindowSpec, seed: int) -> int:
    """How many windows :func:`build_windows` cuts from ``split``, without gathering their arrays."""
    how = _Cutting.of(ds, split, spec, seed)
    return sum(len(_cut_scene(sc, k, how).s)
               for k, _, sc in dense_scenes(ds, ds.meta.splits[split], spec.t_obs + spec.t_pred + how.history))


def window_census(ds: Dataset, split: str, spec: WindowSpec, seed: int) -> dict[str, Any]:
    """What :func:`build_windows` would cut from ``split``, counted scene by scene without gathering
    any window's arrays (memory: one dense scene): ``{"windows": n, "scenes_with_windows": m,
    "reasons": {reason: count}}``, the reasons as ``Truth.reason`` gives them."""
    how = _Cutting.of(ds, split, spec, seed)
    n = with_windows = 0
    reasons: dict[str, int] = {}
    for k, _, sc in dense_scenes(ds, ds.meta.splits[split], spec.t_obs + spec.t_pred + how.history):
        cut = _cut_scene(sc, k, how)
        if not len(cut.s):
            continue
        n, with_windows = n + len(cut.s), with_windows + 1
        why = (np.full(len(cut.s), "masked", dtype=object) if spec.protocol == "masked"
               else reasons_of(sc, cut.target, cut.s, spec.t_obs, how.max_occlusion))
        for r, c in zip(*np.unique(why.astype(str), return_counts=True)):
            reasons[str(r)] = reasons.get(str(r), 0) + int(c)
    return {"windows": n, "scenes_with_windows": with_windows, "reasons": dict(sorted(reasons.items()))}


def check_task_windows(ds: Dataset, spec: WindowSpec, seed: int) -> int:
    """The number of test windows of ``ds`` under ``spec``; a one-line :class:`DataError` naming
    the task (``ds.meta.name``) where there is none (e.g. a leak-free spec that leaves no window
    with enough context, or windows longer than the test scenes)."""
    n = count_windows(ds, "test", spec, seed)
    if n == 0:
        kind = "leak-free " if spec.leak_free else ""
        history = spec.history_frames(ds.meta.hz)
        after = f" after {history} frames of calibration history" if history else ""
        rng = (f", targets within windows.max_target_range_m = {spec.max_target_range_m:g} m of the camera"
               if spec.max_target_range_m > 0 else "")
        raise DataError(f"task {ds.meta.name!r}: the window spec gives no {kind}test window "
                        f"({len(ds.meta.splits.get('test', []))} test scenes, windows of "
                        f"{spec.t_obs} + {spec.t_pred} frames{after}, min_context {spec.min_context}{rng})")
    return n


def _assemble(parts: list[dict], spec: WindowSpec, image_size: tuple[int, int], hz: float, key: str, history: int,
              ego: bool = False) -> WindowSet:
    """The windows' :class:`WindowSet` from the per-scene ``parts`` (``image_size`` (width,
    height) px; ``key``: the dataset's content hash, which keys the opaque window ids); ``ego``:
    the dataset carries ego inputs (the ``ego_*`` fields are arrays, else None)."""
    T, Tp, N = spec.t_obs, spec.t_pred, spec.max_context
    M, tc = spec.calib_max_agents, (history // spec.calib_stride if history else 0)

    def cat(name, shape, dtype):
        rows = [p[name] for p in parts]
        if not rows:
            return np.zeros((0,) + shape, dtype)
        return np.concatenate(rows).astype(dtype, copy=False)

    Ps = [p["camera_P"] for p in parts]
    camera_P = np.concatenate(Ps).astype(np.float32) if Ps and all(x is not None for x in Ps) else None
    scene_id, start, target_id = cat("scene_id", (), object), cat("start", (), np.int64), cat("target_id", (), object)
    inputs = Inputs(
        target_sensor=cat("target_sensor", (T, 2), np.float32),
        target_sensor_nearest=cat("target_sensor_nearest", (T, 2), np.float32),
        target_type=cat("target_type", (), object),
        context_sensor=cat("context_sensor", (N, T, 2), np.float32),
        context_box=cat("context_box", (N, T, 4), np.float32),
        context_mask=cat("context_mask", (N,), bool),
        context_type=cat("context_type", (N,), object),
        dt=1.0 / hz,
        horizon=Tp,
        image_size=image_size,
        window_id=opaque_window_ids(key, scene_id, start, target_id),
        calib_sensor=cat("calib_sensor", (M, tc, 2), np.float32) if history else None,
        calib_box=cat("calib_box", (M, tc, 4), np.float32) if history else None,
        calib_mask=cat("calib_mask", (M, tc), bool) if history else None,
        ego_sensor=cat("ego_sensor", (T, 2), np.float32) if ego else None,
        ego_odometry=cat("ego_odometry", (T, 2), np.float32) if ego else None,
        ego_plan=cat("ego_plan", (Tp, 3), np.float32) if ego else None,
        camera_K=cat("camera_K", (3, 3), np.float32) if spec.intrinsics else None,
    )
    truth = Truth(
        box_obs=cat("box_obs", (T, 4), np.float32),
        box_future=cat("box_future", (Tp, 4), np.float32),
        world_obs=cat("world_obs", (T, 2), np.float32),
        world_future=cat("world_future", (Tp, 2), np.float32),
        camera_P=camera_P,
        reason=cat("reason", (), object),
        noise_rms=cat("noise_rms", (), np.float64),
        scene_id=scene_id,
        start=start,
        target_id=target_id,
        context_id=cat("context_id", (N,), object),
        calib_id=cat("calib_id", (M,), object) if history else None,
    )
    return WindowSet(inputs, truth)


