"""The exact float grid (``[task] float_grid_exact``): a simulator's exact decimal on a tie of the
grid rounds alike whichever side of it an ulp puts it, and boxes are projected in a fixed order of
operations from the camera as stored."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from oostraj_bench.data.float_grid import TIE_BAND, round_exact, round_to
from oostraj_bench.geometry.camera import look_rotation, project_boxes, to_camera
from oostraj_bench.infra.errors import ConfigError
from oostraj_bench.generators.task_config import parse_config

from conftest import TINY_CONFIG


def _ulps(v: float, k: int = 3) -> np.ndarray:
    """``v`` and its ``k`` neighbouring doubles on either side."""
    out = [v]
    lo = hi = v
    for _ in range(k):
        lo, hi = np.nextafter(lo, -np.inf), np.nextafter(hi, np.inf)
        out += [lo, hi]
    return np.array(out)


@pytest.mark.parametrize("tie, even", [(0.0425, 0.042), (0.0435, 0.044), (-35.4125, -35.412), (812.0005, 812.0)])
def test_a_value_within_ulps_of_a_tie_rounds_to_the_even_step_on_both_sides(tie: float, even: float) -> None:
    near = _ulps(tie)
    assert len(np.unique(round_to(near, "m"))) == 2           # the plain grid: the ulp decides the side
    assert np.all(round_exact(near, "m") == even)


def test_away_from_ties_the_exact_grid_is_the_plain_one() -> None:
    rng = np.random.default_rng(3)
    v = np.concatenate([rng.uniform(-3000, 3000, 20000), rng.normal(0, 0.01, 2000)])
    scaled = v * 1000.0
    away = np.abs(scaled - np.floor(scaled) - 0.5) > 2 * TIE_BAND
    assert away.mean() > 0.99
    assert np.array_equal(round_exact(v[away], "m"), round_to(v[away], "m"))
    for unit in ("px", "rad", "s"):
        w = v[away] / 7.0
        sw = w * float({"px": 100, "rad": 100_000, "s": 10_000}[unit])
        ok = np.abs(sw - np.floor(sw) - 0.5) > 2 * TIE_BAND
        assert np.array_equal(round_exact(w[ok], unit), round_to(w[ok], unit))


def test_the_exact_grid_keeps_nan_and_writes_no_negative_zero() -> None:
    out = round_exact(np.array([np.nan, -0.0, -0.0004, 0.0004]), "m")
    assert np.isnan(out[0]) and np.all(out[1:] == 0.0) and not np.signbit(out[1:]).any()


def _camera(yaw: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    R = look_rotation(yaw, np.radians(12.0), np.radians(1.5))
    centre = np.array([3.0, -4.0, 6.0])
    K = np.array([[528.37, 0.0, 640.0], [0.0, 527.93, 360.0], [0.0, 0.0, 1.0]])
    return K, R, -R @ centre


def test_the_fixed_order_projection_is_the_projection_in_written_order() -> None:
    rng = np.random.default_rng(0)
    K, R, t = _camera(0.7)
    pts = rng.uniform(-40, 40, (50, 8, 3))
    cam = to_camera(pts, R, t, fixed_order=True)
    by_hand = np.stack([((R[k, 0] * pts[..., 0] + R[k, 1] * pts[..., 1]) + R[k, 2] * pts[..., 2]) + t[k]
                        for k in range(3)], -1)
    assert np.array_equal(cam, by_hand)
    np.testing.assert_allclose(cam, to_camera(pts, R, t), rtol=0, atol=1e-11)
    # one camera per row: (M, 3, 3) with points (M, 3) and (M, P, 3)
    Rs = np.stack([_camera(a)[1] for a in np.linspace(-3, 3, 50)])
    ts = rng.normal(0, 5, (50, 3))
    for p in (pts[:, 0], pts):
        np.testing.assert_allclose(to_camera(p, Rs, ts, fixed_order=True), to_camera(p, Rs, ts), rtol=0, atol=1e-11)
    box, depth = project_boxes(pts + np.array([0.0, 60.0, 0.0]), K, R, t, fixed_order=True)
    ref, ref_depth = project_boxes(pts + np.array([0.0, 60.0, 0.0]), K, R, t)
    np.testing.assert_allclose(box, ref, rtol=1e-9, equal_nan=True)


def test_the_exact_grid_without_the_grid_is_refused_naming_the_key() -> None:
    config = copy.deepcopy(TINY_CONFIG)
    config["task"].update(float_grid=False, float_grid_exact=True)
    with pytest.raises(ConfigError, match="task.float_grid_exact"):
        parse_config(config)
