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
* :func:`step_bare` is the timing baseline: the same start and number of steps, no recording.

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
import xml.etree.ElementTree as ET
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Iterator, Mapping

import numpy as np

from oostraj_bench.errors import ConfigError, GenerationError

__all__ = [
    "SumoGridConfig",
    "ScenarioFiles",
    "RecordedTracks",
    "build_scenario",
    "junction_positions",
    "net_bounds",
    "record",
    "step_bare",
]

# Seconds any one external tool may run before it counts as failed.
_TOOL_TIMEOUT_S = 600.0

# The shortest step (= frame period) accepted: 100 Hz. Shorter ones only multiply the bytes
# (``step_s = 0.002`` wrote 159 MB for one scene) without adding motion to the tracks.
MIN_STEP_S = 0.01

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


def _check_step(step: Any, fail: Any) -> None:
    """``step_s`` must be in [MIN_STEP_S, 1] s and a whole number of milliseconds: SUMO counts time
    in 1 ms steps, so another step would run at a rounded length while its frames are labelled
    with the unrounded one."""
    if not _is_real(step) or not (MIN_STEP_S <= float(step) <= 1.0):
        fail("step_s", f"a step in [{MIN_STEP_S:g}, 1] seconds (at most {1 / MIN_STEP_S:g} frames per second)")
    ms = float(step) * 1000.0
    if abs(ms - round(ms)) > 1e-9 * ms:
        fail("step_s", "a whole number of milliseconds, such as 0.1 or 0.025 (SUMO counts time in 1 ms)")


def _check_fields(values: Mapping[str, Any], where: str) -> dict[str, Any]:
    """Validate the raw field values of a :class:`SumoGridConfig`; return them normalised.

    Raises :class:`ConfigError` with a one-line message ``"<where>.<field>: expected ..., got
    <value>"`` for the first invalid field.
    """

    def fail(name: str, expected: str) -> None:
        raise ConfigError(f"{where}.{name}: expected {expected}, got {values[name]!r}")

    out: dict[str, Any] = {}

    def int_field(name: str, lo: int, hi: int) -> None:
        v = values[name]
        if not _is_int(v) or not (lo <= int(v) <= hi):
            fail(name, f"an integer in [{lo}, {hi}]")
        out[name] = int(v)

    def real_field(name: str, lo: float, hi: float, lo_open: bool, unit: str) -> None:
        v = values[name]
        ok = _is_real(v)
        if ok:
            f = float(v)
            ok = (f > lo if lo_open else f >= lo) and f <= hi
        if not ok:
            bracket = "(" if lo_open else "["
            fail(name, f"a number in {bracket}{lo:g}, {hi:g}] {unit}")
        out[name] = float(v)

    v = values["grid_number"]
    if not _is_int(v) or int(v) < 2:
        fail("grid_number", "an integer >= 2")
    if int(v) > 30:
        fail("grid_number", "an integer <= 30")
    out["grid_number"] = int(v)
    real_field("grid_length", 30.0, 10000.0, False, "metres")
    int_field("lanes", 1, 4)
    real_field("duration_s", 0.0, 86400.0, True, "seconds")
    real_field("warmup_s", 0.0, 86400.0, False, "seconds")
    _check_step(values["step_s"], fail)
    out["step_s"] = float(values["step_s"])
    real_field("pedestrian_period_s", 0.0, 3600.0, True, "seconds")
    real_field("vehicle_period_s", 0.0, 3600.0, True, "seconds")

    step = out["step_s"]
    for name in ("duration_s", "warmup_s"):
        ratio = out[name] / step
        if abs(ratio - round(ratio)) > 1e-6 * max(1.0, ratio):
            fail(name, f"a multiple of step_s={step:g} seconds")
    if round(out["duration_s"] / step) < 1:
        fail("duration_s", "at least one step_s")
    return out


@dataclass(frozen=True)
class SumoGridConfig:
    """Parameters of a SUMO grid scene.

    Attributes:
        grid_number: junctions per side of the square grid (>= 2).
        grid_length: metres between neighbouring junctions (>= 30).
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
    """

    grid_number: int = 3
    grid_length: float = 100.0
    lanes: int = 1
    duration_s: float = 120.0
    warmup_s: float = 40.0
    step_s: float = 0.1
    pedestrian_period_s: float = 2.0
    vehicle_period_s: float = 2.0

    def __post_init__(self) -> None:
        raw = {f.name: getattr(self, f.name) for f in fields(self)}
        for name, value in _check_fields(raw, "sumo").items():
            object.__setattr__(self, name, value)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], where: str = "sumo") -> "SumoGridConfig":
        """Build a config from a mapping (e.g. a TOML table); missing keys take the defaults.

        Raises :class:`ConfigError` naming ``<where>.<key>`` for an unknown key or a bad value.
        """
        if not isinstance(d, Mapping):
            raise ConfigError(f"{where}: expected a table of settings, got {type(d).__name__}")
        known = [f.name for f in fields(cls)]
        for key in d:
            if key not in known:
                raise ConfigError(
                    f"{where}.{key}: unknown key; expected one of {', '.join(known)}"
                )
        values = {f.name: d.get(f.name, f.default) for f in fields(cls)}
        return cls(**_check_fields(values, where))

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

    Runs ``netgenerate`` (grid with attached outer streets, sidewalks, crossings and traffic
    lights guessed) and ``randomTrips.py`` for pedestrian walks (``--pedestrians``, validated
    by SUMO's router) and for vehicle trips routed by ``duarouter`` (``-r``). Regular departures
    cover ``[0, warmup_s + duration_s)``; an extra warm-up "fill" stream per agent type
    (departing anywhere in the network during the warm-up) brings the population close to its
    steady state by the time recording starts. Deterministic in ``seed``.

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
            "--tls.guess",
            # 4 arms x 1 lane x 13.89 m/s = 55.6 m/s of incoming lane speed; the default
            # threshold (69.4 m/s) would leave single-lane grids without traffic lights.
            "--tls.guess.threshold", "40",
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

    Falls back to all junctions that are neither internal nor dead ends when the network has no
    traffic lights.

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
        elif jtype != "dead_end" and len((j.get("incLanes") or "").split()) > 0:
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


@dataclass
class RecordedTracks:
    """All agents of one recorded scene, one row per (agent, frame) present.

    Attributes:
        agent_id: (A,) str, unique, ``"ped:<sumo id>"`` or ``"veh:<sumo id>"``.
        agent_type: (A,) str, ``"pedestrian"`` or ``"vehicle"``.
        length: (A,) float64 metres (SUMO's length of the vehicle or person).
        width: (A,) float64 metres.
        height: (A,) float64 metres.
        row_agent: (M,) int32 index into the agent arrays.
        row_frame: (M,) int32 frame index in [0, n_frames); frame 0 is the first step after the
            warm-up, frame k is at simulated time ``warmup_s + (k + 1) * step_s``.
        x: (M,) float64 metres east, centre of the footprint on the ground.
        y: (M,) float64 metres north.
        heading: (M,) float64 radians, 0 along +x, counter-clockwise, in (-pi, pi].
        n_frames: number of recorded frames, ``round(duration_s / step_s)``.
        sumo_version: SUMO version string, e.g. ``"1.28.0"``.
        junctions: (J, 2) float64 metres, from :func:`junction_positions`.

    Rows are sorted by (agent index, frame); agent indices follow the order of first
    appearance, ties broken by ``agent_id``.
    """

    agent_id: np.ndarray
    agent_type: np.ndarray
    length: np.ndarray
    width: np.ndarray
    height: np.ndarray
    row_agent: np.ndarray
    row_frame: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    n_frames: int
    sumo_version: str
    junctions: np.ndarray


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
    n_steps = cfg.warmup_steps + cfg.n_frames
    taken = 0
    with _simulation(files, cfg, seed) as libsumo:
        step = libsumo.simulationStep
        for _ in range(n_steps):
            step()
            taken += 1
    return taken


def record(files: ScenarioFiles, cfg: SumoGridConfig, seed: int) -> RecordedTracks:
    """Simulate the scene and record every pedestrian and vehicle at every frame.

    Simulates ``warmup_steps`` steps unobserved, then ``n_frames`` steps, reading positions and
    angles through libsumo subscriptions (one query per domain and step).

    Args:
        files: scenario from :func:`build_scenario`.
        cfg: the configuration the scenario was built with.
        seed: SUMO's random seed.

    Returns:
        The recorded tracks (see :class:`RecordedTracks`).

    Raises:
        GenerationError: SUMO failed (the message names the seed).
    """
    from libsumo import constants as tc

    pos_key = tc.VAR_POSITION
    ang_key = tc.VAR_ANGLE
    sub_vars = [pos_key, ang_key]
    n_frames = cfg.n_frames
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
        step = libsumo.simulationStep
        for _ in range(cfg.warmup_steps):
            step()

        domains = (
            (0, "veh:", "vehicle", libsumo.vehicle, libsumo.simulation.getDepartedIDList),
            (1, "ped:", "pedestrian", libsumo.person,
             libsumo.simulation.getDepartedPersonIDList),
        )
        # Everything already on the network when recording starts.
        for _, _, _, dom, _ in domains:
            for sid in dom.getIDList():
                dom.subscribe(sid, sub_vars)

        for frame in range(n_frames):
            step()
            for code, prefix, kind, dom, departed in domains:
                for sid in departed():
                    dom.subscribe(sid, sub_vars)
                results = dom.getAllSubscriptionResults()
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
    )
