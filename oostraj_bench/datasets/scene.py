"""What every importer produces: a scene's frame times, its agents' tracks, its camera where known.

Importers read their files into :class:`SceneData` (an :class:`ImportRead` of them); :mod:`~oostraj_bench.datasets.assemble`
turns those into the schema's tables, and :mod:`~oostraj_bench.datasets.splits` cuts them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class AgentTrack:
    """One agent of a scene over the frames where it exists (n of them).

    Attributes:
        agent_id: unique within the scene.
        type: ``pedestrian``, ``vehicle`` or ``cyclist``.
        frames: (n,) frame indices into the scene's frames, increasing.
        sensor: (n, 2) sensor position, linearly resampled to the frames, metres.
        sensor_nearest: (n, 2) the same, nearest-sample resampled.
        box: (n, 4) ``[x_min, y_min, w, h]`` pixels, NaN where unlabelled.
        visible: (n,) bool, what the camera saw.
        occlusion: (n,) occluded fraction in [0, 1], NaN where unknown.
        dims: (length, width, height) metres, NaN where unknown.
        world: (n, 2) true position where known, else None (NaN).
        imu: optional ``imu_*`` columns, each (n,).
    """

    agent_id: str
    type: str
    frames: np.ndarray
    sensor: np.ndarray
    sensor_nearest: np.ndarray
    box: np.ndarray
    visible: np.ndarray
    occlusion: np.ndarray
    dims: tuple[float, float, float] = (np.nan, np.nan, np.nan)
    world: np.ndarray | None = None
    imu: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True)
class StaticCamera:
    """A fixed pinhole camera: ``x_img ~ K (R x_world + t)``, world the scene's frame (metres)."""

    K: np.ndarray      # (3, 3) px
    R: np.ndarray      # (3, 3)
    t: np.ndarray      # (3,) m
    width: int
    height: int


@dataclass
class SceneData:
    """A scene: its frame times (F,) in seconds from the scene's first frame, its agents, and its
    camera where known."""

    scene_id: str
    t: np.ndarray
    agents: list[AgentTrack]
    camera: StaticCamera | None = None


@dataclass
class ImportRead:
    """What an importer's reader gives the import template
    (:func:`oostraj_bench.datasets.registry.run_import`), which owns the rest: the config's
    synthetic noise and split protocol, the tables, the window check and the atomic write.

    Attributes:
        scenes: the scenes read, in a stable order.
        source_version: what version of the source's format was read (``dataset.json``).
        hz: frames per second of the scenes.
        image_size: (width, height) px of the camera images.
        extra: what ``dataset.json`` ``extra`` records of the import (applied, skipped).
        panorama: the image is a 360 deg panorama (box x wraps around).
        splits: the scene ids per split where the source fixes them (the paper's pickles); None:
            the import config's protocol splits them.
    """

    scenes: list[SceneData]
    source_version: str
    hz: float
    image_size: tuple[int, int]
    extra: dict[str, Any] = field(default_factory=dict)
    panorama: bool = False
    splits: dict[str, list[str]] | None = None


def resample_linear(t_src: np.ndarray, v_src: np.ndarray, t_dst: np.ndarray) -> np.ndarray:
    """(M, C) values at ``t_dst`` (M,) by linear interpolation of (K, C) samples at ``t_src`` (K,)."""
    return np.stack([np.interp(t_dst, t_src, v_src[:, c]) for c in range(v_src.shape[1])], axis=1)


def resample_nearest(t_src: np.ndarray, v_src: np.ndarray, t_dst: np.ndarray) -> np.ndarray:
    """(M, C) values of the nearest sample in time (ties to the earlier one)."""
    i = np.clip(np.searchsorted(t_src, t_dst), 1, len(t_src) - 1)
    left = (t_dst - t_src[i - 1]) <= (t_src[i] - t_dst)
    return v_src[np.where(left, i - 1, i)]
