"""CalibratedPinhole on the ``-calib`` track: a window's calibration history joins its context
pairs in the camera fit; without a history the model is exactly what it was."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from oostraj_bench.baselines.calibrated import CalibratedPinhole
from conftest import synthetic_dataset
from oostraj_bench.evaluation import metrics as M
from oostraj_bench.geometry.camera import box_corners
from oostraj_bench.evaluation.protocol import validate_prediction
from oostraj_bench.data.storage import read_dataset
from oostraj_bench.data.samples import Inputs, WindowSpec
from oostraj_bench.data.windows import build_windows

SPEC = WindowSpec(t_obs=20, t_pred=10, stride=10, max_context=4, min_context=2)


def _history(inputs: Inputs, P: np.ndarray, M_: int = 16, Tc: int = 12, noise_m: float = 0.5, seed: int = 0,
             keep: float = 0.8) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A calibration history per window: ``M_`` agents 8-30 m ahead of the camera ``P`` (3, 4),
    walking 1 m/s, seen on ``Tc`` samples 0.5 s apart (a seeded ``keep`` share of them visible),
    sensor = truth + white noise. Returns (B, M, Tc, 2) m, (B, M, Tc, 4) px, (B, M, Tc) bool."""
    B = len(inputs)
    rng = np.random.default_rng(seed)
    p0 = np.stack([rng.uniform(8, 30, (B, M_)), rng.uniform(-6, 6, (B, M_))], axis=-1)
    angle = rng.uniform(0, 2 * np.pi, (B, M_))
    t = np.arange(Tc) * 0.5
    xy = p0[:, :, None, :] + np.stack([np.cos(angle), np.sin(angle)], -1)[:, :, None, :] * t[None, None, :, None]
    c = box_corners(xy[..., 0], xy[..., 1], np.broadcast_to(angle[..., None], xy.shape[:3]), 0.3, 0.5, 1.7)
    h = c @ P[:, :3].T.astype(np.float64) + P[:, 3]
    u, v = h[..., 0] / h[..., 2], h[..., 1] / h[..., 2]
    box = np.stack([u.min(-1), v.min(-1), u.max(-1) - u.min(-1), v.max(-1) - v.min(-1)], axis=-1)
    mask = rng.random((B, M_, Tc)) < keep
    sensor = xy + rng.normal(0, noise_m, xy.shape)
    return (np.where(mask[..., None], sensor, 0.0).astype(np.float32),
            np.where(mask[..., None], box, 0.0).astype(np.float32), mask)


def _with_history(inputs: Inputs, history) -> Inputs:
    s, b, m = history
    return replace(inputs, calib_sensor=s, calib_box=b, calib_mask=m)


@pytest.fixture(scope="module")
def noisy(tmp_path_factory: pytest.TempPathFactory):
    """Train and test windows of the hand-built dataset (f = 500 px, 5 m, 15 deg) with 0.5 m
    sensor noise: 4 windows each."""
    ds = read_dataset(synthetic_dataset(tmp_path_factory.mktemp("calib") / "noisy", n_frames=60, noise_m=0.5, seed=3))
    return tuple(build_windows(ds, s, SPEC, seed=0) for s in ("train", "test"))


def test_without_history_the_model_is_unchanged(noisy) -> None:
    train, test = noisy
    assert train.inputs.calib_sensor is None and test.inputs.calib_sensor is None
    model = CalibratedPinhole(calib_windows=4)
    model.fit(train)
    pred = model.predict(test.inputs)
    # Recorded with the model as it was before the -calib track (same data, same windows).
    assert model.focal_px == pytest.approx(458.19562956626373, rel=1e-6)
    assert model.height_m == pytest.approx(4.621193169358719, rel=1e-6)
    assert model.pitch_rad == pytest.approx(0.2527173084672175, rel=1e-6)
    assert model.pitch_weight == pytest.approx(621.7072961673939, rel=1e-6)
    assert pred.denoised_box.sum() == pytest.approx(119359.92427564907, rel=1e-7)
    assert pred.future_box.sum() == pytest.approx(59260.37177513777, rel=1e-7)
    # A history in which no sample is visible gives no pair: the same prediction.
    s, b, m = _history(test.inputs, test.truth.camera_P[0, 0])
    empty = model.predict(_with_history(test.inputs, (s, b, np.zeros_like(m))))
    np.testing.assert_array_equal(empty.denoised_box, pred.denoised_box)
    np.testing.assert_array_equal(empty.future_box, pred.future_box)


def test_the_history_joins_the_context_pairs_and_improves_the_camera(noisy) -> None:
    train, test = noisy
    model = CalibratedPinhole(calib_windows=4)
    model.fit(train)
    P = test.truth.camera_P[0, 0]
    # Make the context poor: only its first 2 agents, on the first 3 frames.
    mask = test.inputs.context_mask.copy()
    mask[:, 2:] = False
    box = test.inputs.context_box.copy()
    box[:, :, 3:] = box[:, :, 2:3]
    sensor = test.inputs.context_sensor.copy()
    sensor[:, :, 3:] = sensor[:, :, 2:3]
    poor = replace(test.inputs, context_mask=mask, context_box=box, context_sensor=sensor)
    alone = validate_prediction(model.predict(poor), poor, "t")
    hist = _history(poor, P)
    calibrated = validate_prediction(model.predict(_with_history(poor, hist)), poor, "t")
    err = {k: M.ade(p.future_box, test.truth.box_future).mean() for k, p in (("alone", alone), ("calib", calibrated))}
    assert err["calib"] < 0.5 * err["alone"], err
    # Only the visible samples count: garbage behind calib_mask changes nothing ...
    s, b, m = (a.copy() for a in hist)
    s[~m] = 1e6
    b[~m] = np.nan
    again = model.predict(_with_history(poor, (s, b, m)))
    np.testing.assert_array_equal(again.future_box, calibrated.future_box)
    # ... while the visible ones are used: a history seen by another camera (shifted 150 px) moves the fit.
    shifted = b.copy()
    shifted[..., 0] += 150.0
    other = model.predict(_with_history(poor, (s, shifted, m)))
    assert np.abs(other.future_box - calibrated.future_box).max() > 20.0


def test_fit_uses_the_training_windows_history(noisy) -> None:
    train, _ = noisy
    # Training windows whose context says little (2 agents), with a long history from the true camera.
    mask = train.inputs.context_mask.copy()
    mask[:, 2:] = False
    poor = replace(train.inputs, context_mask=mask)
    hist = _history(poor, train.truth.camera_P[0, 0], Tc=30, noise_m=0.2, seed=1)
    with_hist = CalibratedPinhole(calib_windows=4)
    with_hist.fit(replace(train, inputs=_with_history(poor, hist)))
    without = CalibratedPinhole(calib_windows=4)
    without.fit(replace(train, inputs=poor))
    # The hand-built camera: f = 500 px, 5 m above the ground.
    assert abs(with_hist.focal_px - 500.0) < abs(without.focal_px - 500.0)
    assert with_hist.focal_px == pytest.approx(500.0, rel=0.05)
    assert with_hist.height_m == pytest.approx(5.0, rel=0.05)


def test_every_opencv_solve_runs_on_the_baseline_kernels(noisy, monkeypatch: pytest.MonkeyPatch) -> None:
    """OpenCV's CPU-dispatched kernels moved CalibratedPinhole's records between machines (one
    test scene by 29% on masked-v3; here the scene that differs moved with
    ``OPENCV_CPU_DISABLE=AVX,AVX2,FMA3``): every cv2 call of its fit and predict (and of the
    homography models') runs with the optimised paths off (``cv2.useOptimized()`` False), and
    the flag is as it was afterwards."""
    import cv2

    seen: list[tuple[str, bool]] = []
    for name in ("solvePnP", "projectPoints", "Rodrigues", "findHomography"):
        real = getattr(cv2, name)

        def spy(*a, _real=real, _name=name, **k):
            seen.append((_name, cv2.useOptimized()))
            return _real(*a, **k)

        monkeypatch.setattr(cv2, name, spy)
    before = cv2.useOptimized()
    train, test = noisy
    model = CalibratedPinhole()
    model.fit(train)
    model.predict(test.inputs)
    from oostraj_bench.baselines.geometric import HomographyCV

    HomographyCV().predict(test.inputs)
    assert {n for n, _ in seen} >= {"solvePnP", "projectPoints", "Rodrigues"}
    assert not [n for n, optimised in seen if optimised], seen
    assert cv2.useOptimized() == before
