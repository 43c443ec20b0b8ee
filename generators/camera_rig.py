"""Camera rigs for synthetic scenes: a pole-mounted static camera beside the streets, or a camera
mounted on a moving vehicle (ego), facing forward.

A static pole stands at a corner of a seeded junction (``placement = "junction"``, the v1 tasks),
or anywhere along the sidewalks of the grid's streets (``"continuous"``: a continuous offset along
a street, a continuous distance from its centreline and a yaw jitter), in the street grid's own
frame. Continuous placements can be drawn up front, for all scenes of a task at once, so that
val/test poles keep away from the training ones (:func:`separated_pole`).

The default intrinsics are those of the Vi-Fi dataset's ZED camera (1280x720).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable

import numpy as np

from oostraj_bench.geometry.camera import Camera, camera_from_pose, intrinsics, look_rotation
from oostraj_bench.geometry.camera_separation import is_near
from oostraj_bench.infra.config import require
from oostraj_bench.infra.errors import ConfigError, GenerationError

MODES = ("static", "ego")
PLACEMENTS = ("junction", "continuous", "fixed")

#: Draws of a val/test pole before a placement that keeps away from every training pole is refused.
MAX_DRAWS = 200


@dataclass(frozen=True)
class CameraConfig:
    """Intrinsics (px) and mount of the camera; distances in metres, angles in degrees.

    ``static``, ``placement = "junction"``: a pole stands ``offset_m`` from a seeded junction's
    centre along one of the four diagonals at ``mount_height_m``, looking towards the centre with
    a seeded yaw jitter of up to ``yaw_jitter_deg`` either way. ``placement = "continuous"``: the
    pole stands beside a seeded street of the grid, at a uniform offset along it (clear of the
    junctions by ``lateral_m[1]``), on a seeded side, at a uniform distance in ``lateral_m``
    (min, max) from the street's centreline, looking along the street one way or the other with
    the same yaw jitter. ``placement = "fixed"``: one such pole, drawn once from the task seed,
    sees every scene of the task, train, val and test alike (the paper's regime, Vi-Fi's one
    camera: a fixed-camera task exists to break the distinct-camera rule, so it has no
    separation and no per-scene world transform). ``min_separation_m`` and
    ``min_separation_deg`` (both > 0, continuous placement only): no val/test pole within both of them of a training pole (under the grid's
    quarter turns; redrawn, else refused). ``ego``: the camera sits ``forward_m`` ahead of a
    vehicle's footprint centre at ``mount_height_m``, along its heading. All are tilted down by
    ``pitch_deg``.

    Moving camera only: ``carrier`` names the agent that carries the camera (e.g.
    ``"veh:carrier"``, the SUMO source's dedicated carrier); "" lets the source choose (its own
    carrier, else the vehicle recorded longest that travels farthest). ``ego_inputs``: give models
    the carrier's own signals (noisy GPS and odometry over the observation, its traffic-free plan
    over the future, :mod:`generators.ego_plan`), whose plan accelerates towards the carrier's
    desired speed at ``ego_plan_accel_mps2`` (m/s^2) as on a free road.

    Per-scene rigs: ``mount_height_range_m``, ``pitch_range_deg``, ``roll_range_deg`` and
    ``focal_range_px`` (each ``[min, max]``, or empty for the fixed value above) give every scene
    its own mount height, pitch, roll and focal length ``fx``, drawn uniformly
    (:func:`draw_rig`; ``fy`` keeps the ratio ``fy / fx`` of the config). A range must keep the
    camera above the ground and let the image's bottom row see the ground (not the sky).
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
    placement: str = "junction"
    lateral_m: tuple[float, ...] = (5.5, 9.0)
    min_separation_m: float = 0.0
    min_separation_deg: float = 0.0
    carrier: str = ""
    ego_inputs: bool = False
    ego_plan_accel_mps2: float = 1.5
    mount_height_range_m: tuple[float, ...] = ()
    pitch_range_deg: tuple[float, ...] = ()
    roll_range_deg: tuple[float, ...] = ()
    focal_range_px: tuple[float, ...] = ()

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
        require(self.placement in PLACEMENTS, f"{w}.placement", f"one of {PLACEMENTS}", self.placement)
        require(self.placement == "junction" or self.mode == "static", f"{w}.placement",
                "'junction' unless camera.mode = 'static'", self.placement)
        lat = tuple(self.lateral_m)
        require(len(lat) == 2 and all(np.isfinite(lat)) and 0 < lat[0] <= lat[1], f"{w}.lateral_m",
                "[min, max] distances from the street's centreline with 0 < min <= max metres", list(lat))
        for name in ("min_separation_m", "min_separation_deg"):
            v = getattr(self, name)
            require(np.isfinite(v) and v >= 0, f"{w}.{name}", "a number >= 0", v)
        require(self.min_separation_deg <= 180, f"{w}.min_separation_deg", "an angle in [0, 180] degrees",
                self.min_separation_deg)
        require((self.min_separation_m > 0) == (self.min_separation_deg > 0), f"{w}.min_separation_deg",
                "a value > 0 exactly when min_separation_m > 0 (a pose is near when both gaps are below them)",
                self.min_separation_deg)
        require(not self.separated or self.placement == "continuous", f"{w}.min_separation_m",
                "0 unless camera.placement = 'continuous'", self.min_separation_m)
        require(isinstance(self.carrier, str), f"{w}.carrier", "an agent id (a string)", self.carrier)
        require(not self.carrier or self.mode == "ego", f"{w}.carrier",
                "'' unless camera.mode = 'ego' (a static camera has no carrier)", self.carrier)
        require(isinstance(self.ego_inputs, bool), f"{w}.ego_inputs", "true or false", self.ego_inputs)
        require(not self.ego_inputs or self.mode == "ego", f"{w}.ego_inputs",
                "false unless camera.mode = 'ego' (a static camera never moves: there is no ego to sense)",
                self.ego_inputs)
        self._check_rig_ranges()
        a = self.ego_plan_accel_mps2
        require(isinstance(a, (int, float)) and not isinstance(a, bool) and np.isfinite(a) and 0 < a <= 10,
                f"{w}.ego_plan_accel_mps2", "an acceleration in (0, 10] m/s^2", a)

    def _check_rig_ranges(self) -> None:
        w = "camera"
        bounds = {"mount_height_range_m": (0.0, 100.0, "heights above the ground in (0, 100] m"),
                  "pitch_range_deg": (-89.0, 89.0, "pitches in [-89, 89] degrees"),
                  "roll_range_deg": (-45.0, 45.0, "rolls in [-45, 45] degrees"),
                  "focal_range_px": (1.0, 1e5, "focal lengths in [1, 100000] px")}
        for name, (lo, hi, what) in bounds.items():
            r = tuple(getattr(self, name))
            if not r:
                continue
            ok = (len(r) == 2 and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in r)
                  and all(np.isfinite(r)) and r[0] <= r[1])
            require(ok, f"{w}.{name}", f"[min, max] with min <= max ({what})", list(r))
            if name == "mount_height_range_m":
                require(r[0] > 0, f"{w}.{name}", "heights > 0 m (a camera under or on the ground sees nothing)", list(r))
            require(lo <= r[0] and r[1] <= hi, f"{w}.{name}", what, list(r))
        require(not self.rig_drawn or self.placement != "fixed", f"{w}.placement",
                "no per-scene rig ranges with 'fixed' (one camera sees every scene)", self.placement)
        pitch = self.pitch_range_deg[0] if self.pitch_range_deg else self.pitch_deg
        f_hi = self.focal_range_px[1] * self.fy / self.fx if self.focal_range_px else self.fy
        down = pitch + np.degrees(np.arctan2(self.height - self.cy, f_hi))
        require(down > 0.5, "camera.pitch_range_deg" if self.pitch_range_deg else "camera.pitch_deg",
                f"a pitch whose image's bottom row looks down at the ground (at pitch {pitch:g} deg the bottom row "
                f"looks {-down:.1f} deg above the horizon: the camera sees only sky)", pitch)

    @property
    def rig_drawn(self) -> bool:
        """Whether every scene draws its own rig (any range set)."""
        return bool(self.mount_height_range_m or self.pitch_range_deg or self.roll_range_deg or self.focal_range_px)

    @property
    def separated(self) -> bool:
        """Whether val/test poles must keep ``min_separation_m``/``min_separation_deg`` from training ones."""
        return self.min_separation_m > 0 and self.min_separation_deg > 0

    @property
    def K(self) -> np.ndarray:
        return intrinsics(self.fx, self.fy, self.cx, self.cy)


def draw_rig(cfg: CameraConfig, rng: np.random.Generator) -> tuple[float, float, float, float, float]:
    """One scene's rig ``(mount_height_m, pitch_deg, roll_deg, fx, fy)`` from ``cfg``'s ranges (a
    fixed value where a range is empty; the draws in this order, one uniform each, so that a task's
    rigs do not depend on which ranges another key sets)."""
    u = rng.random(4)

    def pick(r: tuple[float, ...], fixed: float, v: float) -> float:
        return float(r[0] + v * (r[1] - r[0])) if r else float(fixed)

    fx = pick(cfg.focal_range_px, cfg.fx, u[3])
    return (pick(cfg.mount_height_range_m, cfg.mount_height_m, u[0]), pick(cfg.pitch_range_deg, cfg.pitch_deg, u[1]),
            pick(cfg.roll_range_deg, cfg.roll_deg, u[2]), fx, float(fx * cfg.fy / cfg.fx))


def with_rig(cfg: CameraConfig, rig: tuple[float, float, float, float, float] | None) -> CameraConfig:
    """``cfg`` with one scene's drawn rig (:func:`draw_rig`) in place of its fixed mount and focal
    lengths; ``cfg`` itself where ``rig`` is None."""
    if rig is None:
        return cfg
    h, pitch, roll, fx, fy = rig
    return dataclasses.replace(cfg, mount_height_m=h, pitch_deg=pitch, roll_deg=roll, fx=fx, fy=fy,
                               mount_height_range_m=(), pitch_range_deg=(), roll_range_deg=(), focal_range_px=())


def junction_pole(junctions: np.ndarray, cfg: CameraConfig, rng: np.random.Generator) -> np.ndarray:
    """The pose ``(x, y, yaw)`` (3,) (metres, radians) of a pole at a corner of a seeded junction of
    ``junctions`` (J, 2) metres (``placement = "junction"``)."""
    if len(junctions) == 0:
        raise GenerationError("camera: the network has no junction to mount a camera at")
    centre = np.asarray(junctions[rng.integers(len(junctions))], dtype=np.float64)
    diag = rng.integers(4)
    ang = np.pi / 4 + diag * np.pi / 2
    pos = centre + cfg.offset_m * np.array([np.cos(ang), np.sin(ang)])
    yaw = np.arctan2(centre[1] - pos[1], centre[0] - pos[0]) if cfg.offset_m > 0 else ang + np.pi
    yaw += np.radians(cfg.yaw_jitter_deg) * (2 * rng.random() - 1)
    return np.array([pos[0], pos[1], yaw])


def pole_camera(pole: np.ndarray, cfg: CameraConfig) -> Camera:
    """The camera on a pole at pose ``(x, y, yaw)`` (3,), ``mount_height_m`` high, tilted by ``pitch_deg``."""
    return camera_from_pose(cfg.K, np.array([pole[0], pole[1], cfg.mount_height_m]), pole[2],
                            np.radians(cfg.pitch_deg), np.radians(cfg.roll_deg), cfg.width, cfg.height)


def grid_junctions(grid_number: int, grid_length: float) -> np.ndarray:
    """The junctions (J, 2) metres of a SUMO grid of ``grid_number`` x ``grid_number`` junctions
    ``grid_length`` apart, as :func:`generators.sumo_scenario.build_scenario` builds it (outer streets
    of half a block, so the first junction is at half a block from the origin), sorted by x, then y."""
    c = grid_length / 2 + grid_length * np.arange(grid_number)
    return np.stack(np.meshgrid(c, c, indexing="ij"), axis=-1).reshape(-1, 2)


def street_segments(junctions: np.ndarray, spacing: float) -> np.ndarray:
    """The streets (S, 2, 2) between neighbouring junctions (J, 2) of a grid ``spacing`` metres
    apart: both ends of each, in junction order."""
    j = np.asarray(junctions, dtype=np.float64)
    d = j[None, :, :] - j[:, None, :]
    step = np.abs(d).max(axis=-1)
    flat = np.abs(d).min(axis=-1)
    a, b = np.nonzero(np.triu(np.isclose(step, spacing) & np.isclose(flat, 0.0, atol=1e-6), k=1))
    return np.stack([j[a], j[b]], axis=1)


def street_pole(streets: np.ndarray, cfg: CameraConfig, rng: np.random.Generator) -> np.ndarray:
    """A pose ``(x, y, yaw)`` (3,) beside a seeded street of ``streets`` (S, 2, 2) metres
    (``placement = "continuous"``, see :class:`CameraConfig`)."""
    if len(streets) == 0:
        raise ConfigError("camera.placement: 'continuous' needs a grid with streets between junctions")
    a, b = streets[rng.integers(len(streets))]
    length = float(np.hypot(*(b - a)))
    lo, hi = cfg.lateral_m
    if length <= 2 * hi:
        raise ConfigError(f"camera.lateral_m: a pole {hi:g} m from the centreline does not fit beside "
                          f"streets of {length:g} m (it must stay clear of the junctions by as much)")
    along = (b - a) / length
    normal = np.array([-along[1], along[0]])
    offset = rng.uniform(hi, length - hi)
    side = 1.0 if rng.random() < 0.5 else -1.0
    lateral = rng.uniform(lo, hi)
    pos = a + offset * along + side * lateral * normal
    facing = 0.0 if rng.random() < 0.5 else np.pi
    yaw = np.arctan2(along[1], along[0]) + facing + np.radians(cfg.yaw_jitter_deg) * (2 * rng.random() - 1)
    return np.array([pos[0], pos[1], float(np.arctan2(np.sin(yaw), np.cos(yaw)))])


def separated_pole(draw: Callable[[], np.ndarray], training: np.ndarray, cfg: CameraConfig,
                   centre: np.ndarray | None, where: str) -> np.ndarray:
    """The first pose (3,) from ``draw()`` not near any of the ``training`` poses (T, 3).

    Near: within both ``cfg.min_separation_m`` and ``cfg.min_separation_deg`` (under quarter turns
    about ``centre`` when given). At most :data:`MAX_DRAWS` draws, then refused in one line
    naming ``where`` (the scene).
    """
    for _ in range(MAX_DRAWS):
        pole = draw()
        if not is_near(pole, training, cfg.min_separation_m, cfg.min_separation_deg, centre):
            return pole
    raise ConfigError(f"camera: {where}: no pole at least {cfg.min_separation_m:g} m or {cfg.min_separation_deg:g} deg "
                      f"from every one of the {len(training)} training cameras in {MAX_DRAWS} draws "
                      "(lower camera.min_separation_m/_deg, widen the placement or use fewer training scenes)")


def ego_poses(x: np.ndarray, y: np.ndarray, heading: np.ndarray, cfg: CameraConfig) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame world-to-camera rotations (F, 3, 3) and translations (F, 3) of a vehicle camera.

    ``x, y, heading`` (F,) are the carrier's footprint centre (m) and heading (rad) per frame.
    """
    R = look_rotation(heading, np.radians(cfg.pitch_deg), np.radians(cfg.roll_deg)).reshape(-1, 3, 3)
    pos = np.stack([x + cfg.forward_m * np.cos(heading), y + cfg.forward_m * np.sin(heading),
                    np.full(len(x), cfg.mount_height_m)], axis=-1)
    t = -np.einsum("fij,fj->fi", R, pos)
    return R, t
