"""Windows: eligibility, context, determinism, and that Inputs carries no target truth."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from oostraj_bench.errors import ConfigError
from oostraj_bench.config import from_dict
from oostraj_bench.storage import read_dataset
from oostraj_bench.windows import Inputs, WindowSpec, build_windows

SPEC = WindowSpec(t_obs=20, t_pred=10, stride=10, max_context=3, min_context=2)


def test_targets_are_the_out_of_sight_agents_and_context_the_visible(synth_path: Path) -> None:
    ds = read_dataset(synth_path)
    w = build_windows(ds, "test", SPEC, seed=0)
    # 60 frames, windows of 30, stride 10: starts 0, 10, 20, 30. ped:4 is the only agent that is
    # never visible and in front of the camera (ped:5 is behind it).
    assert list(w.inputs.start) == [0, 10, 20, 30]
    assert set(w.inputs.target_id) == {"ped:4"}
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
        for sid in set(build_windows(ds, split, spec, seed=7).inputs.scene_id):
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
    assert len(w) == 16 and set(w.inputs.target_id) == {"ped:0", "ped:1", "ped:2", "ped:3"}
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
    for s, a in zip(w.inputs.start.tolist(), w.inputs.target_id.tolist()):
        got[s].add(a)
    always = {"hidden", "far_x", "neg_x", "edge_x", "edge_y"}
    assert got[0] == always | {"peek_first", "nan_h", "short"}
    assert got[10] == always | {"peek_last", "short"}
    assert got[20] == always | {"peek_last", "peek_first", "nan_future"}
    # every window's context is the three visible agents, and its truth is the target's own boxes
    assert (w.inputs.context_mask.sum(axis=1) == 3).all()
    for i, (s, a) in enumerate(zip(w.inputs.start.tolist(), w.inputs.target_id.tolist())):
        b = boxes(scene[a], 40)
        np.testing.assert_array_equal(w.truth.box_obs[i], b[s:s + 10].astype(np.float32))
        np.testing.assert_array_equal(w.truth.box_future[i], b[s + 10:s + 20].astype(np.float32))
        cx, cy = scene[a].centre  # in the image but not visible: hidden by others (occlusion 0.8)
        assert w.truth.reason[i] == ("occlusion" if 0 <= cx < W and 0 <= cy < H else "fov"), a
