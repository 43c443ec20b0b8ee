"""A task's road networks (maps): drawn up front from the task seed, each built once in the parent
process, each belonging to one split, so that no val or test scene runs on a network that a
training scene uses (``[sumo] maps``, :class:`generators.sumo_config.SumoGridConfig`).

A map is a netgenerate network: a grid of ``nx x ny`` junctions ``lx`` by ``ly`` metres apart
(drawn per axis from ``map_grid_number`` and ``map_grid_length``), or, with probability
``map_irregular``, an irregular network (``netgenerate --rand``) of about ``nx x nx`` junctions
``lx`` apart on average. Its scenes share its network (the same netgenerate call and seed) and
draw their own traffic, camera and world frame. The maps' junctions and streets are read back
here, for the camera poles (:func:`generators.scene_draws.draw_scenes`).
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from oostraj_bench.infra.errors import ConfigError

#: Spawn-key tag of the maps' random stream (``[task_seed, MAP_TAG]``).
MAP_TAG = 0x3A95
SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class MapDraw:
    """One road network of a task.

    Attributes:
        index: its position among the task's maps (train maps first, then val, then test).
        split: the split whose scenes run on it.
        irregular: an irregular network (``netgenerate --rand``) rather than a grid.
        nx, ny: junctions along x and y (an irregular network: about ``nx * ny`` junctions).
        lx, ly: metres between junctions along x and y (irregular: the mean street length).
        net_seed: netgenerate's seed.
        junctions: (J, 2) metres, its junctions with two neighbours or more (the network's frame).
        streets: (S, 2, 2) metres, the streets between them.
    """

    index: int
    split: str
    irregular: bool
    nx: int
    ny: int
    lx: float
    ly: float
    net_seed: int
    junctions: np.ndarray
    streets: np.ndarray
    #: The map's departure periods (s), where ``[sumo] map_scale_demand`` scales them to its
    #: streets' length; None: the config's.
    periods: tuple[float, float] | None = None

    @property
    def map_id(self) -> str:
        """``"mNNN"``, the map's name in ``dataset.json``."""
        return f"m{self.index:03d}"

    def overrides(self) -> dict[str, Any]:
        """The ``[sumo]`` keys a scene on this map runs with (its network, and no maps of its own)."""
        out = {"grid_number": self.nx, "grid_y_number": self.ny, "grid_length": self.lx, "grid_y_length": self.ly,
               "irregular": self.irregular, "net_seed": self.net_seed, "maps": 0, "map_grid_number": (),
               "map_grid_length": (), "map_irregular": 0.0, "map_split": (), "map_scale_demand": False}
        if self.periods is not None:
            out["pedestrian_period_s"], out["vehicle_period_s"] = self.periods
        return out

    def summary(self, scenes: list[str]) -> dict[str, Any]:
        """What ``dataset.json`` (``extra.maps``) keeps of the map: its split, kind, size and scenes."""
        out = {"split": self.split, "kind": "irregular" if self.irregular else "grid",
               "junctions": int(len(self.junctions)), "grid": [self.nx, self.ny],
               "spacing_m": [round(self.lx, 3), round(self.ly, 3)], "streets": int(len(self.streets)), "scenes": scenes}
        if self.periods is not None:
            out["street_m"] = round(street_length(self.streets), 1)
            out["periods_s"] = [round(v, 4) for v in self.periods]
        return out


def street_length(streets: np.ndarray) -> float:
    """The total length (m) of streets (S, 2, 2)."""
    return float(np.hypot(*(streets[:, 1] - streets[:, 0]).T).sum()) if len(streets) else 0.0


def nominal_street_length(sumo) -> float:
    """The streets' length (m) of a config's own square grid: ``2 n (n - 1)`` streets of ``grid_length``."""
    n = int(sumo.grid_number)
    return 2.0 * n * (n - 1) * float(sumo.grid_length)


def map_counts(n_maps: int, fractions: tuple[float, ...]) -> dict[str, int]:
    """The number of maps of each split: the fractions of ``n_maps`` (largest remainders), each
    split one at least; one line naming ``sumo.map_split`` where a split would get none."""
    f = np.asarray(fractions, dtype=np.float64) / np.sum(fractions)
    raw = f * n_maps
    counts = np.floor(raw).astype(int)
    for i in np.argsort(-(raw - counts), kind="stable")[: n_maps - int(counts.sum())]:
        counts[i] += 1
    for split, c in zip(SPLITS, counts):
        if c < 1:
            raise ConfigError(f"sumo.map_split: {list(fractions)} of {n_maps} maps leaves the {split} split without a "
                              "map (and so without scenes); raise sumo.maps or that fraction")
    return dict(zip(SPLITS, (int(c) for c in counts)))


def _draw_one(sumo, index: int, split: str, rng: np.random.Generator) -> MapDraw:
    """Map ``index``: its kind, size and spacing from ``rng``, its network built to read it back."""
    import dataclasses

    from oostraj_bench.generators.sumo_scenario import build_network, network_streets

    irregular = bool(rng.random() < sumo.map_irregular)
    lo, hi = sumo.map_grid_number
    nx, ny = (int(v) for v in rng.integers(lo, hi + 1, size=2))
    lx, ly = (float(v) for v in rng.uniform(*sumo.map_grid_length, size=2))
    lx, ly = round(lx, 1), round(ly, 1)
    if irregular:
        ny, ly = nx, lx
    seed = int(rng.integers(0, 2**31 - 1))
    draw = MapDraw(index, split, irregular, nx, ny, lx, ly, seed, np.zeros((0, 2)), np.zeros((0, 2, 2)))
    cfg = dataclasses.replace(sumo, **draw.overrides())
    with tempfile.TemporaryDirectory(prefix="oostraj-map-") as tmp:
        junctions, streets = network_streets(build_network(cfg, seed, Path(tmp)))
    if len(streets) == 0:
        raise ConfigError(f"sumo.map_grid_number: map {draw.map_id} ({'irregular' if irregular else 'grid'}, "
                          f"{nx} x {ny}) has no street between two junctions")
    periods = None
    if sumo.map_scale_demand:
        ratio = street_length(streets) / nominal_street_length(sumo)
        periods = (round(sumo.pedestrian_period_s / ratio, 4), round(sumo.vehicle_period_s / ratio, 4))
    return dataclasses.replace(draw, junctions=junctions, streets=streets, periods=periods)


def draw_maps(sumo, task_seed: int, scene_splits: dict[str, list[int]],
              test_seed: int | None = None) -> tuple[tuple[MapDraw, ...], dict[int, int]]:
    """The maps of a task whose ``[sumo]`` config ``sumo`` sets ``maps`` > 0, and each scene's
    map: scene indices per split in ``scene_splits``; the ``j``-th scene of a split (in index
    order) runs on its split's map ``j mod (maps of the split)``. ``test_seed``: a held-out seed
    draws the test maps (train and val as without it). Returns ``(maps, scene index -> map index)``."""
    from oostraj_bench.generators.scene_draws import HELD_OUT_TAG

    counts = map_counts(sumo.maps, tuple(sumo.map_split))
    for split in SPLITS:
        if counts[split] > 0 and not scene_splits.get(split):
            raise ConfigError(f"sumo.map_split: the {split} split has maps but no scenes")
    maps: list[MapDraw] = []
    scene_map: dict[int, int] = {}
    for split in SPLITS:
        held = test_seed is not None and split == "test"
        rng = np.random.default_rng(np.random.SeedSequence(
            [test_seed, HELD_OUT_TAG, MAP_TAG] if held else [task_seed, MAP_TAG, SPLITS.index(split)]))
        first = len(maps)
        for _ in range(counts[split]):
            maps.append(_draw_one(sumo, len(maps), split, rng))
        for j, i in enumerate(sorted(scene_splits.get(split, []))):
            scene_map[i] = first + j % counts[split]
    return tuple(maps), scene_map
