"""Windows: eligibility, context, determinism, that Inputs carries no target truth and no readable
ids, the harness-side ids, and the causal calibration history."""

from __future__ import annotations

import dataclasses
import hashlib
import hmac
from pathlib import Path

import numpy as np
import pytest

from oostraj_bench.infra.errors import ConfigError, DataError
from oostraj_bench.infra.config import from_dict
from oostraj_bench.data.storage import read_dataset
from oostraj_bench.data.samples import Inputs, Truth, WindowSpec, opaque_window_ids
from oostraj_bench.data.windows import build_windows, check_task_windows, window_census
from oostraj_bench.data.leakage import leak_violations

SPEC = WindowSpec(t_obs=20, t_pred=10, stride=10, max_context=3, min_context=2)


def test_targets_are_the_out_of_sight_agents_and_context_the_visible(synth_path: Path) -> None:
    ds = read_dataset(synth_path)
    w = build_windows(ds, "test", SPEC, seed=0)
    # 60 frames, windows of 30, stride 10: starts 0, 10, 20, 30. ped:4 is the only agent that is
    # never visible and in front of the camera (ped:5 is behind it).
    assert list(w.truth.start) == [0, 10, 20, 30]
    assert set(w.truth.target_id) == {"ped:4"}
    assert w.inputs.context_mask.sum(axis=1).tolist() == [3, 3, 3, 3]
    assert w.inputs.target_sensor.shape == (4, 20, 2) and w.inputs.context_box.shape == (4, 3, 20, 4)
    assert w.truth.box_obs.shape == (4, 20, 4) and w.truth.box_future.shape == (4, 10, 4)
    assert np.isfinite(w.truth.box_obs).all() and np.isfinite(w.truth.box_future).all()
    assert w.truth.camera_P.shape == (4, 30, 3, 4)
    assert set(w.truth.reason) == {"fov"}
    assert w.inputs.dt == pytest.approx(0.1) and w.inputs.horizon == 10 and w.inputs.image_size == (1280, 720)


def test_windows_are_deterministic_and_seeded(synth_path: Path) -> None:
    ds = read_dataset(synth_path)
    a = build_windows(ds, "test", SPEC, seed=3)
    b = build_windows(ds, "test", SPEC, seed=3)
    for f in dataclasses.fields(Inputs):
        va, vb = getattr(a.inputs, f.name), getattr(b.inputs, f.name)
        if isinstance(va, np.ndarray):
            assert np.array_equal(va, vb), f.name
    # 4 context candidates, 3 slots: the choice depends on the seed.
    picks = {tuple(build_windows(ds, "test", SPEC, seed=s).inputs.context_sensor[0, :, 0, 0]) for s in range(8)}
    assert len(picks) > 1


def test_inputs_carry_no_target_truth(synth_path: Path) -> None:
    ds = read_dataset(synth_path)
    w = build_windows(ds, "test", SPEC, seed=0)
    names = {f.name for f in dataclasses.fields(Inputs)}
    assert not {"box_obs", "box_future", "world_obs", "world_future", "camera_P", "reason", "noise_rms"} & names
    # No value of the target's true boxes appears anywhere in what a model sees.
    seen = np.concatenate([getattr(w.inputs, n).ravel() for n in sorted(names)
                           if isinstance(getattr(w.inputs, n), np.ndarray) and getattr(w.inputs, n).dtype.kind == "f"])
    truth = np.concatenate([w.truth.box_obs.ravel(), w.truth.box_future.ravel()])
    assert not np.isin(truth, seen).any()


def test_scene_splits_do_not_share_scenes(tiny_dataset: Path) -> None:
    ds = read_dataset(tiny_dataset)
    spec = WindowSpec(t_obs=30, t_pred=20, stride=10, max_context=6)
    seen = {}
    for split in ("train", "val", "test"):
        for sid in set(build_windows(ds, split, spec, seed=7).truth.scene_id):
            assert seen.setdefault(sid, split) == split


def test_sumo_windows_respect_eligibility(tiny_dataset: Path) -> None:
    ds = read_dataset(tiny_dataset)
    w = build_windows(ds, "train", WindowSpec(t_obs=30, t_pred=20, stride=10, max_context=6), seed=7)
    assert len(w) > 0
    W, H = w.inputs.image_size
    c = w.truth.box_obs[..., :2] + w.truth.box_obs[..., 2:] / 2
    assert np.isfinite(w.truth.box_obs).all()
    assert (c[..., 0] >= -W).all() and (c[..., 0] <= 2 * W).all() and (c[..., 1] >= -H).all() and (c[..., 1] <= 2 * H).all()
    assert set(w.truth.reason) <= {"fov", "range", "occlusion"}
    m = w.inputs.context_mask
    assert (m.sum(axis=1) >= 2).all()
    ctx = w.inputs.context_box[m]
    cc = ctx[..., :2] + ctx[..., 2:] / 2
    assert ((cc[..., 0] >= 0) & (cc[..., 0] < W) & (cc[..., 1] >= 0) & (cc[..., 1] < H)).all(), "context is in view"
    assert np.nanmedian(w.truth.noise_rms) > 0.5


def test_window_spec_validation() -> None:
    with pytest.raises(ConfigError, match="windows.t_obs"):
        WindowSpec(t_obs=1)
    with pytest.raises(ConfigError, match="windows.min_context"):
        WindowSpec(max_context=2, min_context=3)
    with pytest.raises(ConfigError, match="windows.horizon: unknown key"):
        from_dict(WindowSpec, {"horizon": 3}, "windows")


def test_masked_protocol_targets_visible_agents_and_keeps_them_out_of_the_context(synth_path: Path) -> None:
    ds = read_dataset(synth_path)
    spec = WindowSpec(t_obs=20, t_pred=10, stride=10, max_context=3, min_context=2, protocol="masked")
    w = build_windows(ds, "test", spec, seed=0)
    # 4 starts x the 4 visible pedestrians; each one's context is the other 3.
    assert len(w) == 16 and set(w.truth.target_id) == {"ped:0", "ped:1", "ped:2", "ped:3"}
    assert set(w.truth.reason) == {"masked"}
    assert (w.inputs.context_mask.sum(axis=1) == 3).all()
    for i in range(len(w)):
        # The masked target's own boxes are never among its context boxes.
        ctx = w.inputs.context_box[i][w.inputs.context_mask[i]]
        assert not np.isin(w.truth.box_obs[i], ctx).any()
    with pytest.raises(ConfigError, match="windows.protocol"):
        WindowSpec(protocol="hidden")


def _eligibility_scene() -> dict:
    """One scene of 40 frames (windows of 10 + 10 frames every 10: starts 0, 10, 20) in which
    each would-be target breaks exactly one eligibility rule, or sits exactly on its boundary."""
    from hand_data import Agent, H, W

    return {
        # context: visible on every frame, in the image
        "ctx:0": Agent((300.0, 400.0), visible=True), "ctx:1": Agent((600.0, 400.0), visible=True),
        "ctx:2": Agent((900.0, 400.0), visible=True),
        "hidden": Agent((640.0, 360.0)),                 # in the image, never visible: always a target
        # the extended image plane: x in [-W, 2W], y in [-H, 2H] (W = 1280 != H = 720)
        "far_x": Agent((2000.0, 360.0)), "neg_x": Agent((-1000.0, 360.0)),      # inside: targets
        "edge_x": Agent((2.0 * W, 360.0)), "edge_y": Agent((640.0, 2.0 * H)),    # on the boundary: targets
        "over_x": Agent((2.0 * W + 10, 360.0)), "over_y": Agent((640.0, 2.0 * H + 10)),   # just outside
        "far_y": Agent((640.0, 1800.0)), "neg_y": Agent((640.0, -1000.0)),       # outside in y only
        # visible on one frame only: the last observed frame of window 0 / the first of window 10
        "peek_last": Agent((640.0, 300.0), visible=[9]), "peek_first": Agent((640.0, 300.0), visible=[10]),
        # no box (behind the camera) on frame 19: the last future frame of window 0
        "nan_future": Agent((640.0, 200.0), nan_frames=(19,)),
        # only the box height unknown on frame 29: the last future frame of window 10
        "nan_h": Agent((640.0, 200.0), nan_frames=(29,), nan_cols=(3,)),
        # exists on frames 0..34 only
        "short": Agent((640.0, 200.0), frames=range(35)),
    }


def test_eligibility_rules_on_a_hand_made_scene(tmp_path: Path) -> None:
    from hand_data import H, W, boxes, write_hand_dataset

    scene = _eligibility_scene()
    ds = read_dataset(write_hand_dataset(tmp_path / "d", {"s0000": scene}, {"test": ["s0000"]}, n_frames=40))
    spec = WindowSpec(t_obs=10, t_pred=10, stride=10, max_context=3, min_context=2)
    w = build_windows(ds, "test", spec, seed=0)
    got = {s: set() for s in (0, 10, 20)}
    for s, a in zip(w.truth.start.tolist(), w.truth.target_id.tolist()):
        got[s].add(a)
    always = {"hidden", "far_x", "neg_x", "edge_x", "edge_y"}
    assert got[0] == always | {"peek_first", "nan_h", "short"}
    assert got[10] == always | {"peek_last", "short"}
    assert got[20] == always | {"peek_last", "peek_first", "nan_future"}
    # every window's context is the three visible agents, and its truth is the target's own boxes
    assert (w.inputs.context_mask.sum(axis=1) == 3).all()
    for i, (s, a) in enumerate(zip(w.truth.start.tolist(), w.truth.target_id.tolist())):
        b = boxes(scene[a], 40)
        np.testing.assert_array_equal(w.truth.box_obs[i], b[s:s + 10].astype(np.float32))
        np.testing.assert_array_equal(w.truth.box_future[i], b[s + 10:s + 20].astype(np.float32))
        cx, cy = scene[a].centre  # in the image but not visible: hidden by others (occlusion 0.8)
        assert w.truth.reason[i] == ("occlusion" if 0 <= cx < W and 0 <= cy < H else "fov"), a


def test_inputs_carry_an_opaque_window_id_and_the_ids_are_on_the_truth_side(synth_path: Path) -> None:
    ds = read_dataset(synth_path)
    w = build_windows(ds, "test", SPEC, seed=0)
    names = {f.name for f in dataclasses.fields(Inputs)}
    assert not {"scene_id", "start", "target_id", "context_id", "calib_id"} & names
    assert {"scene_id", "start", "target_id", "context_id"} <= {f.name for f in dataclasses.fields(Truth)}
    assert list(w.truth.window_key) == [f"s0002:{s}:ped:4" for s in (0, 10, 20, 30)]
    assert w.truth.start.dtype == np.int64 and w.truth.scene_id.dtype == object
    # HMAC-SHA256 keyed by the content hash over "scene:start:target", first 16 hex digits
    key = ds.meta.content_hash.encode()
    want = [hmac.new(key, k.encode(), hashlib.sha256).hexdigest()[:16] for k in w.truth.window_key]
    assert list(w.inputs.window_id) == want and len(set(want)) == 4 and len(ds.meta.content_hash) == 64
    assert all(len(i) == 16 and set(i) <= set("0123456789abcdef") for i in w.inputs.window_id)
    other = opaque_window_ids("another hash", w.truth.scene_id, w.truth.start, w.truth.target_id)
    assert not set(other) & set(w.inputs.window_id), "the id depends on the key"
    np.testing.assert_array_equal(
        opaque_window_ids(ds.meta.content_hash, w.truth.scene_id, w.truth.start, w.truth.target_id), w.inputs.window_id)
    # no field of Inputs holds a readable id
    text = [str(v) for n in sorted(names) if isinstance(getattr(w.inputs, n), np.ndarray)
            and getattr(w.inputs, n).dtype == object for v in getattr(w.inputs, n).ravel()]
    assert not [t for t in text if "s0002" in t or "ped:4" in t]
    # the optional arrays are absent, and a subset keeps them absent
    assert all(getattr(w.inputs, n) is None for n in ("calib_sensor", "calib_box", "calib_mask", "ego_sensor",
                                                       "ego_odometry", "ego_plan"))
    sub = w.subset(np.array([2, 0]))
    assert sub.inputs.calib_sensor is None and sub.truth.calib_id is None and sub.inputs.ego_plan is None
    assert list(sub.truth.window_key) == [w.truth.window_key[2], w.truth.window_key[0]]
    assert list(sub.inputs.window_id) == [w.inputs.window_id[2], w.inputs.window_id[0]]


def test_truth_names_the_context_agents(tmp_path: Path) -> None:
    from hand_data import write_hand_dataset

    scene = _eligibility_scene()
    names = list(scene)
    ds = read_dataset(write_hand_dataset(tmp_path / "d", {"s0000": scene}, {"test": ["s0000"]}, n_frames=40))
    w = build_windows(ds, "test", WindowSpec(t_obs=10, t_pred=10, stride=10, max_context=4, min_context=2), seed=0)
    assert w.truth.context_id.shape == (len(w), 4)
    for i in range(len(w)):
        m = w.inputs.context_mask[i]
        assert (w.truth.context_id[i][~m] == "").all() and (w.truth.context_id[i][m] != "").all()
        for j in np.flatnonzero(m):
            # hand-made sensor tracks: x = 3 k + 0.5 t for the k-th agent, so x - 0.5 t names it
            t = (w.truth.start[i] + np.arange(10)) * 0.1
            k = np.round((w.inputs.context_sensor[i, j, :, 0] - 0.5 * t) / 3.0).astype(int)
            assert (k == k[0]).all() and names[k[0]] == w.truth.context_id[i, j]
            assert w.inputs.context_type[i, j] == "pedestrian"


def test_window_spec_validates_the_leak_free_and_calibration_keys() -> None:
    with pytest.raises(ConfigError, match="windows.leak_free: expected true or false"):
        from_dict(WindowSpec, {"leak_free": 1}, "windows")
    with pytest.raises(ConfigError, match="windows.calib_history_s"):
        WindowSpec(calib_history_s=-1.0)
    with pytest.raises(ConfigError, match="windows.calib_history_s"):
        WindowSpec(calib_history_s=float("inf"))
    with pytest.raises(ConfigError, match="windows.calib_max_agents"):
        WindowSpec(calib_max_agents=0)
    with pytest.raises(ConfigError, match="windows.calib_stride"):
        WindowSpec(calib_stride=0)
    spec = from_dict(WindowSpec, {"leak_free": True, "calib_history_s": 30}, "windows")
    assert spec.leak_free and spec.calib_history_s == 30.0 and spec.history_frames(10.0) == 300


#: The calibration scene: 100 frames, windows of 10 + 10 every 10, 2 s (20 frames) of history
#: sampled every 5 frames (Tc = 4), so windows start at 20, 30, ..., 80.
CALIB = WindowSpec(t_obs=10, t_pred=10, stride=10, max_context=4, min_context=2, leak_free=True,
                   calib_history_s=2.0, calib_max_agents=8, calib_stride=5)


def _calibration_scene() -> dict:
    from hand_data import W, Agent

    def away_except(frames) -> np.ndarray:    # in the image on ``frames``, far outside the plane elsewhere
        c = np.tile([3.0 * W, 400.0], (100, 1))
        c[list(frames)] = [500.0, 500.0]
        return c

    return {
        "ctx:0": Agent((300.0, 400.0), visible=True), "ctx:1": Agent((600.0, 400.0), visible=True),
        "hidden": Agent((640.0, 360.0)),                                    # a target at 20, 40, 60, 80
        "shy": Agent((700.0, 300.0), visible=list(range(60))),              # visible before 60, a target at 60, 80
        "flash": Agent(away_except(range(35, 40)), visible=list(range(35, 40))),     # seen on frames 35..39
        "newcomer": Agent(away_except(range(50, 100)), visible=list(range(50, 100))),  # seen from 50 on
        # hidden on [30, 40) only: a target at 30 whose future (40..49) is seen, as is all of 40..99
        "ghost": Agent((900.0, 300.0), visible=list(range(30)) + list(range(40, 100))),
    }


def test_calibration_history_is_causal_and_excludes_targets(tmp_path: Path) -> None:
    from hand_data import boxes, write_hand_dataset

    scene = _calibration_scene()
    names = list(scene)
    ds = read_dataset(write_hand_dataset(tmp_path / "d", {"s0000": scene, "s0001": scene},
                                         {"test": ["s0000"], "train": ["s0001"]}, n_frames=100))
    w = build_windows(ds, "test", CALIB, seed=0)
    B = len(w)
    assert w.inputs.calib_sensor.shape == (B, 8, 4, 2) and w.inputs.calib_sensor.dtype == np.float32
    assert w.inputs.calib_box.shape == (B, 8, 4, 4) and w.inputs.calib_box.dtype == np.float32
    assert w.inputs.calib_mask.shape == (B, 8, 4) and w.inputs.calib_mask.dtype == bool
    assert w.truth.calib_id.shape == (B, 8)
    assert sorted(w.truth.window_key) == sorted(["s0000:20:hidden", "s0000:40:hidden", "s0000:60:hidden",
                                                 "s0000:80:hidden", "s0000:60:shy", "s0000:80:shy", "s0000:30:ghost"])
    assert w.truth.start.min() == 20, "no window starts before a full history"
    assert leak_violations(w, 20) == []
    got = {}
    for i in range(B):
        s, ids = int(w.truth.start[i]), w.truth.calib_id[i]
        got[w.truth.window_key[i]] = set(ids) - {""}
        for j in range(8):
            m = w.inputs.calib_mask[i, j]
            if ids[j] == "":
                assert not m.any() and not w.inputs.calib_sensor[i, j].any()
                continue
            frames = s - 20 + 5 * np.arange(4)
            b = boxes(scene[ids[j]], 100)[frames].astype(np.float32)
            # each sample: the named agent's sensor and box on frame s - 20 + 5 j (< s), where seen
            t = frames * 0.1
            k = np.round((w.inputs.calib_sensor[i, j, m, 0] - 0.5 * t[m]) / 3.0).astype(int)
            assert m.any() and (k == names.index(ids[j])).all()
            np.testing.assert_allclose(w.inputs.calib_sensor[i, j, m, 1], 10.0 + 0.2 * t[m], rtol=1e-6)
            np.testing.assert_array_equal(w.inputs.calib_box[i, j][m], b[m])
            assert not w.inputs.calib_sensor[i, j][~m].any() and not w.inputs.calib_box[i, j][~m].any()
            seen = np.isin(frames, [f for f in range(100) if _visible(scene[ids[j]], f)])
            np.testing.assert_array_equal(m, seen)
    # ghost is a target at 30 (frames 30..49), so never a calibration agent of a window whose
    # history and frames [s - 20, s + 20) meet 30..49 (20, 30, 40, 60: at 60 its samples 40..55
    # would show its future), though seen before 30 and from 40 on; at 80 it is one
    assert got["s0000:20:hidden"] == got["s0000:30:ghost"] == {"ctx:0", "ctx:1", "shy"}
    # shy is a target at 60 (frames 60..79), so not a calibration agent at 60 or 80, though seen
    # on 40..55; at 40 ([20, 60) does not meet [60, 80)) it is; flash is seen on one sample only
    assert got["s0000:40:hidden"] == {"ctx:0", "ctx:1", "shy", "flash"}
    assert got["s0000:60:hidden"] == got["s0000:60:shy"] == {"ctx:0", "ctx:1", "newcomer"}
    assert got["s0000:80:hidden"] == got["s0000:80:shy"] == {"ctx:0", "ctx:1", "newcomer", "ghost"}
    i40 = list(w.truth.window_key).index("s0000:40:hidden")
    assert w.inputs.calib_mask[i40][list(w.truth.calib_id[i40]).index("flash")].tolist() == [False, False, False, True]
    assert w.truth.calib_id[i40, 3] == "flash", "most samples first"
    i60 = list(w.truth.window_key).index("s0000:60:hidden")
    assert w.inputs.calib_mask[i60][list(w.truth.calib_id[i60]).index("newcomer")].tolist() == [False, False, True, True]
    # train windows may overlap and the held-out exclusion does not apply there: shy is seen at 60
    tr = build_windows(ds, "train", CALIB, seed=0)
    k60 = list(tr.truth.window_key).index("s0001:60:hidden")
    assert "shy" in set(tr.truth.calib_id[k60]) and tr.inputs.calib_mask.shape[1:] == (8, 4)
    # one slot: an agent with the most samples, the tie broken by the seed
    one = {str(build_windows(ds, "test", dataclasses.replace(CALIB, calib_max_agents=1), seed=sd).truth.calib_id[i40, 0])
           for sd in range(8)}
    assert one <= {"ctx:0", "ctx:1", "shy"} and len(one) > 1
    # a subset takes the calibration arrays along
    sub = w.subset(np.array([i40]))
    np.testing.assert_array_equal(sub.inputs.calib_mask[0], w.inputs.calib_mask[i40])
    assert list(sub.truth.calib_id[0]) == list(w.truth.calib_id[i40])


def _visible(agent, frame: int) -> bool:
    from hand_data import visible_mask

    return bool(visible_mask(agent, 100)[frame])


def test_check_task_windows_names_the_task(tmp_path: Path) -> None:
    from hand_data import write_hand_dataset

    ds = read_dataset(write_hand_dataset(tmp_path / "d", {"s0000": _calibration_scene()}, {"test": ["s0000"]},
                                         n_frames=100, name="my-task"))
    assert check_task_windows(ds, CALIB, seed=0) == len(build_windows(ds, "test", CALIB, seed=0)) == 7
    for bad in (dataclasses.replace(CALIB, calib_history_s=8.5),      # no window after 85 frames of history
                dataclasses.replace(CALIB, t_obs=80),                # windows longer than the scene
                dataclasses.replace(CALIB, max_context=6, min_context=6)):   # never 6 context agents
        with pytest.raises(DataError, match=r"^task 'my-task': the window spec gives no leak-free test window") as e:
            check_task_windows(ds, bad, seed=0)
        assert "\n" not in str(e.value)
    with pytest.raises(DataError, match="fewer than calib_stride"):
        build_windows(ds, "test", dataclasses.replace(CALIB, calib_history_s=0.3), seed=0)


def test_examples_are_picked_from_the_readable_keys(synth_path: Path) -> None:
    from oostraj_bench.evaluation.examples import example_payload, pick_examples

    ds = read_dataset(synth_path)
    w = build_windows(ds, "test", SPEC, seed=0)
    ex = example_payload(w.truth.box_obs, w.truth.box_future, None, w.inputs, w.truth, n=3)
    idx = pick_examples(w.truth.window_key, w.truth.reason, 3)
    assert [e["window"] for e in ex] == [w.truth.window_key[i] for i in idx]
    assert [e["window_id"] for e in ex] == [w.inputs.window_id[i] for i in idx]
    # the hash order of the readable keys, whatever the order of the windows
    order = np.array([3, 1, 0, 2])
    again = example_payload(w.truth.box_obs[order], w.truth.box_future[order], None, w.subset(order).inputs,
                            w.subset(order).truth, n=3)
    assert [e["window"] for e in again] == [e["window"] for e in ex]


def test_the_window_census_counts_what_build_windows_cuts(synth_path: Path, tiny_dataset: Path) -> None:
    """``oostraj info``'s counts come from the census, which gathers no window's arrays: the same
    number of windows, scenes with windows and reasons as the windows themselves, per split."""
    masked = dataclasses.replace(SPEC, protocol="masked")
    for path, spec in ((synth_path, SPEC), (synth_path, masked), (tiny_dataset, SPEC)):
        ds = read_dataset(path)
        for split in ("train", "val", "test"):
            w = build_windows(ds, split, spec, seed=1)
            why, n = np.unique(w.truth.reason.astype(str), return_counts=True)
            assert window_census(ds, split, spec, seed=1) == {
                "windows": len(w), "scenes_with_windows": len(set(w.truth.scene_id.tolist())),
                "reasons": {str(r): int(c) for r, c in zip(why, n)}}, (path.name, spec.protocol, split)
