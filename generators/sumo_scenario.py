"""A SUMO grid scenario on disk: ``netgenerate`` for the network, SUMO's ``randomTrips.py`` and
``duarouter`` for the pedestrians' walks and the vehicles' routes (:func:`build_scenario`), and
the network's junctions and bounds read back from it. Every tool gets the scene's seed."""

from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oostraj_bench.infra.errors import ConfigError, GenerationError
from oostraj_bench.generators.sumo_config import SumoGridConfig, is_int




# Seconds any one external tool may run before it counts as failed.
_TOOL_TIMEOUT_S = 600.0


@dataclass(frozen=True)
class ScenarioFiles:
    """The SUMO input files of one scene.

    Attributes:
        net: the ``.net.xml`` network.
        routes: route files (pedestrians first, then vehicles), passed to SUMO in this order.
    """

    net: Path
    routes: tuple[Path, ...]


def check_seed(seed: int) -> None:
    if not is_int(seed) or not (0 <= int(seed) < 2**31):
        raise ConfigError(f"seed: expected an integer in [0, 2**31), got {seed!r}")


def sumo_home() -> Path:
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


def network_args(cfg: SumoGridConfig) -> list[str]:
    """netgenerate's network arguments for ``cfg``: the square grid (identity v2's call), a
    rectangular one (junctions and spacing per axis), or an irregular network (``--rand``)."""
    if cfg.irregular:
        return ["--rand", "--rand.iterations", str(2 * cfg.nx * cfg.ny), "--rand.bidi-probability", "1",
                "--rand.min-distance", f"{0.7 * cfg.lx:g}", "--rand.max-distance", f"{1.4 * cfg.lx:g}",
                "--rand.min-angle", "45"]
    if cfg.square:
        return ["--grid", "--grid.number", str(cfg.grid_number), "--grid.length", f"{cfg.grid_length:g}",
                "--grid.attach-length", f"{cfg.grid_length / 2:g}"]
    return ["--grid", "--grid.x-number", str(cfg.nx), "--grid.y-number", str(cfg.ny),
            "--grid.x-length", f"{cfg.lx:g}", "--grid.y-length", f"{cfg.ly:g}",
            "--grid.attach-length", f"{min(cfg.lx, cfg.ly) / 2:g}"]


def build_network(cfg: SumoGridConfig, seed: int, workdir: Path) -> Path:
    """Only the network of :func:`build_scenario` (the same call), into ``workdir``: for drawing
    a map's camera poles before its scenes run."""
    check_seed(seed)
    workdir = Path(workdir).resolve()
    workdir.mkdir(parents=True, exist_ok=True)
    home = sumo_home()
    net = workdir / "grid.net.xml"
    tls = ["--tls.guess", "--tls.guess.threshold", "40"] if cfg.traffic_lights else []
    net_seed = str(int(seed)) if cfg.net_seed < 0 else str(int(cfg.net_seed))
    _run_tool("netgenerate", [str(home / "bin" / "netgenerate"), *network_args(cfg), "--default.lanenumber",
                              str(cfg.lanes), "--sidewalks.guess", "--crossings.guess", *tls, "--seed", net_seed,
                              "--no-warnings", "--output-file", str(net)], seed, workdir, home)
    return net


def network_streets(net: Path) -> tuple[np.ndarray, np.ndarray]:
    """A network's junctions (J, 2) and streets (S, 2, 2) metres: the junctions with at least two
    neighbours (no dead end of an attached outer street), sorted by x then y, and every street
    between two of them (both ends, once per pair of junctions)."""
    try:
        root = ET.parse(str(net)).getroot()
    except (OSError, ET.ParseError) as exc:
        raise GenerationError(f"network_streets: cannot read {net}: {exc}") from None
    pos = {j.get("id"): (float(j.get("x")), float(j.get("y"))) for j in root.iter("junction")
           if j.get("type") != "internal" and not j.get("id", "").startswith(":")}
    pairs = {tuple(sorted((e.get("from"), e.get("to")))) for e in root.iter("edge")
             if e.get("function") is None and e.get("from") in pos and e.get("to") in pos and e.get("from") != e.get("to")}
    degree: dict[str, int] = {}
    for a, b in pairs:
        degree[a] = degree.get(a, 0) + 1
        degree[b] = degree.get(b, 0) + 1
    inner = {k for k, d in degree.items() if d >= 2}
    junctions = np.asarray(sorted(pos[k] for k in inner), dtype=np.float64).reshape(-1, 2)
    streets = np.asarray(sorted([pos[a], pos[b]] for a, b in pairs if a in inner and b in inner),
                         dtype=np.float64).reshape(-1, 2, 2)
    return junctions, streets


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
    net = build_network(cfg, seed, workdir)
    workdir = net.parent
    home = sumo_home()
    random_trips = home / "tools" / "randomTrips.py"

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
        lifetime = _LIFETIME_PER_M[kind] * (cfg.nx * cfg.lx + cfg.ny * cfg.ly) / 2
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
            "--min-distance", f"{min(cfg.lx, cfg.ly) / 2:g}",
            "--output-trip-file", str(routes),
        ]
    else:
        routes = workdir / f"{stem}.rou.xml"
        args += [
            "--min-distance", f"{min(cfg.lx, cfg.ly):g}",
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


def one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__
