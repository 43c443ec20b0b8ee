"""Scoring: headline metrics, strata, curves, and the multi-modal path."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from oostraj_bench.evaluation.protocol import Prediction, validate_prediction
from oostraj_bench.evaluation.scoring import noise_level, score, scored_future
from oostraj_bench.data.storage import read_dataset
from oostraj_bench.data.samples import WindowSpec
from oostraj_bench.data.windows import build_windows

SPEC = WindowSpec(t_obs=20, t_pred=10, stride=10, max_context=3, min_context=2)


def test_perfect_prediction_scores_zero(synth_path: Path) -> None:
    w = build_windows(read_dataset(synth_path), "test", SPEC, seed=0)
    pred = validate_prediction(Prediction(w.truth.box_obs, w.truth.box_future), w.inputs, "t")
    out = score(pred, w.inputs, w.truth, n_boot=50)
    m = out.metrics
    assert m["sum"].mean == 0.0 and m["ade_p"].mean == 0.0 and m["iou_p"].mean == 1.0
    assert out.n_windows == 4 and out.n_scenes == 1
    assert out.curves["future_center_px"] == [0.0] * 10
    assert set(out.strata["reason"]) == {"fov"} and set(out.strata["n_context"]) == {"3"}


def test_multimodal_scores_the_most_probable_mode_and_min_over_modes(synth_path: Path) -> None:
    w = build_windows(read_dataset(synth_path), "test", SPEC, seed=0)
    true = w.truth.box_future.astype(np.float64)
    off = true.copy()
    off[..., 0] += 100.0
    modes = np.stack([off, true, off], axis=1)                      # mode 1 is exact
    prob = np.tile([0.5, 0.2, 0.3], (len(w), 1))                    # but mode 0 is most probable
    pred = validate_prediction(Prediction(w.truth.box_obs, modes, prob), w.inputs, "t")
    np.testing.assert_array_equal(scored_future(pred), off)
    m = score(pred, w.inputs, w.truth, n_boot=20).metrics
    assert m["min_ade_k"].mean == 0.0 and m["miss_rate"].mean == 0.0
    assert abs(m["ade_p"].mean - 100.0) < 1e-6


def test_noise_levels() -> None:
    assert noise_level(np.array([0.5, 3.0, 9.0, np.nan])).tolist() == ["<2m", "2-4m", ">=4m", "unknown"]


def test_oracle_is_near_exact_without_noise_and_beats_the_baselines(synth_path: Path, tiny_dataset: Path) -> None:
    from oostraj_bench.evaluation.harness import evaluate, evaluate_reference
    from oostraj_bench.evaluation.task_data import load_task
    from oostraj_bench.evaluation.reference import reference_predict
    from oostraj_bench.evaluation import metrics as M
    from oostraj_bench.geometry.noise import GpsNoiseConfig

    w = build_windows(read_dataset(synth_path), "test", SPEC, seed=0)
    pred = validate_prediction(reference_predict(w.inputs, w.truth, GpsNoiseConfig(sigma_white_m=0.1, sigma_bias_m=0.0,
                                                                                 rate_hz=10.0), {"pedestrian": 0.01}), w.inputs, "o")
    assert M.ade(pred.denoised_box, w.truth.box_obs).max() < 3.0
    assert M.ade(pred.future_box, w.truth.box_future).max() < 3.0
    task = load_task("tiny-test", data=tiny_dataset, progress=False)
    oracle = evaluate_reference(task, n_boot=20)
    assert oracle.reference and oracle.name.startswith("True-camera reference")
    # The tiny task's single test scene has its targets a few metres from the pole, where GPS
    # error dominates; the oracle still beats a camera estimated per window.
    base = evaluate(task, "baselines.geometric:HomographyCV", n_boot=20)
    assert oracle.score.metrics["sum"].mean < base.score.metrics["sum"].mean
