"""The dedicated camera carrier of a SUMO scene (``sumo.carrier_s > 0``): vehicle ``carrier``, put on
the network through libsumo before the end of the warm-up (:func:`warm_up`), on a seeded random
walk over the grid's inner streets (no U-turns, never onto the short fringe streets) long enough
to keep it on the network for the whole recording, and the centreline of the rest of its route
at the end (:func:`carrier_path_ahead`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from oostraj_bench.infra.errors import GenerationError
from oostraj_bench.generators.sumo_config import SumoGridConfig
from oostraj_bench.generators.sumo_scenario import one_line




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


@dataclass(frozen=True)
class Streets:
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


def inner_streets(traci: Any) -> Streets:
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
    return Streets(
        edges=tuple(sorted(lanes)),
        lanes=lanes,
        length={e: float(traci.lane.getLength(own[0])) for e, own in lanes.items()},
        speed={e: float(traci.lane.getMaxSpeed(own[0])) for e, own in lanes.items()},
        successors=successors,
    )


def carrier_route(
    streets: Streets, rng: np.random.Generator, length_m: float, seed: int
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


def add_carrier(traci: Any, route: list[str], attempt: int, seed: int) -> None:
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
            f"sumo.carrier_s: SUMO refused the carrier (seed {seed}): {one_line(exc)}"
        ) from None


def warm_up(traci: Any, cfg: SumoGridConfig, seed: int, route: int = 0) -> Streets | None:
    """Simulate the ``warmup_steps`` steps before the first frame.

    With ``cfg.carrier_s > 0`` the dedicated carrier is scheduled ``min(warmup_s, 10 s)`` before
    the end of the warm-up on a seeded random walk (:func:`carrier_route`, sized for that lead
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
        streets = inner_streets(traci)
    except Exception as exc:  # noqa: BLE001
        raise GenerationError(
            f"sumo.carrier_s: cannot read the network's streets (seed {seed}): {one_line(exc)}"
        ) from None
    rng = np.random.default_rng([int(seed), _CARRIER_STREAM] + ([int(route)] if route else []))
    lead = min(cfg.warmup_steps, int(round(_CARRIER_LEAD_S / cfg.step_s)))
    retry = max(1, int(round(_CARRIER_RETRY_S / cfg.step_s)))
    top = max(streets.speed.values(), default=0.0) * _CARRIER_SPEED_FACTOR
    length = top * (lead * cfg.step_s + cfg.carrier_s) + _CARRIER_MARGIN_M
    for _ in range(cfg.warmup_steps - lead):
        step()
    attempt = 0
    add_carrier(traci, carrier_route(streets, rng, length, seed), attempt, seed)
    for k in range(1, lead + 1):
        step()
        if k % retry == 0 and k < lead and CARRIER_ID not in traci.vehicle.getIDList():
            attempt += 1
            add_carrier(traci, carrier_route(streets, rng, length, seed), attempt, seed)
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


def carrier_path_ahead(traci: Any, streets: Streets) -> np.ndarray:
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
