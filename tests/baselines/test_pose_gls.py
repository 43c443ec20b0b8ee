"""The GLS pose solver (baselines.pose_gls): exact on clean points, better than independent least
squares where the GPS bias drifts, blind to missing points, and the covariance learned by lag."""

from __future__ import annotations

import math

import numpy as np
import pytest

from oostraj_bench.baselines.pose_gls import MISSING_VAR, LagCovariance, PointGroup, gls_pose, lag_covariance

N_FRAMES, STEP = 100, 5


def _turn(yaw: float, v: np.ndarray) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def _gauss_markov(rng: np.random.Generator, shape: tuple[int, ...], sigma: float, tau_frames: float) -> np.ndarray:
    """A stationary first-order Gauss-Markov process along axis 1 of ``shape`` (..., T, 2)."""
    phi = math.exp(-1.0 / tau_frames)
    out = np.empty(shape)
    out[:, 0] = rng.normal(0.0, sigma, out[:, 0].shape)
    for k in range(1, shape[1]):
        out[:, k] = phi * out[:, k - 1] + math.sqrt(1 - phi * phi) * rng.normal(0.0, sigma, out[:, k].shape)
    return out


def test_the_covariance_by_lag_is_the_processes() -> None:
    rng = np.random.default_rng(0)
    err = _gauss_markov(rng, (4000, N_FRAMES, 2), 1.5, 300.0) + rng.normal(0.0, 0.8, (4000, N_FRAMES, 2))
    cov = lag_covariance(err)
    assert cov[0] == pytest.approx(1.5 ** 2 + 0.8 ** 2, rel=0.05)
    for lag in (1, 20, 99):
        assert cov[lag] == pytest.approx(1.5 ** 2 * math.exp(-lag / 300.0), rel=0.08)
    fitted = LagCovariance.fit(cov, 10)
    assert fitted.at(np.array([0]))[0] == cov[0]                      # measured lags from the table
    assert fitted.at(np.array([300]))[0] == pytest.approx(1.5 ** 2 * math.exp(-1.0), rel=0.15)   # the tail


def _scene(rng: np.random.Generator, B: int, A: int, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Walkers (B, A, n, 2): their places in the camera's frame and in the world (no noise)."""
    start = rng.uniform([10.0, -15.0], [40.0, 15.0], (B, A, 1, 2))
    vel = rng.normal(0.0, 1.2, (B, A, 1, 2))
    t = (np.arange(0, N_FRAMES, STEP) * 0.1)[None, None, :, None]
    local = start + vel * t
    world = np.stack([_turn(p[2], local[b]) + p[:2] for b, p in enumerate(pose)])
    return local, world


def test_clean_points_give_the_pose_exactly() -> None:
    rng = np.random.default_rng(1)
    pose = np.column_stack([rng.uniform(-50, 50, (6, 2)), rng.uniform(-3, 3, 6)])
    local, world = _scene(rng, 6, 4, pose)
    cov = LagCovariance(tuple(np.full(N_FRAMES, 1.0) * np.exp(-np.arange(N_FRAMES) / 50.0) + np.r_[0.5, np.zeros(N_FRAMES - 1)]),
                        0.0, -0.02)
    start = pose + np.array([2.0, -1.5, math.radians(8.0)])
    got = gls_pose([PointGroup(local, world, np.full(local.shape[:-1], 0.01), np.arange(0, N_FRAMES, STEP))], start, cov, 6)
    np.testing.assert_allclose(got, pose, atol=1e-6)


def test_a_drifting_bias_is_not_read_as_motion() -> None:
    """GPS errors that drift over the window: with their covariance the heading is found better
    than by least squares that takes every point as independent."""
    rng = np.random.default_rng(2)
    B, A = 300, 3
    pose = np.column_stack([np.zeros((B, 2)), rng.uniform(-np.pi, np.pi, B)])
    local, world = _scene(rng, B, A, pose)
    n = local.shape[2]
    drift = _gauss_markov(rng, (B * A, N_FRAMES, 2), 1.5, 150.0)[:, ::STEP].reshape(B, A, n, 2)
    noisy = world + drift + rng.normal(0.0, 0.3, world.shape)
    frames = np.arange(0, N_FRAMES, STEP)
    lags = np.arange(N_FRAMES)
    true_cov = LagCovariance(tuple(1.5 ** 2 * np.exp(-lags / 150.0) + 0.09 * (lags == 0)), 0.0, -1 / 150.0)
    white = LagCovariance(tuple(1.0 * (lags == 0) + 1e-9), math.log(1e-9), 0.0)
    group = PointGroup(local, noisy, np.full(local.shape[:-1], 1e-4), frames)
    err = {}
    for name, cov in (("gls", true_cov), ("independent", white)):
        got = gls_pose([group], pose, cov, 4)
        err[name] = np.degrees(np.abs(np.angle(np.exp(1j * (got[:, 2] - pose[:, 2])))))
    assert np.median(err["gls"]) < 0.85 * np.median(err["independent"]), {k: np.median(v) for k, v in err.items()}


def test_missing_points_weigh_nothing_and_a_window_without_a_start_keeps_none() -> None:
    rng = np.random.default_rng(3)
    pose = np.array([[5.0, -2.0, 0.7], [1.0, 1.0, -0.3]])
    local, world = _scene(rng, 2, 3, pose)
    world = world + rng.normal(0.0, 0.5, world.shape)
    var = np.full(local.shape[:-1], 0.04)
    frames = np.arange(0, N_FRAMES, STEP)
    cov = LagCovariance(tuple(np.r_[1.0, np.full(N_FRAMES - 1, 0.5)]), math.log(0.5), 0.0)
    base = gls_pose([PointGroup(local, world, var, frames)], pose, cov)
    junk_world = world.copy()
    junk_world[0, 1, 3:7] = 1e4                  # garbage where the points are missing
    junk_var = var.copy()
    junk_var[0, 1, 3:7] = MISSING_VAR
    with_junk = gls_pose([PointGroup(local, junk_world, junk_var, frames)], pose, cov)
    clean = gls_pose([PointGroup(local, world, junk_var, frames)], pose, cov)
    np.testing.assert_allclose(with_junk, clean, atol=1e-4)
    assert np.abs(with_junk - base).max() < 0.5   # four points fewer: nearly the same pose
    start = pose.copy()
    start[1] = np.nan                             # the alignment found nothing: nor does the refinement
    got = gls_pose([PointGroup(local, world, var, frames)], start, cov)
    assert np.isnan(got[1]).all() and np.allclose(got[0], base[0])
