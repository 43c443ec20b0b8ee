"""The pose GLS with a GPS error shared by a window's agents (baselines.pose_gls.gls_pose_shared):
the Woodbury solve equals the dense joint one, a shared drift no longer turns the heading, nothing
shared is plain GLS, and the shared covariance is learned between agents, not within one."""

from __future__ import annotations

import math

import numpy as np
import pytest

from oostraj_bench.baselines.pose_gls import (LagCovariance, PointGroup, gls_pose, gls_pose_shared, nearest_psd, rotate,
                                               shared_chi2, shared_lag_covariance, shared_pose_covariance)

from tests.baselines.test_pose_gls import N_FRAMES, STEP, _gauss_markov, _scene

LAGS = np.arange(400)


def _cov(table: np.ndarray) -> LagCovariance:
    return LagCovariance(tuple(float(v) for v in table), -30.0, 0.0)


OWN = _cov(0.8 * np.exp(-LAGS / 40.0) + 0.3 * (LAGS == 0))
SHARED = _cov(4.0 * np.exp(-LAGS / 200.0))


def _dense_pose(groups: list[PointGroup], start: np.ndarray, own: LagCovariance, shared: LagCovariance,
                shared_matrix=None) -> np.ndarray:
    """One Gauss-Newton step of the joint GLS with the whole (points x points) covariance written
    out; the shared part ``shared.at(lag)``, or ``shared_matrix(frames)`` (P, P) where given."""
    out = []
    for b in range(len(start)):
        loc = np.concatenate([g.local[b].reshape(-1, 2) for g in groups])
        wor = np.concatenate([g.world[b].reshape(-1, 2) for g in groups])
        var = np.concatenate([g.var[b].reshape(-1) for g in groups])
        fr = np.concatenate([np.tile(g.frames, g.local.shape[1]) for g in groups])
        ag = np.concatenate([k * 100 + np.repeat(np.arange(g.local.shape[1]), len(g.frames)) for k, g in enumerate(groups)])
        lag = fr[:, None] - fr[None, :]
        sh = shared.at(lag) if shared_matrix is None else shared_matrix(fr)
        S = sh + (ag[:, None] == ag[None, :]) * own.at(lag) + np.diag(var)
        yaw = start[b, 2]
        t = rotate(np.array([yaw]), loc[None])[0]
        # rows: x residual, y residual for every point; unknowns (x, y, dyaw)
        J = np.zeros((len(loc), 2, 3))
        J[:, 0, 0] = J[:, 1, 1] = 1.0
        J[:, 0, 2], J[:, 1, 2] = -t[:, 1], t[:, 0]
        r = wor - t
        Si = np.linalg.inv(S)
        A = sum(np.einsum("pi,pq,qj->ij", J[:, k], Si, J[:, k]) for k in range(2))
        rhs = sum(np.einsum("pi,pq,q->i", J[:, k], Si, r[:, k]) for k in range(2))
        sol = np.linalg.solve(A, rhs)
        out.append([sol[0], sol[1], yaw + sol[2]])
    return np.array(out)


def _two_groups(rng: np.random.Generator, B: int) -> tuple[list[PointGroup], np.ndarray]:
    pose = np.column_stack([rng.uniform(-20, 20, (B, 2)), rng.uniform(-np.pi, np.pi, B)])
    local, world = _scene(rng, B, 3, pose)
    frames = np.arange(0, N_FRAMES, STEP)
    world = world + rng.normal(0.0, 1.0, world.shape)
    cal_local, cal_world = _scene(rng, B, 2, pose)
    cal_world = cal_world[:, :, :8] + rng.normal(0.0, 1.0, cal_world[:, :, :8].shape)
    var = rng.uniform(0.01, 0.2, local.shape[:-1])
    var[0, 1, 4:9] = 1e8                                      # missing points
    groups = [PointGroup(local, world, var, frames),
              PointGroup(cal_local[:, :, :8], cal_world, np.full(cal_world.shape[:-1], 0.05), (np.arange(8) - 8) * 25)]
    return groups, pose


def test_the_woodbury_solve_is_the_dense_joint_solve() -> None:
    rng = np.random.default_rng(10)
    groups, pose = _two_groups(rng, 4)
    start = pose + np.array([1.0, -2.0, math.radians(5.0)])
    got = gls_pose_shared(groups, start, OWN, SHARED, iterations=1)
    np.testing.assert_allclose(got, _dense_pose(groups, start, OWN, SHARED), atol=1e-8)


def test_nothing_shared_is_plain_gls() -> None:
    rng = np.random.default_rng(11)
    groups, pose = _two_groups(rng, 5)
    start = pose + np.array([0.5, 0.5, math.radians(3.0)])
    none = _cov(np.zeros(len(LAGS)))
    np.testing.assert_allclose(gls_pose_shared(groups, start, OWN, none, 3), gls_pose(groups, start, OWN, 3), atol=1e-9)


def test_a_drift_every_agent_shares_does_not_turn_the_heading() -> None:
    """The agents' GPS drifts together (a scene's error field) and a little on its own: modelled as
    shared, the heading is found far better than by GLS that gives each agent the whole error."""
    rng = np.random.default_rng(12)
    B, A = 300, 3
    pose = np.column_stack([np.zeros((B, 2)), rng.uniform(-np.pi, np.pi, B)])
    local, world = _scene(rng, B, A, pose)
    n = local.shape[2]
    common = _gauss_markov(rng, (B, N_FRAMES, 2), 2.0, 200.0)[:, ::STEP][:, None]      # (B, 1, n, 2)
    own = _gauss_markov(rng, (B * A, N_FRAMES, 2), 0.9, 40.0)[:, ::STEP].reshape(B, A, n, 2)
    noisy = world + common + own + rng.normal(0.0, 0.3, world.shape)
    group = PointGroup(local, noisy, np.full(local.shape[:-1], 0.09), np.arange(0, N_FRAMES, STEP))
    own_cov = _cov(0.81 * np.exp(-LAGS / 40.0))
    shared_cov = _cov(4.0 * np.exp(-LAGS / 200.0))
    total = _cov(np.asarray(own_cov.table) + np.asarray(shared_cov.table))
    err = {}
    for name, got in (("shared", gls_pose_shared([group], pose, own_cov, shared_cov, 4)),
                      ("per-agent", gls_pose([group], pose, total, 4))):
        err[name] = np.degrees(np.abs(np.angle(np.exp(1j * (got[:, 2] - pose[:, 2])))))
    assert np.median(err["shared"]) < 0.6 * np.median(err["per-agent"]), {k: np.median(v) for k, v in err.items()}
    # the model's own heading sd is the error's: |error / sd| has a normal's median (0.674)
    got = gls_pose_shared([group], pose, own_cov, shared_cov, 4)
    sd = np.sqrt(shared_pose_covariance([group], got, own_cov, shared_cov)[:, 2, 2])
    z = np.abs(np.angle(np.exp(1j * (got[:, 2] - pose[:, 2])))) / sd
    assert 0.55 < np.median(z) < 0.8, np.median(z)
    # and the misfit is a chi-square of about two per point where the model holds
    chi2 = shared_chi2([group], got, own_cov, shared_cov)
    assert 0.8 < np.mean(chi2) / (2 * A * n - 3) < 1.2, np.mean(chi2) / (2 * A * n - 3)


def test_the_shared_covariance_is_the_one_between_agents() -> None:
    rng = np.random.default_rng(13)
    B, A, T = 3000, 3, 60
    common = _gauss_markov(rng, (B, T, 2), 1.5, 100.0)[:, None]
    own = rng.normal(0.0, 1.0, (B, A, T, 2))
    ok = rng.random((B, A, T)) > 0.1
    err = common + own
    err[~ok] = 1e3                                            # garbage where missing
    table = shared_lag_covariance(err, ok)
    for lag in (0, 10, 59):
        assert table[lag] == pytest.approx(2.25 * math.exp(-lag / 100.0), rel=0.1)


def test_a_shared_table_that_is_no_covariance_on_the_grid_is_made_one() -> None:
    """A measured shared table (nearly flat, a little noise at its end, a fitted tail) can have
    negative eigenvalues on a window's grid; one error common to many agents then makes the joint
    matrix indefinite, and a residual along its negative direction reads as a negative misfit (on
    calib-v3: chi-square -27830, poses 90 m off). The solver uses the nearest covariance instead:
    the misfit of any residual is >= 0, and the pose is the dense solve's with that covariance."""
    lags = np.arange(100)
    shared = LagCovariance(tuple(5.6 - 0.012 * lags + 0.1 * np.maximum(lags - 90, 0)), math.log(5.6), -0.0022)
    own = LagCovariance(tuple(1.4 + 1.3 * np.exp(-lags / 20.0)), math.log(1.4), -0.001)
    frames = np.arange(0, N_FRAMES, STEP)
    history = frames - frames[-1] - STEP
    grid = np.r_[history, frames]
    assert np.linalg.eigvalsh(shared.at(grid[:, None] - grid[None, :])).min() < -0.5   # the table is no covariance
    rng = np.random.default_rng(15)
    B, A, n = 3, 6, len(frames)
    pose = np.column_stack([rng.uniform(-20, 20, (B, 2)), rng.uniform(-np.pi, np.pi, B)])
    parts = [_scene(rng, B, A, pose) for _ in range(2)]
    # the joint (points x points) matrix of the raw tables and its most negative direction
    fr = np.r_[np.tile(frames, A), np.tile(history, A)]
    ag = np.repeat(np.arange(2 * A), n)
    lag = fr[:, None] - fr[None, :]
    S = shared.at(lag) + (ag[:, None] == ag[None, :]) * own.at(lag) + 0.02 * np.eye(len(fr))
    w, V = np.linalg.eigh(S)
    assert w[0] < 0
    e = (10.0 * V[:, 0]).reshape(2, A, n)
    groups = []
    for k, f in enumerate((frames, history)):
        local, world = parts[k]
        world = world.copy()
        world[..., 0] += e[k][None]                                   # every window: x residual along it
        groups.append(PointGroup(local, world, np.full(local.shape[:-1], 0.02), f))
    chi2 = shared_chi2(groups, pose, own, shared)
    assert (chi2 > 0).all(), chi2
    # the pose is the dense joint solve's on the nearest covariance of the shared table
    near = nearest_psd(shared.at(grid[:, None] - grid[None, :]))
    lookup = {int(a): i for i, a in enumerate(grid)}

    start = pose + np.array([0.5, -0.5, math.radians(2.0)])
    got = gls_pose_shared(groups, start, own, shared, iterations=1)
    want = _dense_pose(groups, start, own, shared, shared_matrix=lambda f: near[np.ix_([lookup[int(x)] for x in f],
                                                                                         [lookup[int(x)] for x in f])])
    np.testing.assert_allclose(got, want, atol=1e-7)
    # a covariance already one is left as it is
    C = SHARED.at(grid[:, None] - grid[None, :])
    assert nearest_psd(C) is C
