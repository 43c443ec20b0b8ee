"""The ``[sumo]`` table of a task: the grid, its traffic, the recording's length and rate, and the
dedicated camera carrier's drive (:class:`SumoGridConfig`), validated on construction."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from oostraj_bench.infra.config import require




# The shortest step (= frame period) accepted: 100 Hz. Shorter ones only multiply the bytes
# (``step_s = 0.002`` wrote 159 MB for one scene) without adding motion to the tracks.
MIN_STEP_S = 0.01


# Longest dedicated carrier drive accepted (s).
MAX_CARRIER_S = 3600.0


#: Routes tried for the dedicated carrier before a scene is refused (``carrier_max_stopped``).
MAX_CARRIER_ROUTES = 8


def is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def _is_real(v: Any) -> bool:
    return (
        isinstance(v, (int, float, np.integer, np.floating))
        and not isinstance(v, (bool, np.bool_))
        and math.isfinite(float(v))
    )


def _in(v: Any, lo: float, hi: float, lo_open: bool = False) -> bool:
    """Whether ``v`` is a finite real number in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``)."""
    return _is_real(v) and (float(v) > lo if lo_open else float(v) >= lo) and float(v) <= hi


def _whole_ms(step: float) -> bool:
    """Whether ``step`` (s) is a whole number of milliseconds: SUMO counts time in 1 ms steps, so
    another step would run at a rounded length while its frames are labelled with the unrounded one."""
    ms = float(step) * 1000.0
    return abs(ms - round(ms)) <= 1e-9 * ms


def _multiple_of(value: float, step: float) -> bool:
    """Whether ``value`` (s) is a whole number of ``step`` (s), to a relative 1e-6."""
    ratio = value / step
    return abs(ratio - round(ratio)) <= 1e-6 * max(1.0, ratio)


@dataclass(frozen=True)
class SumoGridConfig:
    """Parameters of a SUMO grid scene (the ``[sumo]`` table:
    ``oostraj_bench.infra.config.from_dict(SumoGridConfig, table, "sumo")``).

    Attributes:
        grid_number: junctions per side of the square grid (2..30).
        grid_length: metres between neighbouring junctions (30..10000).
        lanes: vehicle lanes per direction on every street (1..4), plus one sidewalk per side.
        duration_s: recorded simulated time in seconds (a multiple of ``step_s``).
        warmup_s: seconds simulated before recording starts, so the network is populated
            (a multiple of ``step_s``; may be 0).
        step_s: SUMO step length in seconds, which is also the frame period: a whole number of
            milliseconds in [0.01, 1] (at most 100 Hz).
        pedestrian_period_s: ``randomTrips.py -p`` for persons: mean seconds between two
            pedestrian departures (smaller = more pedestrians).
        vehicle_period_s: ``randomTrips.py -p`` for vehicles: mean seconds between two vehicle
            departures.
        carrier_s: seconds of driving the dedicated camera carrier's route is sized for (0: no
            dedicated carrier; else at least ``duration_s``, at most 3600). It departs up to 10 s
            before the end of the warm-up and its route also has 200 m to spare, so it is on the
            network for the whole recording with at least ``(carrier_s - duration_s) x lane
            speed + 200`` metres of route left after it.
        traffic_lights: whether ``netgenerate`` guesses traffic lights at the grid junctions
            (False: priority junctions, no signals).
        carrier_max_stopped: the largest fraction of the recorded frames the dedicated carrier
            may spend stopped (speed < 0.5 m/s, queued or yielding); a scene whose carrier stops
            longer is simulated again with the carrier on another seeded route, at most
            :data:`MAX_CARRIER_ROUTES` routes, then refused (1: any route is kept).
        grid_y_number, grid_y_length: junctions and metres between them along y (0: as along
            x, ``grid_number`` and ``grid_length``: a square grid).
        irregular: an irregular network instead of a grid (``netgenerate --rand``): about
            ``grid_number x grid_y_number`` junctions, streets ``0.7..1.4 x grid_length`` long,
            meeting at 45 degrees at least.
        net_seed: the network's seed (-1: the scene's seed; a map's scenes share one).
        maps: the number of road networks the task's scenes are drawn on (0: every scene on the
            one network above). Each map draws its junctions per side from ``map_grid_number``
            and its spacing per axis from ``map_grid_length`` (``[min, max]`` each), is irregular
            with probability ``map_irregular``, and belongs to one split: ``map_split`` gives the
            fractions of the maps for train, val and test, so that no val or test scene is on a
            network a training scene uses (:mod:`generators.maps`).
        map_scale_demand: give every map the config network's density of agents per metre of
            street: its ``pedestrian_period_s`` and ``vehicle_period_s`` divided by the ratio of its
            streets' length to that of the config's own ``grid_number`` x ``grid_number`` grid (a
            large irregular network otherwise gets as many agents as a small grid, too few to see).

    Every check raises a one-line ConfigError naming ``sumo.<key>`` (:func:`require`).
    """

    grid_number: int = 3
    grid_length: float = 100.0
    lanes: int = 1
    duration_s: float = 120.0
    warmup_s: float = 40.0
    step_s: float = 0.1
    pedestrian_period_s: float = 2.0
    vehicle_period_s: float = 2.0
    carrier_s: float = 0.0
    traffic_lights: bool = True
    carrier_max_stopped: float = 1.0
    grid_y_number: int = 0
    grid_y_length: float = 0.0
    irregular: bool = False
    net_seed: int = -1
    maps: int = 0
    map_grid_number: tuple[int, ...] = ()
    map_grid_length: tuple[float, ...] = ()
    map_irregular: float = 0.0
    map_split: tuple[float, ...] = ()
    map_scale_demand: bool = False

    def __post_init__(self) -> None:
        w = "sumo"
        require(is_int(self.grid_number) and self.grid_number >= 2, f"{w}.grid_number", "an integer >= 2",
                self.grid_number)
        require(self.grid_number <= 30, f"{w}.grid_number", "an integer <= 30", self.grid_number)
        require(_in(self.grid_length, 30.0, 10000.0), f"{w}.grid_length", "a number in [30, 10000] metres",
                self.grid_length)
        require(is_int(self.lanes) and 1 <= self.lanes <= 4, f"{w}.lanes", "an integer in [1, 4]", self.lanes)
        require(_in(self.duration_s, 0.0, 86400.0, lo_open=True), f"{w}.duration_s",
                "a number in (0, 86400] seconds", self.duration_s)
        require(_in(self.warmup_s, 0.0, 86400.0), f"{w}.warmup_s", "a number in [0, 86400] seconds", self.warmup_s)
        require(_in(self.step_s, MIN_STEP_S, 1.0), f"{w}.step_s",
                f"a step in [{MIN_STEP_S:g}, 1] seconds (at most {1 / MIN_STEP_S:g} frames per second)", self.step_s)
        require(_whole_ms(self.step_s), f"{w}.step_s",
                "a whole number of milliseconds, such as 0.1 or 0.025 (SUMO counts time in 1 ms)", self.step_s)
        for name in ("pedestrian_period_s", "vehicle_period_s"):
            v = getattr(self, name)
            require(_in(v, 0.0, 3600.0, lo_open=True), f"{w}.{name}", "a number in (0, 3600] seconds", v)
        for name in ("duration_s", "warmup_s"):
            v = getattr(self, name)
            require(_multiple_of(float(v), float(self.step_s)), f"{w}.{name}",
                    f"a multiple of step_s={self.step_s:g} seconds", v)
        require(round(self.duration_s / self.step_s) >= 1, f"{w}.duration_s", "at least one step_s", self.duration_s)
        require(_in(self.carrier_s, 0.0, MAX_CARRIER_S), f"{w}.carrier_s",
                f"a number in [0, {MAX_CARRIER_S:g}] seconds (0: no dedicated carrier)", self.carrier_s)
        require(not 0.0 < self.carrier_s < self.duration_s, f"{w}.carrier_s",
                f"0 (no dedicated carrier) or at least duration_s={self.duration_s:g} seconds", self.carrier_s)
        require(isinstance(self.traffic_lights, (bool, np.bool_)), f"{w}.traffic_lights", "true or false",
                self.traffic_lights)
        require(_in(self.carrier_max_stopped, 0.0, 1.0, lo_open=True), f"{w}.carrier_max_stopped",
                "a fraction in (0, 1] (1: any carrier route is kept)", self.carrier_max_stopped)
        require(self.carrier_max_stopped == 1.0 or self.carrier_s > 0, f"{w}.carrier_max_stopped",
                "1 unless sumo.carrier_s > 0 (there is no dedicated carrier to redraw)", self.carrier_max_stopped)
        require(is_int(self.grid_y_number) and (self.grid_y_number == 0 or 2 <= self.grid_y_number <= 30),
                f"{w}.grid_y_number", "0 (as grid_number) or an integer in [2, 30]", self.grid_y_number)
        require(self.grid_y_length == 0 or _in(self.grid_y_length, 30.0, 10000.0), f"{w}.grid_y_length",
                "0 (as grid_length) or a number in [30, 10000] metres", self.grid_y_length)
        require(isinstance(self.irregular, (bool, np.bool_)), f"{w}.irregular", "true or false", self.irregular)
        require(is_int(self.net_seed) and -1 <= self.net_seed < 2**31 - 1, f"{w}.net_seed",
                "-1 (the scene's seed) or an integer in [0, 2**31 - 1)", self.net_seed)
        self._check_maps()

    def _check_maps(self) -> None:
        w = "sumo"
        require(is_int(self.maps) and 0 <= self.maps <= 1000, f"{w}.maps", "an integer in [0, 1000] (0: one network)",
                self.maps)
        require(isinstance(self.map_scale_demand, (bool, np.bool_)), f"{w}.map_scale_demand", "true or false",
                self.map_scale_demand)
        if self.maps == 0:
            require(not (self.map_grid_number or self.map_grid_length or self.map_split or self.map_irregular
                         or self.map_scale_demand),
                    f"{w}.maps", "an integer >= 3 where map_grid_number, map_grid_length, map_irregular, map_split or "
                    "map_scale_demand is set", self.maps)
            return
        require(self.maps >= 3, f"{w}.maps", "0 or an integer >= 3 (a map for each split at least)", self.maps)
        n = tuple(self.map_grid_number)
        require(len(n) == 2 and all(is_int(v) for v in n) and 2 <= n[0] <= n[1] <= 30, f"{w}.map_grid_number",
                "[min, max] junctions per side with 2 <= min <= max <= 30", list(n))
        ln = tuple(self.map_grid_length)
        require(len(ln) == 2 and all(_in(v, 30.0, 10000.0) for v in ln) and ln[0] <= ln[1], f"{w}.map_grid_length",
                "[min, max] metres between junctions with 30 <= min <= max <= 10000", list(ln))
        require(_in(self.map_irregular, 0.0, 1.0), f"{w}.map_irregular", "a share in [0, 1]", self.map_irregular)
        f = tuple(self.map_split)
        require(len(f) == 3 and all(_in(v, 0.0, 1.0, lo_open=True) for v in f), f"{w}.map_split",
                "three fractions > 0 of the maps (train, val, test)", list(f))

    @property
    def nx(self) -> int:
        """Junctions along x."""
        return int(self.grid_number)

    @property
    def ny(self) -> int:
        """Junctions along y (``grid_y_number``, else ``grid_number``)."""
        return int(self.grid_y_number or self.grid_number)

    @property
    def lx(self) -> float:
        """Metres between junctions along x."""
        return float(self.grid_length)

    @property
    def ly(self) -> float:
        """Metres between junctions along y (``grid_y_length``, else ``grid_length``)."""
        return float(self.grid_y_length or self.grid_length)

    @property
    def square(self) -> bool:
        """Whether the network is the square grid of identity v2 (the netgenerate call of the v2 tasks)."""
        return not self.irregular and self.nx == self.ny and self.lx == self.ly

    @property
    def n_frames(self) -> int:
        """Number of recorded frames, ``round(duration_s / step_s)``."""
        return int(round(self.duration_s / self.step_s))

    @property
    def warmup_steps(self) -> int:
        """Number of SUMO steps simulated before the first recorded frame."""
        return int(round(self.warmup_s / self.step_s))
