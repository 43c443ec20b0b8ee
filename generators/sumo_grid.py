"""SUMO grid scenes: pedestrians and vehicles around signalised intersections, recorded at 10 Hz.

The scene is a real SUMO simulation driven through ``libsumo``:

* :func:`build_scenario` runs ``netgenerate`` for a square grid of ``grid_number`` x
  ``grid_number`` junctions (each junction gets four arms: the outer ones are short attached
  streets of half the block length ending at fringe nodes), with guessed sidewalks, guessed
  pedestrian crossings and guessed traffic lights, and SUMO's own ``randomTrips.py`` for random
  pedestrian walks and for random vehicle trips that ``duarouter`` turns into routes.
* :func:`record` simulates a warm-up period (so the network is populated) and then records
  every step (one frame per ``step_s``) of every pedestrian and vehicle on the network, using
  one subscription query per domain and step.
* :func:`record_scene` does both for one scene of a task, in a temporary directory.
* :func:`step_bare` is the timing baseline: the same start and number of steps, no recording.

With ``carrier_s > 0`` a dedicated camera carrier (vehicle ``carrier``, agent ``veh:carrier``) is
inserted through libsumo before the end of the warm-up, on a seeded random walk over the grid's
inner streets (no U-turns, never onto the short fringe streets) that is long enough to keep it on
the network for the whole recording; :func:`record` names it in ``RecordedTracks.carrier`` with its
desired speed per frame and the centreline of the rest of its route.

Units: metres, seconds, radians. World frame: x east, y north, heading 0 along +x and
counter-clockwise, wrapped to (-pi, pi]. Positions are footprint centres on the ground (SUMO
reports the front bumper; it is shifted back by half the length along the heading).

Everything is deterministic in ``seed`` (the seed is passed to every tool and to SUMO).
"""

from __future__ import annotations

import contextlib
import math
import os
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Mapping

import numpy as np

from oostraj_bench.infra.config import require
from oostraj_bench.infra.errors import ConfigError, GenerationError

from oostraj_bench.generators.recorded import RecordedTracks, carrier_stopped_fraction
from oostraj_bench.generators.workers import scene_temp_prefix

__all__ = [
    "SumoGridConfig",
    "ScenarioFiles",
    "RecordedTracks",
    "CARRIER_ID",
    "build_scenario",
    "junction_positions",
    "net_bounds",
    "record",
    "record_scene",
    "step_bare",
]

# Seconds any one external tool may run before it counts as failed.
_TOOL_TIMEOUT_S = 600.0

# The shortest step (= frame period) accepted: 100 Hz. Shorter ones only multiply the bytes
# (``step_s = 0.002`` wrote 159 MB for one scene) without adding motion to the tracks.
MIN_STEP_S = 0.01

# The dedicated camera carrier (``carrier_s > 0``): its SUMO id (also the id of its vehicle type;
# its routes are ``carrier#<attempt>``), the seconds it departs before the end of the warm-up (at
# most the warm-up), its fixed speed factor (desired speed = lane limit x factor), the route length
# (m) it gets beyond what it can drive in ``lead + carrier_s`` seconds (the path ahead of the last
# frame is at least about this long), and the seconds after which a carrier still waiting to get
# onto the network is withdrawn and scheduled again on another route.
CARRIER_ID = "carrier"
_CARRIER_LEAD_S = 10.0
_CARRIER_SPEED_FACTOR = 1.0
_CARRIER_MARGIN_M = 200.0
_CARRIER_RETRY_S = 1.0
# Seed-sequence tag of the carrier's own random generator: np.random.default_rng([seed, 7]).
_CARRIER_STREAM = 7
# Longest dedicated carrier drive accepted (s).
MAX_CARRIER_S = 3600.0
#: Routes tried for the dedicated carrier before a scene is refused (``carrier_max_stopped``).
MAX_CARRIER_ROUTES = 8


# ---------------------------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------------------------


def _is_int(v: Any) -> bool:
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

    def __post_init__(self) -> None:
        w = "sumo"
        require(_is_int(self.grid_number) and self.grid_number >= 2, f"{w}.grid_number", "an integer >= 2",
                self.grid_number)
        require(self.grid_number <= 30, f"{w}.grid_number", "an integer <= 30", self.grid_number)
        require(_in(self.grid_length, 30.0, 10000.0), f"{w}.grid_length", "a number in [30, 10000] metres",
                self.grid_length)
        require(_is_int(self.lanes) and 1 <= self.lanes <= 4, f"{w}.lanes", "an integer in [1, 4]", self.lanes)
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

    @property
    def n_frames(self) -> int:
        """Number of recorded frames, ``round(duration_s / step_s)``."""
        return int(round(self.duration_s / self.step_s))

    @property
    def warmup_steps(self) -> int:
        """Number of SUMO steps simulated before the first recorded frame."""
        return int(round(self.warmup_s / self.step_s))


# ---------------------------------------------------------------------------------------------
# Scenario files
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ScenarioFiles:
    """The SUMO input files of one scene.

    Attributes:
        net: the ``.net.xml`` network.
        routes: route files (pedestrians first, then vehicles), passed to SUMO in this order.
    """

    net: Path
    routes: tuple[Path, ...]


def _check_seed(seed: int) -> None:
    if not _is_int(seed) or not (0 <= int(seed) < 2**31):
        raise ConfigError(f"seed: expected an integer in [0, 2**31), got {seed!r}")


def _sumo_home() -> Path:
    try:
        import sumo  # the eclipse-sumo wheel

        home = Path(sumo.SUMO_HOME)
    except Exception:  # noqa: BLE001 - fall back to an installed SUMO
        env = os.environ.get("SUMO_HOME")
        if not env:
            raise GenerationError(
                "sumo: cannot locate SUMO (the eclipse-sumo package is missing and SUMO_HOME "
                "is not set)"
            ) from None
        home = Path(env)
    return home


def _last_line(text: str) -> str:
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return lines[-1] if lines else ""


def _run_tool(tool: str, args: list[str], seed: int, cwd: Path, home: Path) -> None:
    """Run one SUMO tool; raise :class:`GenerationError` naming it, the seed and its stderr."""
    env = dict(os.environ)
    env["SUMO_HOME"] = str(home)
    try:
        proc = subprocess.run(
            args,
            cwd=str(cwd),
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            timeout=_TOOL_TIMEOUT_S,
            check=False,
        )
    except subprocess.TimeoutExpired:
        raise GenerationError(
            f"{tool} failed (seed {seed}): no result after {_TOOL_TIMEOUT_S:g} s"
        ) from None
    except OSError as exc:
        raise GenerationError(f"{tool} failed (seed {seed}): {exc}") from None
    if proc.returncode != 0:
        msg = _last_line(proc.stderr) or _last_line(proc.stdout) or f"exit code {proc.returncode}"
        raise GenerationError(f"{tool} failed (seed {seed}): {msg}")


def build_scenario(cfg: SumoGridConfig, seed: int, workdir: Path) -> ScenarioFiles:
    """Generate the network and random demand of one scene into ``workdir``.

    Runs ``netgenerate`` (grid with attached outer streets, sidewalks, crossings and, with
    ``cfg.traffic_lights``, traffic lights guessed) and ``randomTrips.py`` for pedestrian walks
    (``--pedestrians``, validated by SUMO's router) and for vehicle trips routed by
    ``duarouter`` (``-r``). Regular departures cover ``[0, warmup_s + duration_s)``; an extra
    warm-up "fill" stream per agent type (departing anywhere in the network during the warm-up)
    brings the population close to its steady state by the time recording starts.
    Deterministic in ``seed``.

    Args:
        cfg: scene configuration.
        seed: random seed passed to every tool.
        workdir: folder for the generated files (created if missing; files are overwritten).

    Returns:
        The net file and the route files: pedestrians (fill, regular), then vehicles (fill,
        regular); a fill file is left out when the warm-up is 0 or already long enough.

    Raises:
        GenerationError: a tool failed (the message names the tool, the seed and the tool's
            last stderr line).
    """
    _check_seed(seed)
    workdir = Path(workdir).resolve()
    workdir.mkdir(parents=True, exist_ok=True)
    home = _sumo_home()
    netgenerate = home / "bin" / "netgenerate"
    random_trips = home / "tools" / "randomTrips.py"
    net = workdir / "grid.net.xml"
    seed_s = str(int(seed))
    # 4 arms x 1 lane x 13.89 m/s = 55.6 m/s of incoming lane speed; the default threshold
    # (69.4 m/s) would leave single-lane grids without traffic lights.
    tls = ["--tls.guess", "--tls.guess.threshold", "40"] if cfg.traffic_lights else []

    _run_tool(
        "netgenerate",
        [
            str(netgenerate),
            "--grid",
            "--grid.number", str(cfg.grid_number),
            "--grid.length", f"{cfg.grid_length:g}",
            "--grid.attach-length", f"{cfg.grid_length / 2:g}",
            "--default.lanenumber", str(cfg.lanes),
            "--sidewalks.guess",
            "--crossings.guess",
            *tls,
            "--seed", seed_s,
            "--no-warnings",
            "--output-file", str(net),
        ],
        seed,
        workdir,
        home,
    )

    routes: list[Path] = []
    for kind in ("pedestrians", "vehicles"):
        for fill in (True, False):
            out = _random_trips(cfg, seed, workdir, home, random_trips, net, kind, fill)
            if out is not None:
                routes.append(out)
    return ScenarioFiles(net=net, routes=tuple(routes))


# Rough mean time (s) an agent spends in the network, per metre of grid side
# (grid_number * grid_length), measured on the default scene (3 x 100 m: pedestrians ~225 s,
# vehicles ~75 s). Only used to size the warm-up "fill" demand below.
_LIFETIME_PER_M = {"pedestrians": 0.75, "vehicles": 0.25}


def _random_trips(
    cfg: SumoGridConfig,
    seed: int,
    workdir: Path,
    home: Path,
    script: Path,
    net: Path,
    kind: str,
    fill: bool,
) -> Path | None:
    """Run ``randomTrips.py`` for one demand stream; return its route file (None: no stream).

    The regular stream departs over ``[0, warmup_s + duration_s)`` at one agent per period
    (pedestrians anywhere on a sidewalk, vehicles mostly from the fringe). A walk or drive takes
    longer than a typical warm-up, so a regular stream alone would still be filling the network
    while it is recorded; the extra *fill* stream departs during the warm-up only, anywhere in
    the network, sized so that the population at the end of the warm-up is about the
    steady-state one (``lifetime / period``).
    """
    period = cfg.pedestrian_period_s if kind == "pedestrians" else cfg.vehicle_period_s
    begin = 0.0
    end = cfg.warmup_s + cfg.duration_s
    if fill:
        lifetime = _LIFETIME_PER_M[kind] * cfg.grid_number * cfg.grid_length
        n_fill = (lifetime - cfg.warmup_s) / period
        if cfg.warmup_s <= 0.0 or n_fill < 1.0:
            return None
        end = cfg.warmup_s
        period = cfg.warmup_s / n_fill
    stem = f"{kind}{'_fill' if fill else ''}"
    prefix = ("p" if kind == "pedestrians" else "v") + ("f" if fill else "")
    args = [
        sys.executable,
        str(script),
        "--net-file", str(net),
        "--begin", f"{begin:g}",
        "--end", f"{end:g}",
        "--period", f"{period:.6g}",
        "--random-depart",
        "--random-departpos",
        "--prefix", prefix,
        "--seed", str((int(seed) + (1000003 if fill else 0)) % 2**31),
    ]
    if kind == "pedestrians":
        routes = workdir / f"{stem}.rou.xml"
        args += [
            "--pedestrians",
            "--random-arrivalpos",
            "--min-distance", f"{cfg.grid_length / 2:g}",
            "--output-trip-file", str(routes),
        ]
    else:
        routes = workdir / f"{stem}.rou.xml"
        args += [
            "--min-distance", f"{cfg.grid_length:g}",
            "--output-trip-file", str(workdir / f"{stem}.trips.xml"),
            "--route-file", str(routes),
        ]
        if not fill:
            args += ["--fringe-factor", "10"]
    _run_tool(f"randomTrips.py ({stem.replace('_', ' ')})", args, seed, workdir, home)
    if not routes.is_file():
        raise GenerationError(
            f"randomTrips.py ({stem.replace('_', ' ')}) failed (seed {seed}): "
            f"it did not write {routes.name}"
        )
    return routes


def junction_positions(net: Path) -> np.ndarray:
    """World x/y of the traffic-light-controlled junctions of a SUMO network.

    Falls back to all junctions that are neither internal, nor dead ends, nor fringe nodes (the
    far ends of the attached outer streets) when the network has no traffic lights.

    Args:
        net: a ``.net.xml`` file.

    Returns:
        (J, 2) float64 metres, sorted by x, then y.
    """
    try:
        root = ET.parse(str(net)).getroot()
    except (OSError, ET.ParseError) as exc:
        raise GenerationError(f"junction_positions: cannot read {net}: {exc}") from None
    tls: list[tuple[float, float]] = []
    other: list[tuple[float, float]] = []
    for j in root.iter("junction"):
        jtype = j.get("type", "")
        if jtype == "internal" or j.get("id", "").startswith(":"):
            continue
        xy = (float(j.get("x", "nan")), float(j.get("y", "nan")))
        if jtype.startswith("traffic_light"):
            tls.append(xy)
        elif (
            jtype != "dead_end"
            and j.get("fringe") != "outer"
            and len((j.get("incLanes") or "").split()) > 0
        ):
            other.append(xy)
    chosen = tls if tls else other
    arr = np.asarray(sorted(chosen), dtype=np.float64).reshape(-1, 2)
    return arr


def net_bounds(net: Path) -> np.ndarray:
    """Bounding box of a SUMO network in world coordinates.

    Args:
        net: a ``.net.xml`` file.

    Returns:
        (4,) float64 metres: ``xmin, ymin, xmax, ymax`` (the ``convBoundary`` of the net).
    """
    for _, elem in ET.iterparse(str(net), events=("start",)):
        if elem.tag == "location":
            return np.asarray(
                [float(v) for v in elem.get("convBoundary", "").split(",")], dtype=np.float64
            )
    raise GenerationError(f"net_bounds: {net} has no <location> element")


# ---------------------------------------------------------------------------------------------
# Simulation
# ---------------------------------------------------------------------------------------------


def _sumo_args(files: ScenarioFiles, cfg: SumoGridConfig, seed: int) -> list[str]:
    return [
        "sumo",
        "--net-file", str(files.net),
        "--route-files", ",".join(str(p) for p in files.routes),
        "--begin", "0",
        "--step-length", f"{cfg.step_s:g}",
        "--seed", str(int(seed)),
        # Never teleport: a teleport would be a jump in a recorded track.
        "--time-to-teleport", "-1",
        "--pedestrian.model", "striping",
        "--no-step-log", "true",
        "--no-warnings", "true",
        "--duration-log.disable", "true",
        "--verbose", "false",
    ]


def _sumo_version(libsumo: Any) -> str:
    try:
        text = str(libsumo.getVersion()[1])
    except Exception:  # noqa: BLE001
        text = ""
    for token in text.replace("SUMO", " ").split():
        if token[:1].isdigit():
            return token
    try:
        from importlib.metadata import version

        return version("libsumo")
    except Exception:  # noqa: BLE001
        return text or "unknown"


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


@contextlib.contextmanager
def _simulation(files: ScenarioFiles, cfg: SumoGridConfig, seed: int) -> Iterator[Any]:
    """A started libsumo simulation; any libsumo failure becomes a GenerationError naming the seed.

    libsumo runs one simulation per process: it is always closed on the way out.
    """
    import libsumo

    try:
        libsumo.start(_sumo_args(files, cfg, seed))
        yield libsumo
    except GenerationError:
        raise
    except Exception as exc:  # noqa: BLE001 - libsumo raises several exception types
        raise GenerationError(f"sumo failed (seed {seed}): {_one_line(exc)}") from None
    finally:
        try:
            libsumo.close()
        except Exception:  # noqa: BLE001 - nothing was started
            pass


# ---------------------------------------------------------------------------------------------
# The dedicated camera carrier
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Streets:
    """The inner streets of a grid network: edges whose two ends are grid junctions.

    Fringe nodes (the far ends of the short attached outer streets) have one neighbouring
    junction; grid junctions have at least two.

    Attributes:
        edges: ids of the inner streets, sorted.
        lanes: per street, its vehicle lanes (ids), rightmost first.
        length: per street, the length of its vehicle lanes (m).
        speed: per street, the speed limit of its vehicle lanes (m/s).
        successors: per street, the inner streets a vehicle can turn into at its end, U-turns
            left out, sorted.
    """

    edges: tuple[str, ...]
    lanes: Mapping[str, tuple[str, ...]]
    length: Mapping[str, float]
    speed: Mapping[str, float]
    successors: Mapping[str, tuple[str, ...]]


def _inner_streets(traci: Any) -> _Streets:
    """The inner streets of the running simulation's network (a few hundred cheap calls)."""
    normal = sorted(e for e in traci.edge.getIDList() if not e.startswith(":"))
    ends = {e: (traci.edge.getFromJunction(e), traci.edge.getToJunction(e)) for e in normal}
    neighbours: dict[str, set[str]] = {}
    for a, b in ends.values():
        neighbours.setdefault(a, set()).add(b)
        neighbours.setdefault(b, set()).add(a)
    grid = {j for j, n in neighbours.items() if len(n) >= 2}
    lanes: dict[str, tuple[str, ...]] = {}
    for e in normal:
        if ends[e][0] in grid and ends[e][1] in grid:
            ids = [f"{e}_{k}" for k in range(traci.edge.getLaneNumber(e))]
            own = tuple(ln for ln in ids if "passenger" in traci.lane.getAllowed(ln))
            if own:
                lanes[e] = own
    successors: dict[str, tuple[str, ...]] = {}
    for e, own in lanes.items():
        reached = {
            traci.lane.getEdgeID(link[0])
            for ln in own
            for link in traci.lane.getLinks(ln)
            if link[6] != "t"
        }
        successors[e] = tuple(
            sorted(n for n in reached if n in lanes and ends[n][1] != ends[e][0])
        )
    return _Streets(
        edges=tuple(sorted(lanes)),
        lanes=lanes,
        length={e: float(traci.lane.getLength(own[0])) for e, own in lanes.items()},
        speed={e: float(traci.lane.getMaxSpeed(own[0])) for e, own in lanes.items()},
        successors=successors,
    )


def _carrier_route(
    streets: _Streets, rng: np.random.Generator, length_m: float, seed: int
) -> list[str]:
    """A random walk over the inner streets, ``length_m`` metres long after its first street.

    Each next street is drawn uniformly among the current one's successors (no U-turns).

    Raises:
        GenerationError: the network has no inner street, or the walk reaches a street with no
            successor (the message names ``sumo.carrier_s`` and the seed).
    """
    if not streets.edges:
        raise GenerationError(
            f"sumo.carrier_s: the network has no inner street for the carrier (seed {seed})"
        )
    edge = streets.edges[int(rng.integers(len(streets.edges)))]
    route = [edge]
    total = 0.0
    while total < length_m:
        options = streets.successors[edge]
        if not options:
            raise GenerationError(
                f"sumo.carrier_s: the carrier's route cannot go on after street {edge} "
                f"(seed {seed})"
            )
        edge = options[int(rng.integers(len(options)))]
        route.append(edge)
        total += streets.length[edge]
    return route


def _add_carrier(traci: Any, route: list[str], attempt: int, seed: int) -> None:
    """Schedule the dedicated carrier to depart now on ``route`` (street ids); a later
    ``attempt`` first withdraws the one scheduled before (still waiting to get on).

    Its vehicle type (made on the first attempt) is SUMO's default car with a fixed speed factor;
    it departs at a free random point of its first street (SUMO's seeded ``random_free``), on the
    best lane, as fast as is safe. ``attempt`` numbers the route id (``carrier#<attempt>``).

    Raises:
        GenerationError: SUMO refuses the vehicle (the message names ``sumo.carrier_s`` and the
            seed).
    """
    try:
        if attempt > 0:
            traci.vehicle.remove(CARRIER_ID)
        else:
            traci.vehicletype.copy("DEFAULT_VEHTYPE", CARRIER_ID)
            traci.vehicletype.setSpeedFactor(CARRIER_ID, _CARRIER_SPEED_FACTOR)
            traci.vehicletype.setSpeedDeviation(CARRIER_ID, 0.0)
        route_id = f"{CARRIER_ID}#{attempt}"
        traci.route.add(route_id, route)
        traci.vehicle.add(
            CARRIER_ID,
            route_id,
            typeID=CARRIER_ID,
            depart="now",
            departLane="best",
            departPos="random_free",
            departSpeed="max",
        )
    except Exception as exc:  # noqa: BLE001 - libsumo raises several exception types
        raise GenerationError(
            f"sumo.carrier_s: SUMO refused the carrier (seed {seed}): {_one_line(exc)}"
        ) from None


def _warm_up(traci: Any, cfg: SumoGridConfig, seed: int, route: int = 0) -> _Streets | None:
    """Simulate the ``warmup_steps`` steps before the first frame.

    With ``cfg.carrier_s > 0`` the dedicated carrier is scheduled ``min(warmup_s, 10 s)`` before
    the end of the warm-up on a seeded random walk (:func:`_carrier_route`, sized for that lead
    plus ``carrier_s`` seconds at the fastest lane speed, plus 200 m); while it has not got onto
    the network (its first street's insertion queue can be stuck behind a blocked car), it is
    withdrawn every second and scheduled again on a new walk. Seeded by
    ``np.random.default_rng([seed, 7])``.

    Returns:
        The inner streets (None without a dedicated carrier).

    Raises:
        GenerationError: no route can be built or SUMO refuses the carrier (the message names
            ``sumo.carrier_s`` and the seed).
    """
    step = traci.simulationStep
    if cfg.carrier_s <= 0:
        for _ in range(cfg.warmup_steps):
            step()
        return None
    try:
        streets = _inner_streets(traci)
    except Exception as exc:  # noqa: BLE001
        raise GenerationError(
            f"sumo.carrier_s: cannot read the network's streets (seed {seed}): {_one_line(exc)}"
        ) from None
    rng = np.random.default_rng([int(seed), _CARRIER_STREAM] + ([int(route)] if route else []))
    lead = min(cfg.warmup_steps, int(round(_CARRIER_LEAD_S / cfg.step_s)))
    retry = max(1, int(round(_CARRIER_RETRY_S / cfg.step_s)))
    top = max(streets.speed.values(), default=0.0) * _CARRIER_SPEED_FACTOR
    length = top * (lead * cfg.step_s + cfg.carrier_s) + _CARRIER_MARGIN_M
    for _ in range(cfg.warmup_steps - lead):
        step()
    attempt = 0
    _add_carrier(traci, _carrier_route(streets, rng, length, seed), attempt, seed)
    for k in range(1, lead + 1):
        step()
        if k % retry == 0 and k < lead and CARRIER_ID not in traci.vehicle.getIDList():
            attempt += 1
            _add_carrier(traci, _carrier_route(streets, rng, length, seed), attempt, seed)
    return streets


def _after(shape: np.ndarray, s: float) -> np.ndarray:
    """The part of a polyline ``shape`` (K, 2) beyond arc length ``s`` (m): (K', 2), first the
    point at ``s`` (clipped to the polyline), then the vertices after it."""
    seg = np.hypot(*np.diff(shape, axis=0).T)
    if len(seg) == 0:
        return shape
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = min(max(s, 0.0), float(cum[-1]))
    k = min(int(np.searchsorted(cum, s, side="right")) - 1, len(seg) - 1)
    t = (s - cum[k]) / seg[k] if seg[k] > 0 else 0.0
    point = shape[k] + t * (shape[k + 1] - shape[k])
    return np.vstack([point, shape[k + 1:]])


def _link_to(traci: Any, lanes: tuple[str, ...], edge: str) -> tuple[list[str], str] | None:
    """From the first of ``lanes`` (ids) with a link onto ``edge``: the internal lanes across the
    junction and the lane of ``edge`` reached; None where none of them has such a link."""
    for lane in lanes:
        for link in traci.lane.getLinks(lane):
            if traci.lane.getEdgeID(link[0]) != edge:
                continue
            target, via, internal = link[0], link[4], []
            while via and len(internal) < 8:
                internal.append(via)
                nxt = [lk[4] for lk in traci.lane.getLinks(via) if lk[0] == target]
                via = nxt[0] if nxt else ""
            return internal, target
    return None


def _carrier_path_ahead(traci: Any, streets: _Streets) -> np.ndarray:
    """Centreline of the rest of the carrier's route, from its front bumper on: (P, 2) m.

    The rest of its current lane, then for each remaining street of its route the internal
    lanes across the junction and the street's lane. Empty (0, 2) where it is not on the network.
    """
    if CARRIER_ID not in traci.vehicle.getIDList():
        return np.zeros((0, 2), dtype=np.float64)
    lane = traci.vehicle.getLaneID(CARRIER_ID)
    route = traci.vehicle.getRoute(CARRIER_ID)
    index = traci.vehicle.getRouteIndex(CARRIER_ID)
    shape = np.asarray(traci.lane.getShape(lane), dtype=np.float64).reshape(-1, 2)
    geo = float(np.hypot(*np.diff(shape, axis=0).T).sum())
    scale = geo / max(float(traci.lane.getLength(lane)), 1e-9)
    pieces = [_after(shape, float(traci.vehicle.getLanePosition(CARRIER_ID)) * scale)]
    here: tuple[str, ...] = (lane,)
    if not lane.startswith(":"):
        here += tuple(ln for ln in streets.lanes.get(route[index], ()) if ln != lane)
    for edge in route[index + 1:]:
        link = _link_to(traci, here, edge)
        internal, target = link if link else ([], streets.lanes[edge][0])
        for ln in (*internal, target):
            pieces.append(np.asarray(traci.lane.getShape(ln), dtype=np.float64).reshape(-1, 2))
        here = (target, *(ln for ln in streets.lanes[edge] if ln != target))
    path = np.vstack(pieces)
    keep = np.concatenate([[True], np.hypot(*np.diff(path, axis=0).T) > 1e-6])
    return np.ascontiguousarray(path[keep])


def step_bare(files: ScenarioFiles, cfg: SumoGridConfig, seed: int) -> int:
    """Timing baseline: start SUMO as :func:`record` does and step it without recording.

    Args:
        files: scenario from :func:`build_scenario`.
        cfg: the configuration the scenario was built with.
        seed: SUMO's random seed.

    Returns:
        The number of steps taken, ``warmup_steps + n_frames``.

    Raises:
        GenerationError: SUMO failed (the message names the seed).
    """
    _check_seed(seed)
    taken = 0
    with _simulation(files, cfg, seed) as libsumo:
        _warm_up(libsumo, cfg, seed)
        taken += cfg.warmup_steps
        step = libsumo.simulationStep
        for _ in range(cfg.n_frames):
            step()
            taken += 1
    return taken


def record(files: ScenarioFiles, cfg: SumoGridConfig, seed: int, route: int = 0) -> RecordedTracks:
    """Simulate the scene and record every pedestrian and vehicle at every frame.

    Simulates ``warmup_steps`` steps unobserved, then ``n_frames`` steps, reading positions and
    angles through libsumo subscriptions (one query per domain and step). With
    ``cfg.carrier_s > 0`` the dedicated carrier (:func:`_warm_up`) is recorded like every
    vehicle, its subscription also reads its allowed speed, and the returned tracks name it
    (``carrier``, ``carrier_desired_speed``, ``carrier_path_ahead``).

    Args:
        files: scenario from :func:`build_scenario`.
        cfg: the configuration the scenario was built with.
        seed: SUMO's random seed.
        route: which of the dedicated carrier's seeded routes (0: the first; the stream of route
            ``k`` > 0 is ``np.random.default_rng([seed, 7, k])``).

    Returns:
        The recorded tracks (see :class:`RecordedTracks`).

    Raises:
        GenerationError: SUMO failed (the message names the seed), or the dedicated carrier
            could not be inserted before the first frame (the message names ``sumo.carrier_s``).
    """
    from libsumo import constants as tc

    pos_key = tc.VAR_POSITION
    ang_key = tc.VAR_ANGLE
    sub_vars = [pos_key, ang_key]
    speed_key = tc.VAR_ALLOWED_SPEED
    n_frames = cfg.n_frames
    with_carrier = cfg.carrier_s > 0
    desired = np.full(n_frames, np.nan) if with_carrier else None
    path_ahead = None
    _check_seed(seed)
    try:
        junctions = junction_positions(files.net)
    except GenerationError as exc:
        raise GenerationError(f"sumo failed (seed {seed}): {exc}") from None

    # Agent tables, in order of first appearance (re-sorted globally at the end).
    index: tuple[dict[str, int], dict[str, int]] = ({}, {})  # per domain: sumo id -> agent
    a_ids: list[str] = []
    a_types: list[str] = []
    a_dims: list[tuple[float, float, float]] = []
    # Per-row values.
    r_agent: list[int] = []
    r_frame: list[tuple[int, int]] = []  # (frame, rows recorded in it), per domain
    r_pos: list[tuple[float, float]] = []
    r_angle: list[float] = []

    with _simulation(files, cfg, seed) as libsumo:
        version = _sumo_version(libsumo)
        streets = _warm_up(libsumo, cfg, seed, route)
        step = libsumo.simulationStep

        domains = (
            (0, "veh:", "vehicle", libsumo.vehicle, libsumo.simulation.getDepartedIDList),
            (1, "ped:", "pedestrian", libsumo.person,
             libsumo.simulation.getDepartedPersonIDList),
        )
        # The carrier's subscription also reads its allowed speed.
        own_vars = [*sub_vars, speed_key]
        carrier_key = "veh:" + CARRIER_ID if with_carrier else None

        # Everything already on the network when recording starts.
        for _, prefix, _, dom, _ in domains:
            for sid in dom.getIDList():
                dom.subscribe(sid, own_vars if prefix + sid == carrier_key else sub_vars)

        for frame in range(n_frames):
            step()
            for code, prefix, kind, dom, departed in domains:
                for sid in departed():
                    dom.subscribe(sid, own_vars if prefix + sid == carrier_key else sub_vars)
                results = dom.getAllSubscriptionResults()
                if with_carrier and code == 0:
                    own = results.get(CARRIER_ID)
                    if own is not None:
                        desired[frame] = own[speed_key]
                    elif frame == 0:
                        raise GenerationError(
                            f"sumo.carrier_s: the carrier was not on the network when "
                            f"recording started (seed {seed})"
                        )
                if not results:
                    continue
                idx = index[code]
                new = results.keys() - idx.keys()
                if new:
                    for sid in sorted(new):
                        idx[sid] = len(a_ids)
                        a_ids.append(prefix + sid)
                        a_types.append(kind)
                        a_dims.append(
                            (
                                float(dom.getLength(sid)),
                                float(dom.getWidth(sid)),
                                float(dom.getHeight(sid)),
                            )
                        )
                r_agent.extend(map(idx.__getitem__, results))
                r_frame.append((frame, len(results)))
                vals = results.values()
                r_pos.extend([v[pos_key] for v in vals])
                r_angle.extend([v[ang_key] for v in vals])
        if with_carrier:
            path_ahead = _carrier_path_ahead(libsumo, streets)

    # Ties in first appearance between the two domains: both were sorted by id within their
    # domain; re-sort agents by (first frame, agent id) so the order is global.
    n_agents = len(a_ids)
    row_agent = np.asarray(r_agent, dtype=np.int64)
    fr = np.asarray(r_frame, dtype=np.int64).reshape(-1, 2)
    row_frame = np.repeat(fr[:, 0], fr[:, 1])
    first = np.full(n_agents, np.iinfo(np.int64).max, dtype=np.int64)
    np.minimum.at(first, row_agent, row_frame)
    ids = np.asarray(a_ids, dtype=str)
    order = np.lexsort((ids, first)) if n_agents else np.zeros(0, dtype=np.int64)
    remap = np.empty(n_agents, dtype=np.int64)
    remap[order] = np.arange(n_agents)
    row_agent = remap[row_agent]

    dims = np.asarray(a_dims, dtype=np.float64).reshape(-1, 3)[order]
    types = np.asarray(a_types, dtype=str)[order]
    ids = ids[order]

    rows = np.lexsort((row_frame, row_agent))
    row_agent = row_agent[rows]
    row_frame = row_frame[rows]
    pos = np.asarray(r_pos, dtype=np.float64).reshape(-1, 2)[rows]
    fx, fy = pos[:, 0], pos[:, 1]
    angle = np.asarray(r_angle, dtype=np.float64)[rows]

    heading = np.radians(90.0 - angle)
    heading = np.pi - np.mod(np.pi - heading, 2.0 * np.pi)  # wrap to (-pi, pi]
    half = 0.5 * dims[row_agent, 0] if len(rows) else np.zeros(0)
    x = fx - half * np.cos(heading)
    y = fy - half * np.sin(heading)
    carrier = -1
    if with_carrier:
        carrier = int(np.flatnonzero(ids == "veh:" + CARRIER_ID)[0])

    return RecordedTracks(
        agent_id=ids,
        agent_type=types,
        length=np.ascontiguousarray(dims[:, 0]),
        width=np.ascontiguousarray(dims[:, 1]),
        height=np.ascontiguousarray(dims[:, 2]),
        row_agent=row_agent.astype(np.int32),
        row_frame=row_frame.astype(np.int32),
        x=x,
        y=y,
        heading=heading,
        n_frames=n_frames,
        sumo_version=version,
        junctions=junctions,
        carrier=carrier,
        carrier_desired_speed=desired,
        carrier_path_ahead=path_ahead,
    )


def record_scene(cfg: SumoGridConfig, seed: int, scene_id: str) -> RecordedTracks:
    """The SUMO source's scene (:mod:`generators.sources`): :func:`build_scenario` into a temporary
    directory named for scene ``scene_id`` and this process (:func:`generators.workers.scene_temp_prefix`,
    so that what a killed run leaves is swept by the next one), then :func:`record`."""
    with tempfile.TemporaryDirectory(prefix=scene_temp_prefix(scene_id)) as tmp:
        files = build_scenario(cfg, seed, Path(tmp))
        least = 1.0
        for route in range(MAX_CARRIER_ROUTES if cfg.carrier_max_stopped < 1.0 else 1):
            rec = record(files, cfg, seed, route)
            stopped = carrier_stopped_fraction(rec, cfg.step_s)
            if stopped <= cfg.carrier_max_stopped:
                return rec
            least = min(least, stopped)
        raise GenerationError(f"sumo.carrier_max_stopped: the carrier was stopped in more than "
                              f"{cfg.carrier_max_stopped:g} of the frames on each of its {MAX_CARRIER_ROUTES} routes "
                              f"(seed {seed}; the least: {least:.2f}); raise it or thin the traffic")

