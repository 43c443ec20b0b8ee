"""highway-env scenes: vehicles on a multi-lane highway, seen from a camera on the ego vehicle.

The road and traffic are highway-env's (``highway-v0``: a straight road, IDM/MOBIL traffic),
created headless through gymnasium. The ego vehicle drives with the same IDM/MOBIL behaviour as
the traffic (so it neither idles nor crashes), and the simulator is stepped at its own step
(``road.act()``, ``road.step(dt)`` at ``1 / step_s`` Hz), every step recorded: tracks are smooth
at the frame rate, not sampled at the policy step.

highway-env's road frame has x along the road and y towards the right-hand lanes; it is mapped
to the world convention (x east, y north, heading counter-clockwise) as ``(x, -y)`` and
``-heading``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from oostraj_bench.config import require
from oostraj_bench.errors import GenerationError

from generators.sumo_grid import MIN_STEP_S, RecordedTracks


@dataclass(frozen=True)
class HighwayConfig:
    """The highway scene: lanes, traffic, timing (seconds) and vehicle height (metres)."""

    lanes_count: int = 4
    vehicles_count: int = 40
    vehicles_density: float = 1.0
    duration_s: float = 60.0
    warmup_s: float = 5.0
    step_s: float = 0.1
    vehicle_height_m: float = 1.5

    def __post_init__(self) -> None:
        w = "highway"
        require(1 <= self.lanes_count <= 8, f"{w}.lanes_count", "an integer in [1, 8]", self.lanes_count)
        require(1 <= self.vehicles_count <= 500, f"{w}.vehicles_count", "an integer in [1, 500]", self.vehicles_count)
        require(self.vehicles_density > 0, f"{w}.vehicles_density", "a density > 0", self.vehicles_density)
        require(self.duration_s > 0, f"{w}.duration_s", "a duration > 0 s", self.duration_s)
        require(self.warmup_s >= 0, f"{w}.warmup_s", "a duration >= 0 s", self.warmup_s)
        require(MIN_STEP_S <= self.step_s <= 0.1, f"{w}.step_s",
                f"a step in [{MIN_STEP_S:g}, 0.1] s (10 to {1 / MIN_STEP_S:g} Hz)", self.step_s)
        require(self.vehicle_height_m > 0, f"{w}.vehicle_height_m", "a height > 0 m", self.vehicle_height_m)

    @property
    def n_frames(self) -> int:
        return int(round(self.duration_s / self.step_s))

    @property
    def warmup_steps(self) -> int:
        return int(round(self.warmup_s / self.step_s))


def highway_version() -> str:
    """The installed highway-env version."""
    from importlib.metadata import version

    return version("highway-env")


def make_road(cfg: HighwayConfig, seed: int) -> tuple[Any, Any, list[Any]]:
    """A reset ``highway-v0`` environment, its ego vehicle (now IDM-driven) and all vehicles."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import gymnasium as gym
        import highway_env  # noqa: F401 - registers the environments
        from highway_env.vehicle.behavior import IDMVehicle
    except ImportError as exc:
        raise GenerationError(f"highway-env is not installed ({exc})") from None
    hz = int(round(1.0 / cfg.step_s))
    env = gym.make("highway-v0", config={
        "simulation_frequency": hz, "policy_frequency": hz, "lanes_count": cfg.lanes_count,
        "vehicles_count": cfg.vehicles_count, "vehicles_density": cfg.vehicles_density,
        "duration": 10 ** 6, "observation": {"type": "Kinematics"}, "offscreen_rendering": True,
    })
    env.reset(seed=int(seed))
    u = env.unwrapped
    road = u.road
    ego = IDMVehicle.create_from(u.vehicle)
    road.vehicles[road.vehicles.index(u.vehicle)] = ego
    u.vehicle = ego
    u.controlled_vehicles = [ego]
    return env, ego, list(road.vehicles)


def record_highway(cfg: HighwayConfig, seed: int) -> tuple[RecordedTracks, int]:
    """Simulate and record every vehicle at every step; returns the tracks and the ego's index."""
    env, ego, vehicles = make_road(cfg, seed)
    try:
        road = env.unwrapped.road
        for _ in range(cfg.warmup_steps):
            road.act()
            road.step(cfg.step_s)
        n, F = len(vehicles), cfg.n_frames
        pos = np.empty((F, n, 2))
        head = np.empty((F, n))
        for f in range(F):
            road.act()
            road.step(cfg.step_s)
            pos[f] = [v.position for v in vehicles]
            head[f] = [v.heading for v in vehicles]
    except Exception as exc:  # noqa: BLE001 - highway-env raises assorted errors
        raise GenerationError(f"highway-env failed (seed {seed}): {' '.join(str(exc).split()) or type(exc).__name__}") from None
    finally:
        env.close()
    length = np.array([float(v.LENGTH) for v in vehicles])
    width = np.array([float(v.WIDTH) for v in vehicles])
    rows_agent = np.repeat(np.arange(n, dtype=np.int32), F)
    rows_frame = np.tile(np.arange(F, dtype=np.int32), n)
    heading = -head.T.ravel()
    heading = np.pi - np.mod(np.pi - heading, 2.0 * np.pi)
    rec = RecordedTracks(
        agent_id=np.array([f"veh:{i}" for i in range(n)]),
        agent_type=np.full(n, "vehicle"),
        length=length, width=width, height=np.full(n, cfg.vehicle_height_m),
        row_agent=rows_agent, row_frame=rows_frame,
        x=pos[:, :, 0].T.ravel().copy(), y=-pos[:, :, 1].T.ravel(),
        heading=heading, n_frames=F, sumo_version=highway_version(),
        junctions=np.zeros((0, 2)),
    )
    return rec, vehicles.index(ego)


def step_bare_highway(cfg: HighwayConfig, seed: int) -> int:
    """The benchmark baseline: the same road, reset and steps, nothing recorded."""
    env, _, _ = make_road(cfg, seed)
    try:
        road = env.unwrapped.road
        for _ in range(cfg.warmup_steps + cfg.n_frames):
            road.act()
            road.step(cfg.step_s)
    finally:
        env.close()
    return cfg.warmup_steps + cfg.n_frames
