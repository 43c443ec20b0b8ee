"""Metrics: the paper's definitions by hand, the honest companions, and the bootstrap."""

from __future__ import annotations

import numpy as np
import pytest

from oostraj_bench import metrics as M
from oostraj_bench.bootstrap import cluster_bootstrap


def test_paper_mse_is_mean_squared_pixel_error_over_2048() -> None:
    rng = np.random.default_rng(0)
    true = rng.uniform(0, 1000, (5, 100, 4))
    pred = true + rng.normal(0, 20, true.shape)
    # The released code: divide by 2048, MSE over all values, multiply by 2048.
    ref = np.mean(((pred / 2048) - (true / 2048)) ** 2, axis=(1, 2)) * 2048
    np.testing.assert_allclose(M.paper_mse(pred, true), ref, rtol=1e-12)
    np.testing.assert_allclose(M.paper_mse(pred, true), np.mean((pred - true) ** 2, axis=(1, 2)) / 2048, rtol=1e-12)


def test_mse_p_is_over_the_concatenated_200_steps_and_sum_adds() -> None:
    box_obs = np.zeros((2, 100, 4))
    box_fut = np.zeros((2, 100, 4))
    den = np.full_like(box_obs, 2048.0 ** 0.5 * 2)   # squared error 4 * 2048 on every value
    fut = np.zeros_like(box_fut)
    np.testing.assert_allclose(M.mse_d(den, box_obs), [4.0, 4.0])
    np.testing.assert_allclose(M.mse_p(den, fut, box_obs, box_fut), [2.0, 2.0])  # half the steps are off
    np.testing.assert_allclose(M.mse_p_future(fut, box_fut), [0.0, 0.0])


def test_centre_errors_ade_fde() -> None:
    true = np.zeros((1, 3, 4))
    true[..., 2:] = 10
    pred = true.copy()
    pred[0, :, 0] += [3, 0, 6]
    pred[0, :, 1] += [4, 0, 8]
    np.testing.assert_allclose(M.center_errors(pred, true), [[5, 0, 10]])
    np.testing.assert_allclose(M.ade(pred, true), [5.0])
    np.testing.assert_allclose(M.fde(pred, true), [10.0])
    np.testing.assert_allclose(M.horizon_curve(pred, true), [5, 0, 10])


def test_iou_cases() -> None:
    a = np.array([0.0, 0.0, 10.0, 10.0])
    np.testing.assert_allclose(M.iou(a, a), 1.0)
    np.testing.assert_allclose(M.iou(a, np.array([5.0, 0.0, 10.0, 10.0])), 50 / 150)
    np.testing.assert_allclose(M.iou(a, np.array([20.0, 0.0, 10.0, 10.0])), 0.0)
    np.testing.assert_allclose(M.iou(a, np.array([0.0, 0.0, 0.0, 0.0])), 0.0)


def test_multimodal_min_and_miss() -> None:
    true = np.zeros((2, 4, 4))
    modes = np.zeros((2, 3, 4, 4))
    modes[:, 0, :, 0] = 100.0
    modes[:, 1, :, 0] = 10.0
    modes[1, 1, :, 0] = 90.0
    modes[:, 2, :, 0] = 50.0
    np.testing.assert_allclose(M.min_ade_k(modes, true), [10.0, 50.0])
    np.testing.assert_allclose(M.min_fde_k(modes, true), [10.0, 50.0])
    np.testing.assert_allclose(M.miss_rate(modes, true, 20.0), [0.0, 1.0])
    assert M.best_mode(np.array([[0.1, 0.7, 0.2]]), 1).tolist() == [1]


def test_world_ade() -> None:
    np.testing.assert_allclose(M.world_ade(np.ones((1, 5, 2)) * [3, 4], np.zeros((1, 5, 2))), [5.0])


def test_bootstrap_is_seeded_covers_the_mean_and_widens_with_clustering() -> None:
    rng = np.random.default_rng(0)
    scene_effect = rng.normal(0, 5, 30)
    clusters = np.repeat(np.arange(30), 40)
    values = 10 + scene_effect[clusters] + rng.normal(0, 1, len(clusters))
    (e1,) = cluster_bootstrap(values, clusters, n_boot=500, seed=1)
    (e2,) = cluster_bootstrap(values, clusters, n_boot=500, seed=1)
    assert e1 == e2
    assert e1.lo < values.mean() < e1.hi and e1.mean == pytest.approx(values.mean())
    assert e1.n_windows == 1200 and e1.n_scenes == 30
    (naive,) = cluster_bootstrap(values, np.arange(len(values)), n_boot=500, seed=1)
    assert (e1.hi - e1.lo) > 3 * (naive.hi - naive.lo), "windows of one scene are correlated"


def test_bootstrap_drops_nan_per_metric() -> None:
    v = np.array([[1.0, np.nan], [3.0, 2.0]])
    a, b = cluster_bootstrap(v, np.array(["s0", "s1"]), n_boot=50)
    assert a.mean == 2.0 and a.n_windows == 2 and b.mean == 2.0 and b.n_windows == 1
