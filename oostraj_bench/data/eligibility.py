"""Eligibility: which agents may be a window's target or context, and why a target is out of sight.

An eligible target exists for the whole window, stays in front of the camera with its box centre
inside the extended image plane (x in [-width, 2 width], y in [-height, 2 height] px) (and, where ``max_box_scale`` > 0,
its box no larger than that many images; where ``max_target_range_m`` > 0, within that range of
the camera at the last observed frame) and, under the ``out-of-sight`` protocol, is not visible in
any observation frame; under ``masked`` it is visible throughout the observation. Context agents
are visible (both modalities) throughout the observation.
"""

from __future__ import annotations

import numpy as np

from oostraj_bench.data.dense import DenseScene
from oostraj_bench.data.samples import WindowSpec
from oostraj_bench.geometry.camera import box_centers
from oostraj_bench.infra.errors import DataError


def window_all(mask: np.ndarray, starts: np.ndarray, length: int) -> np.ndarray:
    """(A, S) True where ``mask`` (A, F) holds on every frame of ``[s, s + length)``."""
    cs = np.concatenate([np.zeros((mask.shape[0], 1), np.int32), np.cumsum(mask, axis=1, dtype=np.int32)], axis=1)
    return (cs[:, starts + length] - cs[:, starts]) == length


def window_none(mask: np.ndarray, starts: np.ndarray, length: int) -> np.ndarray:
    return window_all(~mask, starts, length)


def in_range(sc: DenseScene, centres: np.ndarray, ends: np.ndarray, max_range: float) -> np.ndarray:
    """(A, S) whether each agent is within ``max_range`` m (on the ground) of the camera centre
    ``centres`` (F, 3) on the frames ``ends`` (S,)."""
    d = sc.world[:, ends, :].astype(np.float64) - centres[None, ends, :2]
    with np.errstate(invalid="ignore"):
        return np.hypot(d[..., 0], d[..., 1]) <= max_range


def eligibility(sc: DenseScene, spec: WindowSpec, width: int, height: int, starts: np.ndarray,
                 centres: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(eligible, ctx_ok)``, each (A, S) bool over the agents and the start frames ``starts``:
    may the agent be a window's target, may it be a context agent. ``centres`` (F, 3): the camera
    centre per frame, needed where ``spec.max_target_range_m`` > 0."""
    T, L = spec.t_obs, spec.t_obs + spec.t_pred
    centre = box_centers(sc.box)
    with np.errstate(invalid="ignore"):
        plane = (
            np.isfinite(sc.box).all(axis=-1)
            & (centre[..., 0] >= -width) & (centre[..., 0] <= 2 * width)
            & (centre[..., 1] >= -height) & (centre[..., 1] <= 2 * height)
        )
    if spec.max_box_scale > 0:
        with np.errstate(invalid="ignore"):
            plane &= (sc.box[..., 2] <= spec.max_box_scale * width) & (sc.box[..., 3] <= spec.max_box_scale * height)
    ctx_ok = window_all(sc.exists & sc.visible & np.isfinite(sc.sensor).all(-1), starts, T)
    eligible = window_all(sc.exists & plane, starts, L)
    # A target reports a sensor track over its observation (an agent without a receiver never is one).
    eligible &= window_all(np.isfinite(sc.sensor).all(-1), starts, T)
    if spec.protocol == "masked":
        eligible &= ctx_ok
    else:
        eligible &= window_none(sc.visible, starts, T)
    if spec.max_target_range_m > 0:
        if centres is None:
            raise DataError(f"windows.max_target_range_m: scene {sc.scene_id!r} has no known camera to measure "
                            "a target's range from (set it to 0 for this dataset)")
        eligible &= in_range(sc, centres, starts + T - 1, spec.max_target_range_m)
    return eligible, ctx_ok


def reasons_of(sc: DenseScene, target: np.ndarray, s: np.ndarray, t_obs: int, max_occlusion: float) -> np.ndarray:
    """(B,) why each target is out of sight over its observation: the reason of most frames
    (``fov`` wins ties; the buildings' share of the occlusion decides: they hide at least half
    of what is hidden)."""
    fr = s[:, None] + np.arange(t_obs)[None, :]
    inimg = sc.in_image[target[:, None], fr]
    occ = np.nan_to_num(sc.occlusion[target[:, None], fr], nan=0.0)
    hidden = inimg & (occ >= max_occlusion)
    by_building = np.zeros_like(hidden)
    if sc.occlusion_building is not None:
        bld = np.nan_to_num(sc.occlusion_building[target[:, None], fr], nan=0.0)
        by_building = hidden & (bld >= 0.5 * occ)
    names = np.array(["fov", "occlusion", "building", "range"], dtype=object)
    counts = np.stack([(~inimg).sum(1), (hidden & ~by_building).sum(1), by_building.sum(1),
                       (inimg & (occ < max_occlusion)).sum(1)], axis=1)
    return names[np.argmax(2 * counts + np.array([1, 0, 0, 0]), axis=1)]
