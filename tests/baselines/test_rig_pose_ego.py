"""RigPose on a moving camera (baselines.rig_pose_ego), on EgoPinhole's hand-built windows whose
geometry is known exactly (a camera 1.0 m ahead of the ego, 1.6 m up, 3 deg down, f = 600 px)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from oostraj_bench.baselines.ego_pinhole import EgoPinhole
from oostraj_bench.baselines.ego_geometry import ego_world_poses, retime_plan
from oostraj_bench.baselines.rig_pose import RigPose
from oostraj_bench.baselines.rig_geometry import decompose_cameras
from oostraj_bench.baselines.rig_pose_ego import mount_from_cameras
from oostraj_bench.data.samples import WindowSet, take_windows
from oostraj_bench.evaluation import metrics as M
from oostraj_bench.evaluation.protocol import validate_prediction
from oostraj_bench.infra.errors import ModelError

from tests.baselines.test_ego_pinhole import FOCAL, FORWARD, HEIGHT, PITCH, T_OBS, make_windows


@pytest.fixture(scope="module")
def noisy():
    """Train (24) and test (12) windows with 0.3 m of sensor noise, a RigPose and an EgoPinhole
    fitted on the train windows."""
    train, _ = make_windows(24, seed=1, noise_m=0.3, odo_noise=0.02)
    test, _ = make_windows(12, seed=2, noise_m=0.3, odo_noise=0.02)
    rig = RigPose()
    rig.fit(train)
    ego = EgoPinhole(calib_windows=24)
    ego.fit(train)
    return train, test, rig, ego


def _sum(pred, ws: WindowSet) -> float:
    fut = pred.future_box if pred.future_box.ndim == 3 else pred.future_box[:, 0]
    t = ws.truth
    return float(np.mean(M.mse_d(pred.denoised_box, t.box_obs) + M.mse_p(pred.denoised_box, fut, t.box_obs, t.box_future)))


def test_the_mount_is_read_off_the_training_cameras() -> None:
    """Noise-free: the camera's centre, height, tilt and focal length against the ego's poses."""
    train, _ = make_windows(16, seed=3)
    P = np.asarray(train.truth.camera_P, np.float64)[:, :T_OBS].reshape(-1, 3, 4)
    poses, _ = ego_world_poses(train.inputs.ego_sensor, train.inputs.ego_odometry, train.inputs.dt)
    rig = mount_from_cameras(decompose_cameras(P), poses.reshape(-1, 3))
    assert rig.forward_m == pytest.approx(FORWARD, abs=0.05)
    assert rig.height_m == pytest.approx(HEIGHT, abs=1e-3)
    assert rig.pitch_rad == pytest.approx(PITCH, abs=1e-4)
    assert rig.yaw_rad == pytest.approx(0.0, abs=math.radians(0.2))
    assert rig.focal_px == pytest.approx(FOCAL, rel=1e-4)


def test_moving_fit_predicts_valid_boxes_ahead_of_egopinhole(noisy) -> None:
    train, test, rig, ego = noisy
    assert rig.moving is not None and rig.fixed_pose is None
    assert rig.moving.rig.height_m == pytest.approx(HEIGHT, abs=1e-3)
    pred = rig.predict(test.inputs)
    pred = validate_prediction(pred, test.inputs, "RigPose")
    assert pred.future_box.shape[1] == rig.modes and np.allclose(pred.future_prob.sum(1), 1.0)
    ours, theirs = _sum(pred, test), _sum(ego.predict(test.inputs), test)
    assert ours < theirs, (ours, theirs)
    assert ours < 1.0   # a few pixels: the geometry is right


def test_each_window_is_predicted_on_its_own(noisy) -> None:
    _, test, rig, _ = noisy
    whole = rig.predict(test.inputs)
    one = rig.predict(take_windows(test.inputs, np.array([3])))
    np.testing.assert_allclose(one.denoised_box[0], whole.denoised_box[3], atol=1e-9)
    np.testing.assert_allclose(one.future_box[0], whole.future_box[3], atol=1e-9)


def test_a_checkpoint_gives_the_same_prediction(noisy, tmp_path) -> None:
    _, test, rig, _ = noisy
    rig.save(tmp_path)
    back = RigPose()
    back.load(tmp_path)
    assert back.moving is not None and back.moving.timing == rig.moving.timing
    a, b = rig.predict(test.inputs), back.predict(test.inputs)
    np.testing.assert_array_equal(a.future_box, b.future_box)
    np.testing.assert_array_equal(a.denoised_box, b.denoised_box)
    (tmp_path / "model.json").write_text((tmp_path / "model.json").read_text().replace('"hold"', '"later"')
                                         .replace('"plan"', '"later"'))
    with pytest.raises(ModelError, match="not a RigPose checkpoint"):
        RigPose().load(tmp_path)


def test_the_held_speed_is_chosen_where_the_plan_runs_ahead() -> None:
    train, _ = make_windows(24, seed=1)
    speed = np.asarray(train.inputs.ego_odometry[:, -5:, 0], np.float64).mean(axis=1)
    hasty = WindowSet(replace(train.inputs, ego_plan=retime_plan(train.inputs.ego_plan, 2 * speed, train.inputs.dt)
                              .astype(np.float32)), train.truth)
    rig = RigPose(modes=1)
    rig.fit(hasty)
    sums = rig.moving.sums
    assert rig.moving.timing == "hold" and min(sums["hold"]["*"].values()) < min(sums["plan"]["*"].values())
    rig.fit(train)
    assert rig.moving.timing == "plan"


def test_moving_cameras_without_the_ego_signals_are_refused() -> None:
    train, _ = make_windows(8, seed=4)
    bare = WindowSet(replace(train.inputs, ego_sensor=None, ego_odometry=None, ego_plan=None), train.truth)
    with pytest.raises(ValueError, match=r"^RigPose needs the ego inputs"):
        RigPose().fit(bare)
