"""Camera rigs for synthetic scenes: a pole-mounted static camera at an intersection, or a camera
mounted on a moving vehicle (ego), facing forward.

The default intrinsics are those of the Vi-Fi dataset's ZED camera (1280x720).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oostraj_bench.camera import Camera, camera_from_pose, intrinsics, look_rotation
from oostraj_bench.config import require
from oostraj_bench.errors import GenerationError

MODES = ("static", "ego")


@dataclass(frozen=True)
class CameraConfig:
    """Intrinsics (px) and mount of the camera; distances in metres, angles in degrees.

    ``static``: a pole stands ``offset_m`` from a seeded junction's centre along one of the four
    diagonals at ``mount_height_m``, looking towards the centre with a seeded yaw jitter of up
    to ``yaw_jitter_deg`` either way. ``ego``: the camera sits ``forward_m`` ahead of a vehicle's
    footprint centre at ``mount_height_m``, along its heading. Both are tilted down by
    ``pitch_deg``.
    """

    mode: str = "static"
    fx: float = 528.365
    fy: float = 527.925
    cx: float = 638.925
    cy: float = 359.28
    width: int = 1280
    height: int = 720
    mount_height_m: float = 6.0
    pitch_deg: float = 12.0
    roll_deg: float = 0.0
    offset_m: float = 14.0
    yaw_jitter_deg: float = 10.0
    forward_m: float = 1.0

    def __post_init__(self) -> None:
        w = "camera"
        require(self.mode in MODES, f"{w}.mode", f"one of {MODES}", self.mode)
        for name in ("fx", "fy"):
            require(getattr(self, name) > 0, f"{w}.{name}", "a focal length > 0 px", getattr(self, name))
        require(self.width > 0 and self.height > 0, f"{w}.width/height", "an image size > 0 px", (self.width, self.height))
        require(self.mount_height_m > 0, f"{w}.mount_height_m", "a height above the ground > 0 m", self.mount_height_m)
        require(self.offset_m >= 0, f"{w}.offset_m", "a distance >= 0 m", self.offset_m)
        require(-90 < self.pitch_deg < 90, f"{w}.pitch_deg", "an angle in (-90, 90) degrees", self.pitch_deg)
        require(0 <= self.yaw_jitter_deg <= 180, f"{w}.yaw_jitter_deg", "an angle in [0, 180] degrees", self.yaw_jitter_deg)

    @property
    def K(self) -> np.ndarray:
        return intrinsics(self.fx, self.fy, self.cx, self.cy)


def place_static_camera(junctions: np.ndarray, cfg: CameraConfig, rng: np.random.Generator) -> Camera:
    """A static camera at a seeded junction of ``junctions`` (J, 2) metres."""
    if len(junctions) == 0:
        raise GenerationError("camera: the network has no junction to mount a camera at")
    centre = np.asarray(junctions[rng.integers(len(junctions))], dtype=np.float64)
    diag = rng.integers(4)
    ang = np.pi / 4 + diag * np.pi / 2
    pos = centre + cfg.offset_m * np.array([np.cos(ang), np.sin(ang)])
    yaw = np.arctan2(centre[1] - pos[1], centre[0] - pos[0]) if cfg.offset_m > 0 else ang + np.pi
    yaw += np.radians(cfg.yaw_jitter_deg) * (2 * rng.random() - 1)
    return camera_from_pose(cfg.K, np.array([pos[0], pos[1], cfg.mount_height_m]), yaw,
                            np.radians(cfg.pitch_deg), np.radians(cfg.roll_deg), cfg.width, cfg.height)


def ego_poses(x: np.ndarray, y: np.ndarray, heading: np.ndarray, cfg: CameraConfig) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame world-to-camera rotations (F, 3, 3) and translations (F, 3) of a vehicle camera.

    ``x, y, heading`` (F,) are the carrier's footprint centre (m) and heading (rad) per frame.
    """
    R = look_rotation(heading, np.radians(cfg.pitch_deg), np.radians(cfg.roll_deg)).reshape(-1, 3, 3)
    pos = np.stack([x + cfg.forward_m * np.cos(heading), y + cfg.forward_m * np.sin(heading),
                    np.full(len(x), cfg.mount_height_m)], axis=-1)
    t = -np.einsum("fij,fj->fi", R, pos)
    return R, t
