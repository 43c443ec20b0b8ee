"""``RecordedTracks``: what every scene source (:mod:`generators.sources`) hands the pipeline.

One row per (agent, frame) present, in the simulator's own ground frame (metres, x east, y north,
heading counter-clockwise from +x, radians in (-pi, pi]). A source whose camera rides on one of
its agents names that agent (``carrier``) and may say what that vehicle's own planner knows: its
desired speed per frame (``carrier_desired_speed``, the speed it would drive on a free road) and
the centreline of its route beyond the last recorded position (``carrier_path_ahead``), from which
:mod:`generators.ego_plan` builds the traffic-free plan of the ego inputs.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np


@dataclass
class RecordedTracks:
    """All agents of one recorded scene, one row per (agent, frame) present.

    Attributes:
        agent_id: (A,) str, unique, ``"ped:<sumo id>"`` or ``"veh:<sumo id>"``.
        agent_type: (A,) str, ``"pedestrian"`` or ``"vehicle"``.
        length: (A,) float64 metres (the simulator's length of the vehicle or person).
        width: (A,) float64 metres.
        height: (A,) float64 metres.
        row_agent: (M,) int32 index into the agent arrays.
        row_frame: (M,) int32 frame index in [0, n_frames); frame 0 is the first step after the
            warm-up.
        x: (M,) float64 metres east, centre of the footprint on the ground.
        y: (M,) float64 metres north.
        heading: (M,) float64 radians, 0 along +x, counter-clockwise, in (-pi, pi].
        n_frames: number of recorded frames.
        sumo_version: the simulator's version string (SUMO's, or highway-env's).
        junctions: (J, 2) float64 metres (the street grid's junctions; empty off the grid).
        carrier: index of the agent that carries an ego camera, chosen by the source; -1 where
            the source does not choose (the pipeline then picks one, :func:`choose_ego`).
        carrier_desired_speed: (n_frames,) float64 m/s, the carrier's free-road desired speed on
            each frame (its lane's limit times its own speed factor; NaN where absent); None
            where the source does not know it.
        carrier_path_ahead: (P, 2) float64 metres, the centreline of the carrier's route beyond
            its last recorded position, in driving order; None where unknown (the plan then
            goes straight on along the last heading).

    Rows are sorted by (agent index, frame).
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
    carrier: int = -1
    carrier_desired_speed: np.ndarray | None = None
    carrier_path_ahead: np.ndarray | None = None

    def on_grid(self, exact: bool = False) -> "RecordedTracks":
        """These tracks with every float rounded to the float grid
        (:mod:`oostraj_bench.data.float_grid`): positions, sizes, junctions and the path ahead to
        1e-3 m, headings to 1e-5 rad, the desired speed to 1e-3 m/s. What the pipeline computes
        from them then starts from the same bits on every machine, whatever the simulator's
        arithmetic did in the last ulps. ``exact``: with a band about each tie
        (:func:`~oostraj_bench.data.float_grid.round_exact`), so that a simulator's exact decimal
        on a tie of the grid rounds alike on every machine (the exact grid)."""
        from oostraj_bench.data.float_grid import round_exact, round_to

        rnd = round_exact if exact else round_to

        def opt(a: np.ndarray | None, unit: str) -> np.ndarray | None:
            return None if a is None else rnd(a, unit)

        return dataclasses.replace(
            self, length=rnd(self.length, "m"), width=rnd(self.width, "m"),
            height=rnd(self.height, "m"), x=rnd(self.x, "m"), y=rnd(self.y, "m"),
            heading=rnd(self.heading, "rad"), junctions=rnd(self.junctions, "m").reshape(-1, 2),
            carrier_desired_speed=opt(self.carrier_desired_speed, "m/s"),
            carrier_path_ahead=opt(self.carrier_path_ahead, "m"))


#: Speed (m/s) below which a carrier counts as stopped.
STOPPED_MPS = 0.5


def carrier_stopped_fraction(rec: RecordedTracks, step_s: float) -> float:
    """The fraction of its recorded frames on which ``rec``'s carrier moves slower than
    :data:`STOPPED_MPS` (speed from its positions ``step_s`` s apart; 0 without a carrier)."""
    if rec.carrier < 0:
        return 0.0
    own = rec.row_agent == rec.carrier
    x, y = rec.x[own], rec.y[own]
    if len(x) < 2:
        return 0.0
    speed = np.hypot(np.gradient(x, step_s), np.gradient(y, step_s))
    return float(np.mean(speed < STOPPED_MPS))
