"""The geometric baselines recover exact geometry on noise-free data, and smoothing helps under noise."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from oostraj_bench.baselines.constant import SensorConstant
from oostraj_bench.baselines.geometric import HomographyCV, polynomial_smooth
from conftest import synthetic_dataset
from oostraj_bench.evaluation import metrics as M
from oostraj_bench.evaluation.protocol import validate_prediction
from oostraj_bench.data.storage import read_dataset
from oostraj_bench.data.samples import WindowSpec
from oostraj_bench.data.windows import build_windows
from oostraj_bench.infra.errors import ConfigError, ModelError

SPEC = WindowSpec(t_obs=20, t_pred=10, stride=10, max_context=4, min_context=2)


def _windows(path: Path):
    return build_windows(read_dataset(path), "test", SPEC, seed=0)


@pytest.mark.parametrize("model", [HomographyCV(), HomographyCV(homography="pinhole"), SensorConstant()])
def test_exact_on_noise_free_straight_lines(tmp_path: Path, model) -> None:
    w = _windows(synthetic_dataset(tmp_path / "clean", n_frames=60))
    model.fit(w)
    pred = validate_prediction(model.predict(w.inputs), w.inputs, "test")
    # Exact up to the box model: a bounding rectangle's bottom centre is not exactly the
    # projected footprint centre, and sizes come from a line fitted to other agents.
    assert M.ade(pred.denoised_box, w.truth.box_obs).max() < 6.0
    assert M.ade(pred.future_box, w.truth.box_future).max() < 6.0
    assert M.mean_iou(pred.denoised_box, w.truth.box_obs).min() > 0.4


def test_constant_position_lags_a_moving_target(tmp_path: Path) -> None:
    spec = WindowSpec(t_obs=20, t_pred=60, stride=10, max_context=4, min_context=2)
    w = build_windows(read_dataset(synthetic_dataset(tmp_path / "clean", n_frames=100)), "test", spec, seed=0)
    still = SensorConstant(mode="position").predict(w.inputs)
    moving = SensorConstant(mode="velocity").predict(w.inputs)
    assert M.fde(still.future_box, w.truth.box_future).mean() > 2 * M.fde(moving.future_box, w.truth.box_future).mean()


def test_smoothing_reduces_sensor_noise(tmp_path: Path) -> None:
    w = _windows(synthetic_dataset(tmp_path / "noisy", n_frames=60, noise_m=0.5, seed=3))
    raw = SensorConstant().predict(w.inputs)
    smooth = HomographyCV().predict(w.inputs)
    assert M.ade(smooth.denoised_box, w.truth.box_obs).mean() < M.ade(raw.denoised_box, w.truth.box_obs).mean()


def test_polynomial_smooth_keeps_polynomials() -> None:
    t = np.linspace(0, 1, 30)
    xy = np.stack([1 + 2 * t + 3 * t ** 2, 5 - t], axis=-1)[None]
    np.testing.assert_allclose(polynomial_smooth(xy, 2), xy, atol=1e-9)


def test_bad_config_is_refused() -> None:
    with pytest.raises(ConfigError, match="mode"):
        SensorConstant(mode="teleport")
    with pytest.raises(ConfigError, match="homography"):
        HomographyCV(homography="magic")


def test_calibrated_pinhole_learns_the_rig_and_is_exact_without_noise(tmp_path: Path) -> None:
    from oostraj_bench.baselines.calibrated import CalibratedPinhole

    ds = read_dataset(synthetic_dataset(tmp_path / "clean", n_frames=60))
    train, test = (build_windows(ds, s, SPEC, seed=0) for s in ("train", "test"))
    model = CalibratedPinhole(calib_windows=4)
    with pytest.raises(ModelError, match="before fit"):
        model.predict(test.inputs)
    model.fit(train)
    # The hand-built camera: f = 500 px, principal point at the image centre, 5 m above ground.
    assert model.focal_px == pytest.approx(500.0, rel=0.03)
    assert model.height_m == pytest.approx(5.0, rel=0.03)
    assert np.degrees(model.pitch_rad) == pytest.approx(15.0, abs=0.5)
    pred = validate_prediction(model.predict(test.inputs), test.inputs, "test")
    assert M.ade(pred.denoised_box, test.truth.box_obs).max() < 6.0
    assert M.ade(pred.future_box, test.truth.box_future).max() < 6.0


def test_kalman_learns_the_noise_and_smooths(tmp_path: Path, tiny_dataset: Path) -> None:
    from oostraj_bench.baselines.kalman import KalmanHomography, fix_interval
    from oostraj_bench.evaluation.task_data import load_task

    task = load_task("tiny-test", data=tiny_dataset, progress=False)
    model = KalmanHomography()
    with pytest.raises(ModelError, match="before fit"):
        model.predict(task.test.inputs)
    model.fit(task.train)
    assert model.every == 10, "1 Hz GPS at 10 Hz frames"
    assert 1.0 < model.r_m2 < 25.0
    pred = validate_prediction(model.predict(task.test.inputs), task.test.inputs, "t")
    raw = task.test.inputs.target_sensor - task.test.truth.world_obs
    smooth = pred.denoised_world - task.test.truth.world_obs
    assert np.sqrt(np.mean(smooth ** 2)) < np.sqrt(np.mean(raw ** 2)), "the smoother removes some noise"
    steps = np.zeros((1, 21, 2))
    steps[0, 10:] = 1.0
    assert fix_interval(steps) == 20
