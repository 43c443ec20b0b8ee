"""Tests of the highway-env source's v2 options: the ego's lane, lane keeping, trucks, and the
carrier's planner fields (short real highway-env scenes)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from oostraj_bench.generators.highway import (
    MIN_TRUCK_GAP_M,
    PATH_AHEAD_M,
    PATH_STEP_M,
    HighwayConfig,
    choose_trucks,
    make_road,
    record_highway,
)
from oostraj_bench.generators import sources
from oostraj_bench.generators.recorded import RecordedTracks
from oostraj_bench.infra.config import from_dict
from oostraj_bench.infra.errors import ConfigError, GenerationError

pytest.importorskip("highway_env")

#: Short scenes: 5 lanes, 20 vehicles, 1 s warm-up, 5 s recorded (50 frames).
BASE = HighwayConfig(lanes_count=5, vehicles_count=20, duration_s=5.0, warmup_s=1.0)
#: Seed 4 of BASE: highway-env's ego starts in lane 3 and changes lanes (checked below).
SEED = 4
KEEP = dataclasses.replace(BASE, ego_lane=2, ego_lane_change=False)
TRUCKS = dataclasses.replace(KEEP, truck_fraction=0.3)
ARRAYS = ("agent_id", "agent_type", "length", "width", "height", "row_agent", "row_frame", "x", "y", "heading")


def _per_agent(rec: RecordedTracks, values: np.ndarray) -> np.ndarray:
    """(A, F) from a row array (every agent is present on every frame of a highway scene)."""
    return values.reshape(len(rec.agent_id), rec.n_frames)


def _v1_road(cfg: HighwayConfig, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The v1 source, driven here straight through highway-env: (F, N, 2) positions and (F, N)
    headings in highway-env's frame, the ego replaced by an IDM/MOBIL vehicle, nothing else touched."""
    import gymnasium as gym
    from highway_env.vehicle.behavior import IDMVehicle

    hz = int(round(1.0 / cfg.step_s))
    env = gym.make("highway-v0", config={
        "simulation_frequency": hz, "policy_frequency": hz, "lanes_count": cfg.lanes_count,
        "vehicles_count": cfg.vehicles_count, "vehicles_density": cfg.vehicles_density,
        "duration": 10 ** 6, "observation": {"type": "Kinematics"}, "offscreen_rendering": True,
    })
    env.reset(seed=seed)
    road = env.unwrapped.road
    ego = IDMVehicle.create_from(env.unwrapped.vehicle)
    road.vehicles[road.vehicles.index(env.unwrapped.vehicle)] = ego
    vehicles = list(road.vehicles)
    pos, head = [], []
    for k in range(cfg.warmup_steps + cfg.n_frames):
        road.act()
        road.step(cfg.step_s)
        if k >= cfg.warmup_steps:
            pos.append([v.position.copy() for v in vehicles])
            head.append([v.heading for v in vehicles])
    env.close()
    return np.array(pos), np.array(head)


@pytest.fixture(scope="module")
def default_scene() -> tuple[RecordedTracks, int]:
    return record_highway(BASE, SEED)


@pytest.fixture(scope="module")
def kept_scene() -> tuple[RecordedTracks, int]:
    return record_highway(KEEP, SEED)


@pytest.fixture(scope="module")
def truck_scene() -> tuple[RecordedTracks, int]:
    return record_highway(TRUCKS, SEED)


def test_defaults_are_the_v1_road(default_scene: tuple[RecordedTracks, int]) -> None:
    rec, ego = default_scene
    pos, head = _v1_road(BASE, SEED)
    n = pos.shape[1]
    np.testing.assert_array_equal(_per_agent(rec, rec.x), pos[:, :, 0].T)
    np.testing.assert_array_equal(_per_agent(rec, rec.y), -pos[:, :, 1].T)
    wrapped = np.pi - np.mod(np.pi + head.T, 2.0 * np.pi)
    np.testing.assert_array_equal(_per_agent(rec, rec.heading), wrapped)
    assert np.ptp(_per_agent(rec, rec.y)[ego]) > 3.0, "precondition: the v1 ego changes lanes in this scene"
    np.testing.assert_array_equal(rec.length, np.full(n, 5.0))
    np.testing.assert_array_equal(rec.width, np.full(n, 2.0))
    np.testing.assert_array_equal(rec.height, np.full(n, BASE.vehicle_height_m))
    assert rec.carrier == ego == 0
    explicit = dataclasses.replace(BASE, ego_lane=-1, ego_lane_change=True, truck_fraction=0.0)
    again, ego2 = record_highway(explicit, SEED)
    assert ego2 == ego
    for name in ARRAYS:
        assert getattr(again, name).tobytes() == getattr(rec, name).tobytes(), name


def test_carrier_desired_speed(default_scene: tuple[RecordedTracks, int], truck_scene: tuple[RecordedTracks, int]) -> None:
    for rec, _ in (default_scene, truck_scene):
        assert rec.carrier_desired_speed is not None and rec.carrier_desired_speed.shape == (rec.n_frames,)
        assert rec.carrier_desired_speed.dtype == np.float64
        np.testing.assert_array_equal(rec.carrier_desired_speed, 25.0)  # highway-env's ego: 25 m/s, under the 30 m/s limit


def test_ego_keeps_its_lane(default_scene: tuple[RecordedTracks, int], kept_scene: tuple[RecordedTracks, int]) -> None:
    free_y = _per_agent(default_scene[0], default_scene[0].y)[default_scene[1]]
    assert abs(free_y[0] + 8.0) > 2.0, "precondition: left alone, this ego starts off lane 2"
    rec, ego = kept_scene
    lane_centre = -2 * 4.0  # highway-env's lane 2 at y = 8 m, mirrored
    np.testing.assert_allclose(_per_agent(rec, rec.y)[ego], lane_centre, atol=1e-9)
    np.testing.assert_allclose(_per_agent(rec, rec.heading)[ego], 0.0, atol=1e-9)
    assert np.all(np.diff(_per_agent(rec, rec.x)[ego]) > 0), "the ego drives on"
    x0 = _per_agent(default_scene[0], default_scene[0].x)[default_scene[1]]
    assert abs(_per_agent(rec, rec.x)[ego][0] - x0[0]) < 5.0, "moved across, not along the road"
    changing = record_highway(dataclasses.replace(BASE, ego_lane=2), SEED)[0]
    assert abs(_per_agent(changing, changing.y)[ego][0] - lane_centre) < 1.0, "placed in lane 2 with lane changes on too"


def test_path_ahead_runs_along_the_lane(default_scene: tuple[RecordedTracks, int],
                                        kept_scene: tuple[RecordedTracks, int]) -> None:
    n_points = int(round(PATH_AHEAD_M / PATH_STEP_M))
    for rec, ego in (kept_scene, default_scene):
        path = rec.carrier_path_ahead
        assert path is not None and path.shape == (n_points, 2) and path.dtype == np.float64
        last = np.array([_per_agent(rec, rec.x)[ego][-1], _per_agent(rec, rec.y)[ego][-1]])
        np.testing.assert_allclose(np.diff(path[:, 0]), PATH_STEP_M, atol=1e-9)
        assert abs(path[0, 0] - last[0] - PATH_STEP_M) < 0.5, "starts one step ahead of the last position"
        assert abs(path[0, 1] - last[1]) < 4.0, "on the ego's lane (or the one it moves to)"
        np.testing.assert_allclose(path[:, 1], path[0, 1], atol=1e-9)
        np.testing.assert_allclose(np.mod(path[:, 1], 4.0), 0.0, atol=1e-9)  # a lane centre, mirrored y
    rec, ego = kept_scene
    np.testing.assert_allclose(rec.carrier_path_ahead[:, 1], _per_agent(rec, rec.y)[ego][-1], atol=1e-9)


def test_trucks_are_others_and_sized(truck_scene: tuple[RecordedTracks, int]) -> None:
    rec, ego = truck_scene
    truck = rec.length == TRUCKS.truck_length_m
    assert truck.sum() == round(0.3 * (len(rec.agent_id) - 1)), "every truck fits this sparse road"
    assert not truck[ego] and rec.length[ego] == 5.0 and rec.height[ego] == TRUCKS.vehicle_height_m
    np.testing.assert_array_equal(rec.height, np.where(truck, TRUCKS.truck_height_m, TRUCKS.vehicle_height_m))
    np.testing.assert_array_equal(rec.width, np.where(truck, TRUCKS.truck_width_m, 2.0))
    np.testing.assert_array_equal(rec.length[~truck], 5.0)


def test_trucks_are_simulated_as_trucks() -> None:
    env, ego, vehicles, is_truck = make_road(TRUCKS, SEED)
    try:
        trucks = [v for v, t in zip(vehicles, is_truck) if t]
        cars = [v for v, t in zip(vehicles, is_truck) if not t and v is not ego]
        assert trucks and cars and not is_truck[vehicles.index(ego)]
        for v in trucks:
            corners = v.polygon()[:4]
            length = np.linalg.norm(corners[2] - corners[1])
            width = np.linalg.norm(corners[1] - corners[0])
            assert abs(length - 12.0) < 1e-9 and abs(width - 2.5) < 1e-9, "the collision polygon"
            assert abs(v.diagonal - math.hypot(12.0, 2.5)) < 1e-9, "the collision pre-check"
            assert v.target_speed == TRUCKS.truck_speed_mps
        assert all(v.LENGTH == 5.0 and v.WIDTH == 2.0 for v in cars + [ego])
        # The IDM gap behind a truck is longer by the half lengths' difference (12 / 2 - 5 / 2 m).
        truck, car = trucks[0], cars[0]
        d_truck = car.desired_gap(car, truck, projected=False)
        d_car = car.desired_gap(car, cars[1], projected=False)
        dv = (car.speed - truck.speed) - (car.speed - cars[1].speed)
        ab = math.sqrt(-car.COMFORT_ACC_MAX * car.COMFORT_ACC_MIN)
        assert abs(d_truck - d_car - (3.5 + car.speed * dv / (2 * ab))) < 1e-9
        lane = np.array([v.lane_index[2] for v in vehicles])
        s = np.array([v.position[0] for v in vehicles])
        length = np.array([v.LENGTH for v in vehicles])
        for i in np.flatnonzero(is_truck):
            same = (lane == lane[i]) & (np.arange(len(vehicles)) != i)
            gap = np.abs(s[same] - s[i]) - 0.5 * (length[i] + length[same])
            assert gap.size == 0 or gap.min() >= MIN_TRUCK_GAP_M, "no truck dropped onto a neighbour"
    finally:
        env.close()


def test_choose_trucks_leaves_room() -> None:
    cfg = dataclasses.replace(BASE, truck_fraction=1.0)
    lane = np.array([0, 0, 0, 0, 1])
    s = np.array([0.0, 12.0, 24.0, 100.0, 12.0])
    ego = np.array([True, False, False, False, False])
    # 12 m behind or ahead of a 5 m car leaves a 12 m truck 3.5 m, under the 5 m it needs.
    np.testing.assert_array_equal(choose_trucks(cfg, 3, lane, s, ego), [False, False, False, True, True])
    none = choose_trucks(dataclasses.replace(cfg, truck_fraction=0.0), 3, lane, s, ego)
    assert not none.any()
    wide = np.arange(41) * 100.0
    picks = [choose_trucks(dataclasses.replace(cfg, truck_fraction=0.25), seed, np.zeros(41, int), wide,
                           np.arange(41) == 0) for seed in (5, 5, 6)]
    assert picks[0].sum() == 10 and not picks[0][0]
    every = choose_trucks(cfg, 5, np.zeros(41, int), wide, np.arange(41) == 0)
    np.testing.assert_array_equal(every, np.arange(41) != 0)
    np.testing.assert_array_equal(picks[0], picks[1])
    assert not np.array_equal(picks[0], picks[2]), "drawn from the scene seed"


def test_deterministic(truck_scene: tuple[RecordedTracks, int]) -> None:
    rec, ego = truck_scene
    again, ego2 = record_highway(TRUCKS, SEED)
    assert ego2 == ego and again.carrier == rec.carrier
    for name in ARRAYS + ("carrier_desired_speed", "carrier_path_ahead"):
        assert getattr(again, name).tobytes() == getattr(rec, name).tobytes(), name
    other, _ = record_highway(TRUCKS, SEED + 1)
    assert other.x.tobytes() != rec.x.tobytes()



def test_the_source_records_the_same_tracks_naming_the_ego(truck_scene: tuple[RecordedTracks, int]) -> None:
    """The registry's highway-env source (:mod:`generators.sources`): record_highway's tracks, the
    ego as their carrier."""
    rec, ego = truck_scene
    got = sources.SOURCES["highway-env"].record(TRUCKS, SEED, "s0000")
    assert got.carrier == ego == rec.carrier
    for name in ARRAYS + ("carrier_desired_speed", "carrier_path_ahead"):
        assert getattr(got, name).tobytes() == getattr(rec, name).tobytes(), name


@pytest.mark.parametrize(
    "values,key",
    [
        ({"lanes_count": 5, "ego_lane": 5}, "ego_lane"),
        ({"ego_lane": -2}, "ego_lane"),
        ({"lanes_count": 3, "ego_lane": 3}, "ego_lane"),
        ({"truck_fraction": 1.5}, "truck_fraction"),
        ({"truck_fraction": -0.1}, "truck_fraction"),
        ({"truck_fraction": float("nan")}, "truck_fraction"),
        ({"truck_length_m": 0.0}, "truck_length_m"),
        ({"truck_width_m": 4.5}, "truck_width_m"),
        ({"truck_height_m": -1.0}, "truck_height_m"),
        ({"truck_speed_mps": 0.0}, "truck_speed_mps"),
        ({"truck_speed_mps": 35.0}, "truck_speed_mps"),
        ({"ego_lane_change": "no"}, "ego_lane_change"),
        ({"ego_lane": 1.0}, "ego_lane"),
    ],
)
def test_config_errors(values: dict, key: str) -> None:
    with pytest.raises(ConfigError, match=rf"^highway\.{key}: expected ") as exc:
        from_dict(HighwayConfig, values, "highway")
    assert "\n" not in str(exc.value)


def test_a_road_whose_ego_stands_still_is_simulated_again(monkeypatch: pytest.MonkeyPatch) -> None:
    """``ego_max_stopped``: the first road is the scene's own seed (today's bytes); a road whose ego
    stands still too long is redrawn from a derived seed; none good enough is one line naming the key."""
    from oostraj_bench.generators import highway as hw
    from oostraj_bench.generators.recorded import carrier_stopped_fraction

    assert hw.redraw_seed(7, 0) == 7 and hw.redraw_seed(7, 1) != 7 and hw.redraw_seed(7, 1) == hw.redraw_seed(7, 1)
    seen = []
    real = hw.record_highway

    def fake(cfg, seed):
        seen.append(seed)
        rec, ego = real(cfg, seed)
        if len(seen) < 3:   # the first two roads: a crashed ego, standing still
            own = rec.row_agent == ego
            rec.x = np.where(own, rec.x[own][0], rec.x)
            rec.y = np.where(own, rec.y[own][0], rec.y)
        return rec, ego
    monkeypatch.setattr(hw, "record_highway", fake)
    cfg = hw.HighwayConfig(duration_s=3.0, warmup_s=1.0, ego_max_stopped=0.25, vehicles_count=10)   # few: fast
    rec = hw.record_scene(cfg, 7, "s0000")
    assert seen == [hw.redraw_seed(7, k) for k in range(3)] and carrier_stopped_fraction(rec, 0.1) <= 0.25
    seen.clear()
    monkeypatch.setattr(hw, "record_highway", lambda c, s: _parked(real(c, s)))   # every road: parked
    with pytest.raises(GenerationError, match=r"^highway\.ego_max_stopped: the ego stood still") as e:
        hw.record_scene(cfg, 7, "s0000")
    assert "\n" not in str(e.value)
    for bad in (0.0, 1.5, True):
        with pytest.raises(ConfigError, match=r"^highway\.ego_max_stopped: expected a fraction in \(0, 1\]"):
            hw.HighwayConfig(ego_max_stopped=bad)


def _parked(out):
    rec, ego = out
    own = rec.row_agent == ego
    rec.x = np.where(own, 0.0, rec.x)
    rec.y = np.where(own, 0.0, rec.y)
    return rec, ego


def test_the_v3_ego_starts_in_a_lane_of_its_scene_and_may_change_lanes() -> None:
    """synth-highway-ego-v3's road (``ego_lane = -1``, lane changes on): the lane the ego starts in
    is drawn per scene, not always lane 2 (v2's constant camera offset across the road)."""
    cfg = dataclasses.replace(BASE, duration_s=1.0, ego_lane=-1, ego_lane_change=True)
    lanes = set()
    for seed in range(6):
        rec, ego = record_highway(cfg, seed)
        lanes.add(int(round(_per_agent(rec, rec.y)[ego][0] / 4.0)))
    assert len(lanes) >= 2, lanes
