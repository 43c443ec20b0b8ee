"""Visibility: field of view, range, and occlusion by nearer boxes."""

from __future__ import annotations

import numpy as np
import pytest

from oostraj_bench.generators.visibility import occlusion_fraction, visibility
from oostraj_bench.data.visibility_rule import VisibilityConfig
from oostraj_bench.infra.errors import ConfigError


def test_nearer_box_occludes_farther_not_the_reverse() -> None:
    box = np.array([[100.0, 100.0, 50.0, 100.0],    # far, fully behind the near one
                    [90.0, 90.0, 80.0, 130.0],      # near
                    [400.0, 100.0, 50.0, 100.0],    # far, half covered by the next
                    [425.0, 0.0, 100.0, 400.0],     # near
                    [100.0, 100.0, 50.0, 100.0]])   # same place as row 0 but another frame
    depth = np.array([30.0, 10.0, 30.0, 10.0, 30.0])
    frame = np.array([0, 0, 0, 0, 1])
    occ = occlusion_fraction(box, depth, frame, 1280, 720, grid=4)
    np.testing.assert_allclose(occ, [1.0, 0.0, 0.5, 0.0, 0.0])


def test_in_image_range_and_visible() -> None:
    box = np.array([[100.0, 100.0, 20.0, 40.0],     # in view, near
                    [1300.0, 100.0, 20.0, 40.0],    # right of the image
                    [600.0, 300.0, 10.0, 20.0],     # in the image but too far
                    [np.nan] * 4])                  # behind the camera
    depth = np.array([10.0, 10.0, 80.0, np.nan])
    in_img, vis, occ = visibility(box, depth, np.zeros(4, int), 1280, 720, VisibilityConfig(max_range_m=50.0))
    assert in_img.tolist() == [True, False, True, False]
    assert vis.tolist() == [True, False, False, False]
    assert occ[0] == 0.0 and np.isnan(occ[1]) and np.isnan(occ[3])


def test_config_validation() -> None:
    with pytest.raises(ConfigError, match="visibility.max_occlusion"):
        VisibilityConfig(max_occlusion=0.0)
    with pytest.raises(ConfigError, match="visibility.max_range_m"):
        VisibilityConfig(max_range_m=-5.0)
