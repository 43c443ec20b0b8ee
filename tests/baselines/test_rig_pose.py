"""RigPose: the rig read off the training cameras, the pose per window from the context on the
ground (bias-aware), the reference's machinery through the estimated camera."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from conftest import synthetic_dataset
from oostraj_bench.baselines.rig_pose import RigPose
from oostraj_bench.baselines.rig_geometry import bias_aware_align, decompose_cameras, ground_feet, projections
from oostraj_bench.data.samples import WindowSpec, take_windows
from oostraj_bench.data.storage import read_dataset
from oostraj_bench.data.windows import build_windows
from oostraj_bench.evaluation import metrics as M
from oostraj_bench.evaluation.reference import predict_with_cameras
from oostraj_bench.evaluation.protocol import validate_prediction
from oostraj_bench.evaluation.scoring import scored_future
from oostraj_bench.geometry.camera import box_corners, box_feet, camera_from_pose, intrinsics, project_boxes
from oostraj_bench.infra.errors import ConfigError, ModelError

SPEC = WindowSpec(t_obs=20, t_pred=10, stride=10, max_context=4, min_context=2)


def _sum(pred, truth) -> float:
    return float(np.mean(M.mse_d(pred.denoised_box, truth.box_obs)
                         + M.mse_p(pred.denoised_box, scored_future(pred), truth.box_obs, truth.box_future)))


def test_decomposed_cameras_give_back_their_intrinsics_and_pose() -> None:
    rng = np.random.default_rng(0)
    P, want = [], []
    for _ in range(20):
        f, cx, cy = rng.uniform(400, 1500), rng.uniform(600, 680), rng.uniform(330, 390)
        pos = rng.uniform(-50, 50, 3)
        yaw, pitch, roll = rng.uniform(-math.pi, math.pi), rng.uniform(-0.2, 0.6), rng.uniform(-0.1, 0.1)
        cam = camera_from_pose(intrinsics(f, f * 1.01, cx, cy), pos, yaw, pitch, roll, 1280, 720)
        P.append(7.5 * cam.K @ np.column_stack([cam.R, cam.t]))     # any scale of P
        want.append((f, f * 1.01, cx, cy, *pos, yaw, pitch, roll))
    got = decompose_cameras(np.array(P))
    keys = ("fx", "fy", "cx", "cy", "x", "y", "z", "yaw", "pitch", "roll")
    np.testing.assert_allclose(np.column_stack([got[k] for k in keys]), np.array(want), atol=1e-6)


def test_feet_cast_onto_the_ground_land_where_they_stood() -> None:
    K = intrinsics(528.0, 528.0, 640.0, 360.0)
    pitch, roll, h = math.radians(12.0), math.radians(1.0), 6.0
    cam = camera_from_pose(K, np.array([0.0, 0.0, h]), 0.0, pitch, roll, 1280, 720)
    ground = np.array([[10.0, 2.0], [25.0, -6.0], [40.0, 9.0], [6.0, 0.5]])
    pts = np.column_stack([ground, np.zeros(len(ground))])
    uvw = pts @ cam.R.T + cam.t
    pix = (uvw @ K.T)[:, :2] / (uvw @ K.T)[:, 2:]
    np.testing.assert_allclose(ground_feet(pix, K, h, pitch, roll, 100.0), ground, atol=1e-9)
    assert np.isnan(ground_feet(pix, K, h, pitch, roll, 30.0)[2]).all()      # beyond the range: left out
    assert np.isnan(ground_feet(np.array([[640.0, 100.0]]), K, h, pitch, roll, 1e9)).all()   # above the horizon


def _two_walkers(bias: np.ndarray, yaw: float = 0.7, t: tuple[float, float] = (12.0, -4.0)):
    """Two agents 3 m apart walking 10 m each, in the camera's frame; their world positions are
    the turned and shifted points plus one constant bias (2,) m per agent ``bias`` (2, 2)."""
    s = np.linspace(0.0, 1.0, 11)
    a = np.stack([15 + 10 * s, 1 + 0 * s], -1)
    b = np.stack([18 + 0 * s, -2 + 10 * s], -1)
    local = np.concatenate([a, b])[None]
    c, sn = math.cos(yaw), math.sin(yaw)
    world = local @ np.array([[c, sn], [-sn, c]]) + np.array(t)
    world = world + np.repeat(bias, 11, axis=0)[None]
    return local, world, np.ones((1, 22)), np.repeat([0, 1], 11)


def test_the_alignment_reads_the_heading_from_the_agents_motion_not_their_biased_places() -> None:
    bias = np.array([[2.5, -1.0], [-2.0, 2.0]])
    local, world, w, agent = _two_walkers(bias)
    aware = bias_aware_align(local, world, w, agent, var_white=0.01, var_bias=4.0, points_per_fix=1.0)
    plain = bias_aware_align(local, world, w, agent, var_white=100.0, var_bias=1e-6, points_per_fix=1.0)
    assert abs(aware[0, 2] - 0.7) < math.radians(0.05)          # motion has no bias in it
    assert abs(plain[0, 2] - 0.7) > math.radians(3.0)           # places do
    # without bias both are exact
    local, world, w, agent = _two_walkers(np.zeros((2, 2)))
    for vw, vb in ((0.01, 4.0), (100.0, 1e-6)):
        np.testing.assert_allclose(bias_aware_align(local, world, w, agent, vw, vb, 1.0)[0], [12.0, -4.0, 0.7],
                                   atol=1e-9)


def test_a_window_with_one_standing_agent_has_no_pose() -> None:
    local = np.tile([[10.0, 0.0]], (5, 1))[None]
    assert np.isnan(bias_aware_align(local, local + 1.0, np.ones((1, 5)), np.zeros(5, int), 1.0, 1.0, 1.0)).all()


@pytest.fixture(scope="module")
def windows(tmp_path_factory: pytest.TempPathFactory):
    """Train and test windows of the hand-built dataset (f = 500 px, 5 m up, 15 deg down) with 0.3 m
    of white sensor noise."""
    ds = read_dataset(synthetic_dataset(tmp_path_factory.mktemp("rig") / "data", n_frames=60, noise_m=0.3, seed=5))
    return tuple(build_windows(ds, s, SPEC, seed=0) for s in ("train", "test"))


@pytest.fixture(scope="module")
def fitted(windows) -> RigPose:
    """RigPose fitted with a pose per window (the hand-built scenes share one camera, which it
    would otherwise take for a fixed-camera task)."""
    model = RigPose(use_fixed_pose=False)
    model.fit(windows[0])
    assert model.fixed_pose is None
    return model


def test_one_camera_for_every_training_scene_is_every_windows_camera(windows, fitted: RigPose, tmp_path) -> None:
    """The hand-built scenes share their camera (the origin, heading 0): RigPose keeps it and
    predicts every window through it, whatever its context; the per-window fit would land a
    little off. The pose survives a checkpoint."""
    model = RigPose()
    model.fit(windows[0])
    np.testing.assert_allclose(model.fixed_pose, (0.0, 0.0, 0.0), atol=1e-6)
    test = windows[1].inputs
    alone = take_windows(test, np.array([1]))
    blind = replace(alone, context_mask=np.zeros_like(alone.context_mask))   # no context at all
    np.testing.assert_allclose(model.predict(blind).denoised_box, model.predict(test).denoised_box[1:2], atol=1e-9)
    truth = windows[1].truth
    assert _sum(model.predict(test), truth) <= _sum(fitted.predict(test), truth)
    model.save(tmp_path)
    again = RigPose()
    again.load(tmp_path)
    assert again.fixed_pose == model.fixed_pose
    # training cameras that stand apart: a pose per window
    cams = decompose_cameras(np.asarray(windows[0].truth.camera_P[:, 0], np.float64))
    moved = {**cams, "x": cams["x"] + np.linspace(0.0, 2.0, len(cams["x"]))}
    assert model._fixed_pose(moved) is None and model._fixed_pose(cams) is not None


def test_fit_reads_the_rig_off_the_training_cameras(fitted: RigPose) -> None:
    np.testing.assert_allclose(fitted.K, intrinsics(500.0, 500.0, 640.0, 360.0), atol=1e-4)
    assert fitted.height_m == pytest.approx(5.0, abs=1e-5)
    assert fitted.pitch == pytest.approx(math.radians(15.0), abs=1e-7)
    assert fitted.roll == pytest.approx(0.0, abs=1e-7)
    assert fitted.var_white + fitted.var_bias == pytest.approx(0.09, rel=0.35)   # 0.3 m per axis
    assert fitted.white_scale in fitted.white_scales


def test_the_poses_are_found_and_the_boxes_follow_the_reference(windows, fitted: RigPose) -> None:
    test = windows[1]
    pose = fitted.fit_poses(test.inputs)
    assert np.abs(pose[:, :2]).max() < 0.5 and np.abs(pose[:, 2]).max() < math.radians(1.0)   # the camera: (0, 0, 0)
    pred = validate_prediction(fitted.predict(test.inputs), test.inputs, "RigPose")
    ref = predict_with_cameras(test.inputs, test.truth.camera_P, fitted.gps, fitted.q, fitted.motion)
    assert _sum(pred, test.truth) < 1.5 * _sum(ref, test.truth) + 0.01


def test_each_window_is_predicted_on_its_own(windows, fitted: RigPose) -> None:
    test = windows[1]
    whole = fitted.predict(test.inputs)
    one = fitted.predict(take_windows(test.inputs, np.array([2])))
    np.testing.assert_allclose(one.future_box[0], whole.future_box[2], atol=1e-9)
    np.testing.assert_allclose(one.future_prob[0], whole.future_prob[2], atol=1e-12)


def test_a_window_without_a_pose_gets_the_training_mean_box_alone_and_in_any_batch(windows, fitted: RigPose,
                                                                                    tmp_path) -> None:
    """A window whose context gives no pose is predicted from what fit learned alone (its type's
    mean training box), never from the other windows of its batch: the same alone, among the
    test windows, and among windows that stand elsewhere; a checkpoint keeps the box."""
    test = windows[1].inputs
    blind = replace(test, context_mask=np.zeros_like(test.context_mask))
    assert np.isnan(fitted.fit_poses(take_windows(blind, np.array([0])))).all()
    alone = fitted.predict(take_windows(blind, np.array([0])))
    truth = windows[0].truth
    mean = np.concatenate([truth.box_obs, truth.box_future], axis=1)[windows[0].inputs.target_type == test.target_type[0]]
    np.testing.assert_allclose(alone.denoised_box[0], np.broadcast_to(mean.reshape(-1, 4).astype(np.float64).mean(0), (SPEC.t_obs, 4)))
    assert alone.future_box.shape[1] == 6 and np.allclose(alone.future_box[0], alone.denoised_box[0, :1])
    moved = replace(test, context_sensor=test.context_sensor + 40.0, target_sensor=test.target_sensor + 40.0)
    for others in (test, moved):
        batch = take_windows(others, np.arange(len(others)))
        batch = replace(batch, **{k: np.concatenate([getattr(blind, k)[:1], getattr(batch, k)[1:]])
                                  for k in ("context_mask", "context_sensor", "target_sensor")})
        whole = validate_prediction(fitted.predict(batch), batch, "RigPose")
        np.testing.assert_array_equal(whole.denoised_box[0], alone.denoised_box[0])
        np.testing.assert_array_equal(whole.future_box[0], alone.future_box[0])
    fitted.save(tmp_path)
    again = RigPose()
    again.load(tmp_path)
    np.testing.assert_array_equal(again.predict(take_windows(blind, np.array([0]))).future_box, alone.future_box)


def test_projections_put_the_camera_where_the_pose_says() -> None:
    K = intrinsics(500.0, 500.0, 640.0, 360.0)
    P = projections(np.array([[3.0, -2.0, 0.4]]), K, 5.0, math.radians(15.0), 0.0)
    got = decompose_cameras(P)
    assert (got["x"][0], got["y"][0], got["z"][0]) == pytest.approx((3.0, -2.0, 5.0))
    assert got["yaw"][0] == pytest.approx(0.4)


def test_moving_cameras_without_ego_signals_are_refused(windows) -> None:
    train = windows[0]
    P = np.array(train.truth.camera_P, copy=True)
    P[:, 5:, 0, 3] += 10.0
    moving = replace(train, truth=replace(train.truth, camera_P=P))
    with pytest.raises(ValueError, match="needs the ego inputs of a moving-camera task"):
        RigPose().fit(moving)
    with pytest.raises(ValueError, match="no cameras"):
        RigPose().fit(replace(train, truth=replace(train.truth, camera_P=None)))


@pytest.mark.parametrize("kw, key", [({"frame_step": 0}, "frame_step"), ({"huber_m": -1.0}, "huber_m"),
                                     ({"white_scales": []}, "white_scales"), ({"max_range_m": "far"}, "max_range_m"),
                                     ({"align_iterations": 1.5}, "align_iterations")])
def test_bad_configs_are_refused(kw: dict, key: str) -> None:
    with pytest.raises(ConfigError, match=key):
        RigPose(**kw)


def test_predict_before_fit_is_a_model_error(windows) -> None:
    with pytest.raises(ModelError, match="before fit"):
        RigPose().predict(windows[1].inputs)


def test_the_reach_is_read_from_the_training_targets(windows, fitted: RigPose) -> None:
    # the hand-built pedestrians are 0.3 x 0.5 m boxes: the centre lies a few decimetres beyond the foot point
    assert 0.0 < fitted.reach["pedestrian"] < 0.5
    # and the foot of a vehicle-size box is further off its centre
    K = intrinsics(500.0, 500.0, 640.0, 360.0)
    cam = camera_from_pose(K, np.array([0.0, 0.0, 5.0]), 0.0, math.radians(15.0), 0.0, 1280, 720)
    box, _ = project_boxes(box_corners(20.0, 0.0, 0.0, 4.5, 1.8, 1.5), cam.K, cam.R, cam.t)
    foot = ground_feet(box_feet(box[None]), K, 5.0, math.radians(15.0), 0.0, 100.0)[0]
    assert 20.0 - foot[0] > 1.5


def test_a_checkpoint_gives_back_the_same_predictions(windows, fitted: RigPose, tmp_path) -> None:
    fitted.save(tmp_path)
    assert (tmp_path / "model.json").stat().st_size < 20_000
    again = RigPose()
    again.load(tmp_path)
    a, b = fitted.predict(windows[1].inputs), again.predict(windows[1].inputs)
    np.testing.assert_array_equal(a.denoised_box, b.denoised_box)
    np.testing.assert_array_equal(a.future_box, b.future_box)
    (tmp_path / "model.json").write_text('{"K": 3}')
    with pytest.raises(ModelError, match="not a RigPose checkpoint"):
        RigPose().load(tmp_path)
    with pytest.raises(ModelError, match="save\\(\\) before fit"):
        RigPose().save(tmp_path)


def test_six_modes_with_the_chosen_motion_most_probable(windows, fitted: RigPose) -> None:
    test = windows[1]
    pred = validate_prediction(fitted.predict(test.inputs), test.inputs, "RigPose")
    assert pred.future_box.shape[1] == 6 and pred.future_prob.shape == (len(test.inputs), 6)
    np.testing.assert_allclose(pred.future_prob.sum(1), 1.0)
    assert (np.argmax(pred.future_prob, 1) == 0).all()
    table = fitted.mode_table["pedestrian"]
    assert table[0][0] == fitted.motion["pedestrian"]                     # mode 0: the chosen motion
    assert len({m for m, _ in table}) == 6                                # six different motions
    single = RigPose(modes=1)
    single.__dict__.update({k: v for k, v in fitted.__dict__.items() if k != "modes"})
    one = single.predict(test.inputs)
    np.testing.assert_array_equal(one.future_box, pred.future_box[:, 0])  # the single-mode metrics score mode 0
