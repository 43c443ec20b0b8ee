"""Leak-free val/test windows: no two windows of a target overlap in time, no target is a context
(or calibration) agent of a window overlapping its frames, and a cross-window matcher written as
an adversary would write it recovers nothing. Each check is shown not to be vacuous: the same data
cut with ``leak_free = false`` does leak."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from oostraj_bench.data.storage import read_dataset
from oostraj_bench.data.samples import WindowSet, WindowSpec
from oostraj_bench.data.windows import build_windows
from oostraj_bench.data.leakage import leak_violations

TINY = WindowSpec(t_obs=30, t_pred=20, stride=10, max_context=6, min_context=2)
HAND = WindowSpec(t_obs=10, t_pred=10, stride=10, max_context=4, min_context=2)


def _spec(base: WindowSpec, **kw) -> WindowSpec:
    return dataclasses.replace(base, **kw)


def matched_targets(ws: WindowSet) -> np.ndarray:
    """(B,) bool: the adversary's cross-window matcher. Hash every frame's sensor row of every
    track in the Inputs (targets, context slots, calibration samples), then flag each window whose
    target's rows appear in any *other* window. Uses only what a model is given."""
    x = ws.inputs
    owner: dict[bytes, set[int]] = {}

    def add(rows: np.ndarray, w: int) -> None:
        for r in np.ascontiguousarray(rows, dtype=np.float32).reshape(-1, 2):
            owner.setdefault(r.tobytes(), set()).add(w)

    for w in range(len(x)):
        add(x.target_sensor[w], w)
        add(x.context_sensor[w][x.context_mask[w]], w)
        if x.calib_sensor is not None:
            add(x.calib_sensor[w][x.calib_mask[w]], w)
    hit = np.zeros(len(x), bool)
    for w in range(len(x)):
        rows = np.ascontiguousarray(x.target_sensor[w], dtype=np.float32)
        hit[w] = any(owner[r.tobytes()] - {w} for r in rows)
    return hit


@pytest.mark.parametrize("protocol", ["out-of-sight", "masked"])
def test_leak_free_windows_of_the_tiny_dataset_have_no_violation(tiny_dataset: Path, protocol: str) -> None:
    ds = read_dataset(tiny_dataset)
    for split in ("val", "test"):
        free = build_windows(ds, split, _spec(TINY, protocol=protocol, leak_free=True), seed=7)
        loose = build_windows(ds, split, _spec(TINY, protocol=protocol), seed=7)
        assert len(free) > 0, split
        assert leak_violations(free) == [], split
        assert leak_violations(loose), f"{split}: the same data cut without leak_free leaks (the check is not vacuous)"
        assert (free.inputs.context_mask.sum(axis=1) >= TINY.min_context).all()
        # the leak-free windows are a subset of the candidate windows: same eligibility
        assert set(free.truth.window_key) <= set(loose.truth.window_key)
    # train windows may overlap: leak_free does not touch them
    tr_free = build_windows(ds, "train", _spec(TINY, protocol=protocol, leak_free=True), seed=7)
    tr_loose = build_windows(ds, "train", _spec(TINY, protocol=protocol), seed=7)
    assert list(tr_free.truth.window_key) == list(tr_loose.truth.window_key)
    np.testing.assert_array_equal(tr_free.inputs.context_sensor, tr_loose.inputs.context_sensor)


def test_leak_free_cut_is_seeded_deterministic_and_ordered(tiny_dataset: Path) -> None:
    ds = read_dataset(tiny_dataset)
    spec = _spec(TINY, leak_free=True)
    a, b = build_windows(ds, "test", spec, seed=7), build_windows(ds, "test", spec, seed=7)
    assert list(a.truth.window_key) == list(b.truth.window_key)
    np.testing.assert_array_equal(a.inputs.context_sensor, b.inputs.context_sensor)
    order = list(zip(a.truth.scene_id.tolist(), a.truth.start.tolist(), a.truth.target_id.tolist()))
    assert order == sorted(order, key=lambda r: (ds.meta.splits["test"].index(r[0]), r[1], r[2]))
    picks = {tuple(build_windows(ds, "test", spec, seed=s).truth.window_key) for s in range(4)}
    assert len(picks) > 1, "the choice among conflicting windows depends on the seed"


def _conflict_scene() -> dict:
    """40 frames, windows of 10 + 10 every 10 (starts 0, 10, 20; windows 10 apart overlap)."""
    from hand_data import Agent

    return {
        "ctx:0": Agent((300.0, 400.0), visible=True), "ctx:1": Agent((600.0, 400.0), visible=True),
        # never visible: a candidate target at every start
        "hidden": Agent((640.0, 360.0)),
        # hidden over [0, 10), visible after: a target at start 0 only, context at 10 and 20
        "late": Agent((700.0, 300.0), visible=list(range(10, 40))),
        "late2": Agent((750.0, 300.0), visible=list(range(10, 40))),
        # hidden over [10, 20) only: a target at start 10 only, context at 0 and 20
        "mid": Agent((800.0, 300.0), visible=list(range(0, 10)) + list(range(20, 40))),
    }


def test_crafted_out_of_sight_conflicts(tmp_path: Path) -> None:
    from hand_data import write_hand_dataset

    ds = read_dataset(write_hand_dataset(tmp_path / "d", {"s0000": _conflict_scene()}, {"test": ["s0000"]}, n_frames=40))
    loose = build_windows(ds, "test", HAND, seed=0)
    lk = list(loose.truth.window_key)
    assert set(lk) == {"s0000:0:hidden", "s0000:10:hidden", "s0000:20:hidden", "s0000:0:late", "s0000:0:late2",
                       "s0000:10:mid"}
    assert set(loose.truth.context_id[lk.index("s0000:10:mid")]) == {"ctx:0", "ctx:1", "late", "late2"}
    assert "mid" in set(loose.truth.context_id[lk.index("s0000:0:hidden")])
    found = leak_violations(loose)
    for v in ("windows s0000:0:hidden and s0000:10:hidden: the same target, overlapping in time",
              "windows s0000:10:hidden and s0000:20:hidden: the same target, overlapping in time",
              "window s0000:0:late: its target is a context agent of window s0000:10:hidden",
              "window s0000:10:mid: its target is a context agent of window s0000:0:hidden",
              "window s0000:10:mid: its target is a context agent of window s0000:20:hidden"):
        assert v in found, v
    # late is context at 20, which does not overlap its window at 0 ([0, 20) and [20, 40))
    assert not [v for v in found if v.startswith("window s0000:0:late: ") and v.endswith("s0000:20:hidden")]
    want = {"s0000:0:hidden": {"ctx:0", "ctx:1"}, "s0000:20:hidden": {"ctx:0", "ctx:1", "late", "late2"},
            "s0000:0:late": {"ctx:0", "ctx:1"}, "s0000:0:late2": {"ctx:0", "ctx:1"},
            # late and late2 are targets at 0 and mid at 10: none is context of a window overlapping theirs
            "s0000:10:mid": {"ctx:0", "ctx:1"}}
    for seed in range(6):
        free = build_windows(ds, "test", _spec(HAND, leak_free=True), seed=seed)
        assert leak_violations(free) == []
        # hidden's windows tile its time (0 and 20; 10 would block both); every other window stays,
        # with its context minus the overlapping windows' targets, no more and no less
        got = {k: set(c) - {""} for k, c in zip(free.truth.window_key, free.truth.context_id)}
        assert got == want, seed
        np.testing.assert_array_equal(free.inputs.context_mask.sum(axis=1),
                                      [len(want[k]) for k in free.truth.window_key])


def test_a_conflict_that_would_empty_a_context_keeps_one_window_by_seed(tmp_path: Path) -> None:
    """Two candidates: late (a target at 0) and hidden (a target at 10, whose only context is ctx:0
    and late). Kept together, hidden's window would keep one context agent, fewer than 2: a seeded
    choice keeps one of them, and the other is dropped."""
    from hand_data import W, Agent, write_hand_dataset

    away = np.array([[600.0, 400.0]] * 10 + [[3.0 * W, 400.0]] * 30)   # leaves the extended image plane at 10
    scene = {
        "ctx:0": Agent((300.0, 400.0), visible=True),
        "ctx:1": Agent(away, visible=list(range(0, 10))),            # context at 0 only, never a target
        "late": Agent((700.0, 300.0), visible=list(range(10, 40))),   # target at 0, context at 10 and 20
        "hidden": Agent((640.0, 360.0), frames=range(10, 30)),        # a target at 10 only
    }
    ds = read_dataset(write_hand_dataset(tmp_path / "d", {"s0000": scene}, {"test": ["s0000"]}, n_frames=40))
    loose = build_windows(ds, "test", HAND, seed=0)
    assert set(loose.truth.window_key) == {"s0000:0:late", "s0000:10:hidden"}
    kept = set()
    for seed in range(12):
        free = build_windows(ds, "test", _spec(HAND, leak_free=True), seed=seed)
        got = set(free.truth.window_key)
        assert leak_violations(free) == []
        assert got in ({"s0000:0:late"}, {"s0000:10:hidden"}), got
        kept.add("s0000:0:late" in got)
    assert kept == {True, False}, "the choice between the conflicting windows is seeded"


def test_masked_protocol_targets_are_never_context_of_overlapping_windows(tmp_path: Path) -> None:
    from hand_data import Agent, write_hand_dataset

    scene = {f"v:{i}": Agent((200.0 + 150 * i, 400.0), visible=True) for i in range(6)}
    ds = read_dataset(write_hand_dataset(tmp_path / "d", {"s0000": scene, "s0001": scene},
                                         {"test": ["s0000", "s0001"]}, n_frames=40))
    spec = _spec(HAND, protocol="masked")
    loose = build_windows(ds, "test", spec, seed=0)
    assert len(loose) == 2 * 3 * 6 and leak_violations(loose)
    free = build_windows(ds, "test", _spec(spec, leak_free=True), seed=0)
    assert len(free) > 2 and leak_violations(free) == []
    assert (free.inputs.context_mask.sum(axis=1) >= 2).all()
    # the context of a kept window: every visible agent but its target and the overlapping windows'
    # targets (all of them where they fit the 4 slots, else 4 of them)
    for i in range(len(free)):
        near = (free.truth.scene_id == free.truth.scene_id[i]) & (np.abs(free.truth.start - free.truth.start[i]) < 20)
        allowed = set(scene) - set(free.truth.target_id[near])
        ctx = set(free.truth.context_id[i]) - {""}
        assert ctx <= allowed and len(ctx) == min(4, len(allowed)) >= 2


@pytest.mark.parametrize("protocol", ["out-of-sight", "masked"])
def test_a_cross_window_matcher_recovers_nothing_on_leak_free_windows(tiny_dataset: Path, protocol: str) -> None:
    ds = read_dataset(tiny_dataset)
    free = build_windows(ds, "test", _spec(TINY, protocol=protocol, leak_free=True), seed=7)
    assert len(free) > 0 and not matched_targets(free).any()
    loose = build_windows(ds, "test", _spec(TINY, protocol=protocol), seed=7)
    hit = matched_targets(loose)
    assert hit.mean() > 0.5, f"{protocol}: the matcher does find targets in overlapping windows"
    if protocol == "masked":
        # the masked target is another window's context agent: its boxes are recoverable
        ctx = loose.inputs.context_sensor[loose.inputs.context_mask]
        rows = {r.tobytes() for r in np.ascontiguousarray(ctx, dtype=np.float32).reshape(-1, 2)}
        in_ctx = [any(r.tobytes() in rows for r in np.ascontiguousarray(loose.inputs.target_sensor[w]))
                  for w in range(len(loose))]
        assert np.mean(in_ctx) > 0.5


def test_matcher_and_check_cover_the_calibration_history(tiny_dataset: Path) -> None:
    ds = read_dataset(tiny_dataset)
    spec = _spec(TINY, protocol="masked", leak_free=True, calib_history_s=1.0, calib_stride=2)
    free = build_windows(ds, "test", spec, seed=7)
    H = spec.history_frames(ds.meta.hz)
    assert len(free) > 0 and free.inputs.calib_mask.any()
    assert leak_violations(free, H) == [] and not matched_targets(free).any()
    # plant the leak: a window's target put in the calibration slots of an overlapping window
    b = free.subset(np.arange(len(free)))
    t = b.truth
    i, j = next((i, j) for i in range(len(b)) for j in range(len(b)) if i != j and t.scene_id[i] == t.scene_id[j]
                and abs(int(t.start[j]) - int(t.start[i])) < 50)
    t.calib_id = t.calib_id.copy()
    t.calib_id[j, 0] = t.target_id[i]
    assert any("calibration agent" in v for v in leak_violations(b, H))
