"""Camera rigs for synthetic scenes: a pole-mounted static camera at an intersection.

The default intrinsics are those of the Vi-Fi dataset's ZED camera (1280x720).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oostraj_bench.camera import Camera, camera_from_pose, intrinsics
from oostraj_bench.config import require
from oostraj_bench.errors import GenerationError


@dataclass(frozen=True)
class StaticCameraConfig:
    """A pole-mounted camera at a corner of a junction, looking across it.

    Distances in metres, angles in degrees, intrinsics in pixels. The pole stands ``offset_m``
    from the junction centre along one of the four diagonals (seeded choice) at ``mount_height_m``;
    it looks towards the centre, tilted down by ``pitch_deg``, with a seeded yaw jitter of up to
    ``yaw_jitter_deg`` either way.
    """

    fx: float = 528.365
    fy: float = 527.925
    cx: float = 638.925
    cy: float = 359.28
    width: int = 1280
    height: int = 720
    mount_height_m: float = 6.0
    offset_m: float = 14.0
    pitch_deg: float = 12.0
    roll_deg: float = 0.0
    yaw_jitter_deg: float = 10.0

    def __post_init__(self) -> None:
        w = "camera"
        for name in ("fx", "fy"):
            require(getattr(self, name) > 0, f"{w}.{name}", "a focal length > 0 px", getattr(self, name))
        require(self.width > 0 and self.height > 0, f"{w}.width/height", "an image size > 0 px", (self.width, self.height))
        require(self.mount_height_m > 0, f"{w}.mount_height_m", "a height above the ground > 0 m", self.mount_height_m)
        require(self.offset_m >= 0, f"{w}.offset_m", "a distance >= 0 m", self.offset_m)
        require(-90 < self.pitch_deg < 90, f"{w}.pitch_deg", "an angle in (-90, 90) degrees", self.pitch_deg)
        require(0 <= self.yaw_jitter_deg <= 180, f"{w}.yaw_jitter_deg", "an angle in [0, 180] degrees", self.yaw_jitter_deg)


def place_static_camera(junctions: np.ndarray, cfg: StaticCameraConfig, rng: np.random.Generator) -> Camera:
    """A static camera at a seeded junction of ``junctions`` (J, 2) metres."""
    if len(junctions) == 0:
        raise GenerationError("camera: the network has no junction to mount a camera at")
    centre = np.asarray(junctions[rng.integers(len(junctions))], dtype=np.float64)
    diag = rng.integers(4)
    ang = np.pi / 4 + diag * np.pi / 2
    pos = centre + cfg.offset_m * np.array([np.cos(ang), np.sin(ang)])
    yaw = np.arctan2(centre[1] - pos[1], centre[0] - pos[0]) if cfg.offset_m > 0 else ang + np.pi
    yaw += np.radians(cfg.yaw_jitter_deg) * (2 * rng.random() - 1)
    K = intrinsics(cfg.fx, cfg.fy, cfg.cx, cfg.cy)
    return camera_from_pose(K, np.array([pos[0], pos[1], cfg.mount_height_m]), yaw,
                            np.radians(cfg.pitch_deg), np.radians(cfg.roll_deg), cfg.width, cfg.height)
