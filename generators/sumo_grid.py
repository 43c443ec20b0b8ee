"""SUMO grid scenes: pedestrians and vehicles around signalised intersections, recorded at 10 Hz.

The scene is a real SUMO simulation driven through ``libsumo``:

* :func:`~oostraj_bench.generators.sumo_scenario.build_scenario` runs ``netgenerate`` for a square grid of ``grid_number`` x
  ``grid_number`` junctions (each junction gets four arms: the outer ones are short attached
  streets of half the block length ending at fringe nodes), with guessed sidewalks, guessed
  pedestrian crossings and guessed traffic lights, and SUMO's own ``randomTrips.py`` for random
  pedestrian walks and for random vehicle trips that ``duarouter`` turns into routes.
* :func:`record` simulates a warm-up period (so the network is populated) and then records
  every step (one frame per ``step_s``) of every pedestrian and vehicle on the network, using
  one subscription query per domain and step.
* :func:`record_scene` does both for one scene of a task, in a temporary directory.
* :func:`step_bare` is the timing baseline: the same start and number of steps, no recording.

With ``carrier_s > 0`` a dedicated camera carrier (vehicle ``carrier``, agent ``veh:carrier``;
:mod:`~oostraj_bench.generators.sumo_carrier`) is inserted through libsumo before the end of the warm-up, on a seeded random walk over the grid's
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
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from oostraj_bench.infra.errors import GenerationError

from oostraj_bench.generators.recorded import RecordedTracks, carrier_stopped_fraction
from oostraj_bench.generators.sumo_carrier import CARRIER_ID, carrier_path_ahead, warm_up
from oostraj_bench.generators.sumo_config import MAX_CARRIER_ROUTES, SumoGridConfig
from oostraj_bench.generators.sumo_scenario import ScenarioFiles, build_scenario, check_seed, junction_positions, one_line
from oostraj_bench.generators.workers import scene_temp_prefix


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
        raise GenerationError(f"sumo failed (seed {seed}): {one_line(exc)}") from None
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
    check_seed(seed)
    taken = 0
    with _simulation(files, cfg, seed) as libsumo:
        warm_up(libsumo, cfg, seed)
        taken += cfg.warmup_steps
        step = libsumo.simulationStep
        for _ in range(cfg.n_frames):
            step()
            taken += 1
    return taken


@dataclass
class _Rows:
    """What a recording collects, frame by frame: the agents in order of first appearance (within a
    frame, vehicles then pedestrians, each by id), and per row its agent, position and angle as
    SUMO reports them (front bumper; degrees clockwise from north)."""

    ids: list[str] = field(default_factory=list)
    types: list[str] = field(default_factory=list)
    dims: list[tuple[float, float, float]] = field(default_factory=list)
    agent: list[int] = field(default_factory=list)
    frames: list[tuple[int, int]] = field(default_factory=list)   # (frame, rows recorded in it), per domain
    pos: list[tuple[float, float]] = field(default_factory=list)
    angle: list[float] = field(default_factory=list)


def _record_frames(libsumo: Any, cfg: SumoGridConfig, seed: int, desired: np.ndarray | None) -> _Rows:
    """Step the warmed-up simulation ``cfg.n_frames`` times, reading every vehicle's and
    pedestrian's position and angle through one subscription query per domain and step; the
    carrier's subscription also reads its allowed speed, into ``desired`` (n_frames,)."""
    from libsumo import constants as tc

    pos_key, ang_key, speed_key = tc.VAR_POSITION, tc.VAR_ANGLE, tc.VAR_ALLOWED_SPEED
    sub_vars = [pos_key, ang_key]
    own_vars = [*sub_vars, speed_key]
    carrier_key = "veh:" + CARRIER_ID if desired is not None else None
    domains = (
        (0, "veh:", "vehicle", libsumo.vehicle, libsumo.simulation.getDepartedIDList),
        (1, "ped:", "pedestrian", libsumo.person, libsumo.simulation.getDepartedPersonIDList),
    )
    rows = _Rows()
    index: tuple[dict[str, int], dict[str, int]] = ({}, {})  # per domain: sumo id -> agent
    for _, prefix, _, dom, _ in domains:                       # already on the network at the start
        for sid in dom.getIDList():
            dom.subscribe(sid, own_vars if prefix + sid == carrier_key else sub_vars)
    for frame in range(cfg.n_frames):
        libsumo.simulationStep()
        for code, prefix, kind, dom, departed in domains:
            for sid in departed():
                dom.subscribe(sid, own_vars if prefix + sid == carrier_key else sub_vars)
            results = dom.getAllSubscriptionResults()
            if desired is not None and code == 0:
                own = results.get(CARRIER_ID)
                if own is not None:
                    desired[frame] = own[speed_key]
                elif frame == 0:
                    raise GenerationError(f"sumo.carrier_s: the carrier was not on the network when "
                                          f"recording started (seed {seed})")
            if not results:
                continue
            idx = index[code]
            for sid in sorted(results.keys() - idx.keys()):
                idx[sid] = len(rows.ids)
                rows.ids.append(prefix + sid)
                rows.types.append(kind)
                rows.dims.append((float(dom.getLength(sid)), float(dom.getWidth(sid)), float(dom.getHeight(sid))))
            rows.agent.extend(map(idx.__getitem__, results))
            rows.frames.append((frame, len(results)))
            vals = results.values()
            rows.pos.extend([v[pos_key] for v in vals])
            rows.angle.extend([v[ang_key] for v in vals])
    return rows


def _tracks(rows: _Rows, cfg: SumoGridConfig, version: str, junctions: np.ndarray, desired: np.ndarray | None,
            path_ahead: np.ndarray | None) -> RecordedTracks:
    """The recording as :class:`RecordedTracks`: agents sorted by (first frame, id), rows by
    (agent, frame), positions moved from the front bumper to the footprint centre, SUMO's angle
    (degrees clockwise from north) turned into a heading (radians from +x, counter-clockwise,
    wrapped to (-pi, pi])."""
    # Ties in first appearance between the two domains: both were sorted by id within their
    # domain; re-sort agents by (first frame, agent id) so the order is global.
    n_agents = len(rows.ids)
    row_agent = np.asarray(rows.agent, dtype=np.int64)
    fr = np.asarray(rows.frames, dtype=np.int64).reshape(-1, 2)
    row_frame = np.repeat(fr[:, 0], fr[:, 1])
    first = np.full(n_agents, np.iinfo(np.int64).max, dtype=np.int64)
    np.minimum.at(first, row_agent, row_frame)
    ids = np.asarray(rows.ids, dtype=str)
    order = np.lexsort((ids, first)) if n_agents else np.zeros(0, dtype=np.int64)
    remap = np.empty(n_agents, dtype=np.int64)
    remap[order] = np.arange(n_agents)
    row_agent = remap[row_agent]
    dims = np.asarray(rows.dims, dtype=np.float64).reshape(-1, 3)[order]
    types = np.asarray(rows.types, dtype=str)[order]
    ids = ids[order]

    keep = np.lexsort((row_frame, row_agent))
    row_agent, row_frame = row_agent[keep], row_frame[keep]
    pos = np.asarray(rows.pos, dtype=np.float64).reshape(-1, 2)[keep]
    angle = np.asarray(rows.angle, dtype=np.float64)[keep]
    heading = np.radians(90.0 - angle)
    heading = np.pi - np.mod(np.pi - heading, 2.0 * np.pi)  # wrap to (-pi, pi]
    half = 0.5 * dims[row_agent, 0] if len(keep) else np.zeros(0)
    carrier = int(np.flatnonzero(ids == "veh:" + CARRIER_ID)[0]) if desired is not None else -1
    return RecordedTracks(
        agent_id=ids, agent_type=types,
        length=np.ascontiguousarray(dims[:, 0]), width=np.ascontiguousarray(dims[:, 1]),
        height=np.ascontiguousarray(dims[:, 2]),
        row_agent=row_agent.astype(np.int32), row_frame=row_frame.astype(np.int32),
        x=pos[:, 0] - half * np.cos(heading), y=pos[:, 1] - half * np.sin(heading), heading=heading,
        n_frames=cfg.n_frames, sumo_version=version, junctions=junctions,
        carrier=carrier, carrier_desired_speed=desired, carrier_path_ahead=path_ahead,
    )


def record(files: ScenarioFiles, cfg: SumoGridConfig, seed: int, route: int = 0) -> RecordedTracks:
    """Simulate the scene and record every pedestrian and vehicle at every frame.

    Simulates ``warmup_steps`` steps unobserved, then ``n_frames`` steps, reading positions and
    angles through libsumo subscriptions (:func:`_record_frames`). With ``cfg.carrier_s > 0``
    the dedicated carrier (:func:`~oostraj_bench.generators.sumo_carrier.warm_up`) is recorded
    like every vehicle, its subscription also reads its allowed speed, and the returned tracks
    name it (``carrier``, ``carrier_desired_speed``, ``carrier_path_ahead``).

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
    desired = np.full(cfg.n_frames, np.nan) if cfg.carrier_s > 0 else None
    path_ahead = None
    check_seed(seed)
    try:
        junctions = junction_positions(files.net)
    except GenerationError as exc:
        raise GenerationError(f"sumo failed (seed {seed}): {exc}") from None
    with _simulation(files, cfg, seed) as libsumo:
        version = _sumo_version(libsumo)
        streets = warm_up(libsumo, cfg, seed, route)
        rows = _record_frames(libsumo, cfg, seed, desired)
        if desired is not None:
            path_ahead = carrier_path_ahead(libsumo, streets)
    return _tracks(rows, cfg, version, junctions, desired, path_ahead)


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

