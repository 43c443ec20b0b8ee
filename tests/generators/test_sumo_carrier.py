"""Tests of the dedicated camera carrier of the SUMO grid source (``sumo.carrier_s > 0``)."""

from __future__ import annotations

import hashlib
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from oostraj_bench.generators import sumo_carrier, sumo_config, sumo_grid
from oostraj_bench.generators.sumo_grid import record
from oostraj_bench.generators.recorded import RecordedTracks
from oostraj_bench.generators.sumo_carrier import CARRIER_ID
from oostraj_bench.generators.sumo_scenario import ScenarioFiles, build_scenario, junction_positions
from oostraj_bench.generators.sumo_config import SumoGridConfig
from oostraj_bench.infra.config import from_dict
from oostraj_bench.infra.errors import ConfigError, GenerationError

# Grid 3, 20 s recorded after a 10 s warm-up; the route is sized for 35 s of driving.
CFG = SumoGridConfig(grid_number=3, duration_s=20.0, warmup_s=10.0, carrier_s=35.0)
NO_LIGHTS = SumoGridConfig(
    grid_number=3, duration_s=20.0, warmup_s=10.0, carrier_s=35.0, traffic_lights=False
)

ROWS = ("agent_id", "agent_type", "length", "width", "height", "row_agent", "row_frame", "x", "y",
        "heading", "junctions")

# sha256 of the rows of a tiny scene without a dedicated carrier (grid 2, 5 s after a 5 s warm-up,
# seed 3), recorded with SUMO 1.28.0 before the carrier existed: carrier_s = 0 must keep them.
TODAY_SHA256 = "01756f458a1cf1a9d00fa80dc5dd6312db1fa1b845315270370bd0366c9274e4"
TODAY_SUMO = "1.28.0"


@pytest.fixture(scope="module")
def carried(tmp_path_factory: pytest.TempPathFactory) -> tuple[ScenarioFiles, RecordedTracks]:
    files = build_scenario(CFG, 1, tmp_path_factory.mktemp("carrier1"))
    return files, record(files, CFG, 1)


@pytest.fixture(scope="module")
def unlit(tmp_path_factory: pytest.TempPathFactory) -> tuple[ScenarioFiles, RecordedTracks]:
    files = build_scenario(NO_LIGHTS, 2, tmp_path_factory.mktemp("unlit2"))
    return files, record(files, NO_LIGHTS, 2)


def _own(tr: RecordedTracks) -> np.ndarray:
    """(M,) bool: the carrier's rows."""
    return tr.row_agent == tr.carrier


def _grid_box(tr: RecordedTracks, margin: float) -> tuple[float, float, float, float]:
    lo = tr.junctions.min(axis=0) - margin
    hi = tr.junctions.max(axis=0) + margin
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def _inside(xy: np.ndarray, box: tuple[float, float, float, float]) -> np.ndarray:
    return (xy[:, 0] > box[0]) & (xy[:, 1] > box[1]) & (xy[:, 0] < box[2]) & (xy[:, 1] < box[3])


@pytest.mark.parametrize("which", ["carried", "unlit"])
def test_carrier_on_every_frame(which: str, request: pytest.FixtureRequest) -> None:
    _, tr = request.getfixturevalue(which)
    assert 0 <= tr.carrier < len(tr.agent_id)
    assert tr.agent_id[tr.carrier] == "veh:" + CARRIER_ID
    assert tr.agent_type[tr.carrier] == "vehicle"
    assert np.sum(tr.agent_id == "veh:" + CARRIER_ID) == 1
    assert np.array_equal(tr.row_frame[_own(tr)], np.arange(tr.n_frames))
    # It drives (it may wait at a red light for most of these 20 s).
    own = _own(tr)
    travelled = np.hypot(np.diff(tr.x[own]), np.diff(tr.y[own])).sum()
    assert travelled > 10.0


@pytest.mark.parametrize("which", ["carried", "unlit"])
def test_carrier_stays_on_inner_streets(which: str, request: pytest.FixtureRequest) -> None:
    # Inner streets run between grid junctions; the fringe streets stick out by half a block.
    _, tr = request.getfixturevalue(which)
    box = _grid_box(tr, margin=12.0)
    own = _own(tr)
    assert np.all(_inside(np.stack([tr.x[own], tr.y[own]], axis=-1), box))
    assert np.all(_inside(tr.carrier_path_ahead, box))


def test_desired_speed(carried: tuple[ScenarioFiles, RecordedTracks]) -> None:
    _, tr = carried
    v = tr.carrier_desired_speed
    assert isinstance(v, np.ndarray) and v.dtype == np.float64 and v.shape == (tr.n_frames,)
    assert np.all(np.isfinite(v))
    assert np.all((v >= 5.0) & (v <= 20.0))
    # The street limit (13.89 m/s, speed factor 1) on most frames; the carrier never drives faster.
    assert np.mean(np.isclose(v, 13.89, atol=0.01)) > 0.5
    own = _own(tr)
    speed = np.hypot(np.diff(tr.x[own]), np.diff(tr.y[own])) / CFG.step_s
    assert np.all(speed <= v[1:] + 1.0)


@pytest.mark.parametrize("which", ["carried", "unlit"])
def test_path_ahead(which: str, request: pytest.FixtureRequest) -> None:
    _, tr = request.getfixturevalue(which)
    path = tr.carrier_path_ahead
    assert isinstance(path, np.ndarray) and path.dtype == np.float64
    assert path.ndim == 2 and path.shape[1] == 2 and np.all(np.isfinite(path))
    own = _own(tr)
    last = np.array([tr.x[own][-1], tr.y[own][-1]])
    heading = tr.heading[own][-1]
    ahead = path[0] - last
    assert np.hypot(*ahead) < 30.0
    # It starts at the carrier's front (ahead along its heading) and goes on from there.
    assert np.dot(ahead, [np.cos(heading), np.sin(heading)]) > 0.9 * np.hypot(*ahead)
    seg = np.hypot(*np.diff(path, axis=0).T)
    assert np.all(seg > 0) and seg.sum() >= 200.0
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    at30 = path[np.searchsorted(cum, 30.0)]
    assert np.hypot(*(at30 - last)) > 15.0
    # No U-turn anywhere: the path never bends back by more than 100 degrees within 40 m.
    d = np.diff(path, axis=0)
    angle = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    for k in range(len(d)):
        window = (cum[:-1] >= cum[k]) & (cum[:-1] <= cum[k] + 40.0)
        assert np.ptp(angle[window]) < np.radians(100.0)


def test_deterministic(carried: tuple[ScenarioFiles, RecordedTracks]) -> None:
    files, tr = carried
    again = record(files, CFG, 1)
    for k in (*ROWS, "carrier_desired_speed", "carrier_path_ahead"):
        assert np.array_equal(getattr(tr, k), getattr(again, k)), k
    assert again.carrier == tr.carrier


def test_inner_streets_and_walk(carried: tuple[ScenarioFiles, RecordedTracks]) -> None:
    files, _ = carried
    root = ET.parse(str(files.net)).getroot()
    ends = {e.get("id"): (e.get("from"), e.get("to")) for e in root.iter("edge") if e.get("from")}
    fringe = {j.get("id") for j in root.iter("junction") if j.get("fringe") == "outer"}
    with sumo_grid._simulation(files, CFG, 1) as traci:
        streets = sumo_carrier.inner_streets(traci)
    assert len(streets.edges) == 2 * 2 * 3 * 2  # 12 block sides per direction, 2 directions
    for e in streets.edges:
        assert not set(ends[e]) & fringe
        assert streets.successors[e], e
        for n in streets.successors[e]:
            assert ends[n][0] == ends[e][1] and ends[n][1] != ends[e][0], (e, n)
    rng = np.random.default_rng([1, 7])
    route = sumo_carrier.carrier_route(streets, rng, 2000.0, 1)
    assert sum(streets.length[e] for e in route[1:]) >= 2000.0
    assert all(b in streets.successors[a] for a, b in zip(route, route[1:]))


def test_failures_name_the_key(carried: tuple[ScenarioFiles, RecordedTracks],
                               monkeypatch: pytest.MonkeyPatch) -> None:
    files, _ = carried
    empty = sumo_carrier.Streets(edges=(), lanes={}, length={}, speed={}, successors={})
    with monkeypatch.context() as m:
        m.setattr(sumo_carrier, "inner_streets", lambda traci: empty)
        with pytest.raises(GenerationError, match=r"^sumo\.carrier_s: .*\(seed 4\)$") as info:
            record(files, CFG, 4)
    assert "\n" not in str(info.value)
    dead_end = sumo_carrier.Streets(edges=("AB",), lanes={"AB": ("AB_1",)}, length={"AB": 80.0},
                                  speed={"AB": 13.89}, successors={"AB": ()})
    with pytest.raises(GenerationError, match=r"^sumo\.carrier_s: .*AB.*\(seed 9\)$"):
        sumo_carrier.carrier_route(dead_end, np.random.default_rng(0), 100.0, 9)


def test_carrier_scheduled_again_while_it_cannot_get_on(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    # A carrier still waiting to get onto the network after a second is withdrawn and scheduled
    # again on a new route; one that never gets on fails the scene with a one-line error.
    cfg = SumoGridConfig(grid_number=2, duration_s=5.0, warmup_s=5.0, carrier_s=5.0)
    files = build_scenario(cfg, 3, tmp_path)
    real = sumo_carrier.add_carrier
    attempts: list[int] = []

    def stuck_until(last: int) -> object:
        def add(traci: object, route: list[str], attempt: int, seed: int) -> None:
            attempts.append(attempt)
            real(traci, route, attempt, seed)
            if attempt < last:  # departs long after the scene: not on the network in time
                traci.vehicle.remove(CARRIER_ID)
                traci.vehicle.add(CARRIER_ID, f"{CARRIER_ID}#{attempt}", typeID=CARRIER_ID,
                                  depart="1000")
        return add

    monkeypatch.setattr(sumo_carrier, "add_carrier", stuck_until(2))
    tr = record(files, cfg, 3)
    assert attempts == [0, 1, 2]
    assert np.array_equal(tr.row_frame[_own(tr)], np.arange(tr.n_frames))
    attempts.clear()
    monkeypatch.setattr(sumo_carrier, "add_carrier", stuck_until(99))
    not_on = r"^sumo\.carrier_s: .*not on the network.*\(seed 3\)$"
    with pytest.raises(GenerationError, match=not_on):
        record(files, cfg, 3)
    assert attempts == [0, 1, 2, 3, 4]


def test_no_carrier_is_today(tmp_path: Path) -> None:
    cfg = SumoGridConfig(grid_number=2, duration_s=5.0, warmup_s=5.0, carrier_s=0.0)
    tr = record(build_scenario(cfg, 3, tmp_path), cfg, 3)
    assert tr.carrier == -1
    assert tr.carrier_desired_speed is None and tr.carrier_path_ahead is None
    assert not np.any(tr.agent_id == "veh:" + CARRIER_ID)
    if tr.sumo_version != TODAY_SUMO:
        pytest.skip(f"rows pinned with SUMO {TODAY_SUMO}, this is {tr.sumo_version}")
    h = hashlib.sha256()
    for k in ROWS:
        h.update(np.ascontiguousarray(getattr(tr, k)).tobytes())
    assert h.hexdigest() == TODAY_SHA256


def test_no_traffic_lights(unlit: tuple[ScenarioFiles, RecordedTracks]) -> None:
    files, tr = unlit
    root = ET.parse(str(files.net)).getroot()
    assert not [j for j in root.iter("junction") if j.get("type", "").startswith("traffic_light")]
    # The grid's junctions only, not the fringe nodes at the ends of the outer streets.
    xs = 50.0 + 100.0 * np.arange(3)
    want = np.stack(np.meshgrid(xs, xs, indexing="ij"), axis=-1).reshape(-1, 2)
    assert np.allclose(junction_positions(files.net), want)
    assert np.allclose(tr.junctions, want)


def test_config() -> None:
    assert SumoGridConfig().carrier_s == 0.0 and SumoGridConfig().traffic_lights is True
    cfg = from_dict(SumoGridConfig, {"carrier_s": 75, "duration_s": 60, "traffic_lights": False}, "sumo")
    assert cfg.carrier_s == 75.0 and isinstance(cfg.carrier_s, float)
    assert cfg.traffic_lights is False
    for bad in (-1.0, 3601.0, "long", True, float("nan"), 10.0):
        with pytest.raises(ConfigError, match=r"^sumo\.carrier_s: expected .*, got ") as info:
            SumoGridConfig(duration_s=20.0, carrier_s=bad)
        assert "\n" not in str(info.value)
    for bad in ("yes", 1, None):
        with pytest.raises(ConfigError, match=r"^sumo\.traffic_lights: expected true or false"):
            SumoGridConfig(traffic_lights=bad)
    with pytest.raises(ConfigError, match=r"^sumo\.carrier_s: expected a number in \[0, 3600\] seconds"):
        from_dict(SumoGridConfig, {"carrier_s": -5}, "sumo")
    with pytest.raises(ConfigError, match=r"^sumo\.carrier_s: expected 0 \(no dedicated carrier\) or at least "
                       r"duration_s=60 seconds, got 30\.0$"):
        from_dict(SumoGridConfig, {"carrier_s": 30, "duration_s": 60}, "sumo")
    with pytest.raises(ConfigError, match=r"^scene\.sumo\.traffic_lights: expected true or false, got 'no'$"):
        from_dict(SumoGridConfig, {"traffic_lights": "no"}, "scene.sumo")


def test_a_carrier_stopped_too_long_is_given_another_route(carried: tuple[ScenarioFiles, RecordedTracks],
                                                           tmp_path: Path) -> None:
    """``carrier_max_stopped``: the first route whose carrier stops at most that long is kept; the
    first route is today's (the same stream), and a bound no route meets is one line naming the key."""
    _, rec = carried
    stopped = sumo_grid.carrier_stopped_fraction(rec, CFG.step_s)
    own = rec.row_agent == rec.carrier
    speed = np.hypot(np.gradient(rec.x[own], 0.1), np.gradient(rec.y[own], 0.1))
    assert stopped == pytest.approx(np.mean(speed < 0.5))
    loose = SumoGridConfig(grid_number=3, duration_s=20.0, warmup_s=10.0, carrier_s=35.0, carrier_max_stopped=0.99)
    kept = sumo_grid.record_scene(loose, 1, "s0000")
    np.testing.assert_array_equal(kept.x, rec.x)                  # route 0 kept: the same rows as before
    other = record(carried[0], CFG, 1, route=1)
    assert not np.array_equal(other.x[other.row_agent == other.carrier], rec.x[own])   # another route
    strict = SumoGridConfig(grid_number=3, duration_s=20.0, warmup_s=10.0, carrier_s=35.0, carrier_max_stopped=1e-9)
    calls = []
    real = sumo_grid.record

    def parked(*a, **k):   # every route's carrier parked: none meets the bound
        calls.append(k.get("route", a[3] if len(a) > 3 else 0))
        out = real(*a, **k)
        own = out.row_agent == out.carrier
        return RecordedTracks(**{**out.__dict__, "x": np.where(own, 0.0, out.x),
                                           "y": np.where(own, 0.0, out.y)})
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sumo_grid, "record", parked)
        with pytest.raises(GenerationError, match=r"^sumo\.carrier_max_stopped: the carrier was stopped") as e:
            sumo_grid.record_scene(strict, 1, "s0000")
    assert "\n" not in str(e.value) and calls == list(range(sumo_config.MAX_CARRIER_ROUTES))
    for bad in (0.0, 1.5, "x"):
        with pytest.raises(ConfigError, match=r"^sumo\.carrier_max_stopped: expected a fraction in \(0, 1\]"):
            SumoGridConfig(duration_s=20.0, carrier_s=30.0, carrier_max_stopped=bad)
    with pytest.raises(ConfigError, match=r"^sumo\.carrier_max_stopped: expected 1 unless sumo\.carrier_s > 0"):
        SumoGridConfig(carrier_max_stopped=0.5)
