"""The scene sources: one contract for every simulator a synthetic task can record its scenes in.

A :class:`SceneSource` says everything the pipeline needs to know of a simulator: the name a task
gives it (``[task] source``), its config table and dataclass, how to record one scene
(``record(config, seed, scene_id) -> RecordedTracks``), its frame period, which camera modes it
can carry and whether buildings can stand in its world, and which keys of its table every
``dataset.json`` stores (:func:`generators.stored_config.normalized_config`).

Adding a simulator: a module with its config dataclass (validated in ``__post_init__`` with
:func:`oostraj_bench.infra.config.require`, a ``step_s`` attribute in seconds) and its ``record_scene``
function, and one line in :data:`SOURCES`.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Callable, Mapping

from oostraj_bench.infra.config import from_dict, require

from oostraj_bench.generators import highway, sumo_config, sumo_grid
from oostraj_bench.generators.recorded import RecordedTracks

#: Every camera mode of :class:`generators.camera_rig.CameraConfig`.
ALL_CAMERA_MODES = ("static", "ego")


@dataclass(frozen=True)
class SceneSource:
    """One simulator as the pipeline sees it.

    Attributes:
        name: the task's ``[task] source`` (also ``dataset.json``'s ``source``), e.g. ``"sumo"``.
        table: its config table (``[sumo]``), and the key ``dataset.json`` stores it under.
        config: its config dataclass, built by :func:`oostraj_bench.infra.config.from_dict` (unknown
            keys and wrong types name ``<table>.<key>``).
        record: ``record(config, seed, scene_id) -> RecordedTracks``: one scene simulated from
            ``seed``; ``scene_id`` (``"sNNNN"``) names its temporaries, if it makes any. A
            source whose camera rides on one of its agents names it in ``RecordedTracks.carrier``.
        camera_modes: the ``camera.mode`` values it can carry.
        buildings: whether ``[buildings]`` may be enabled on its scenes.
        stored_keys: the keys of its table that ``dataset.json`` always stores (those of
            identity v2); any other key only where a config sets it away from its default, so
            that a dataset made before keeps its stored config when the source gains an option.
            None: every key, always.
    """

    name: str
    table: str
    config: type
    record: Callable[[Any, int, str], RecordedTracks]
    camera_modes: tuple[str, ...] = ALL_CAMERA_MODES
    buildings: bool = True
    stored_keys: tuple[str, ...] | None = None

    def parse(self, table: Any) -> Any:
        """The source's config from its table (a dict, ``{}`` for all defaults)."""
        return from_dict(self.config, table, self.table)

    def step_s(self, config: Any) -> float:
        """Seconds between frames of ``config``'s scenes (the simulator's step)."""
        return config.step_s

    def check_camera(self, mode: str) -> None:
        """Refuse a ``camera.mode`` the source cannot carry (one line naming the key)."""
        modes = " or ".join(repr(m) for m in self.camera_modes)
        require(mode in self.camera_modes, "camera.mode", f"{modes} for task.source = {self.name!r}", mode)

    def check_buildings(self, enabled: bool) -> None:
        """Refuse buildings on a source whose world has none (one line naming the key)."""
        require(self.buildings or not enabled, "buildings.enabled", f"false for task.source = {self.name!r}", enabled)


def _registry(*sources: SceneSource) -> Mapping[str, SceneSource]:
    """The read-only mapping ``name -> source``; names and tables must be unique."""
    names = [s.name for s in sources]
    tables = [s.table for s in sources]
    if len(set(names)) != len(names) or len(set(tables)) != len(tables):
        raise ValueError(f"scene sources: names {names} and tables {tables} must be unique")
    return MappingProxyType({s.name: s for s in sources})


#: The registered scene sources, by ``[task] source``, in the order their tables are checked.
SOURCES: Mapping[str, SceneSource] = _registry(
    SceneSource("sumo", "sumo", sumo_config.SumoGridConfig, sumo_grid.record_scene,
                stored_keys=("grid_number", "grid_length", "lanes", "duration_s", "warmup_s", "step_s",
                             "pedestrian_period_s", "vehicle_period_s")),
    SceneSource("highway-env", "highway", highway.HighwayConfig, highway.record_scene,
                camera_modes=("ego",), buildings=False,
                stored_keys=("lanes_count", "vehicles_count", "vehicles_density", "duration_s", "warmup_s",
                             "step_s", "vehicle_height_m")),
)


def source_names() -> tuple[str, ...]:
    """The registered ``[task] source`` names, in registry order."""
    return tuple(SOURCES)


def source_tables() -> tuple[str, ...]:
    """The registered sources' config tables, in registry order."""
    return tuple(s.table for s in SOURCES.values())


def scene_source(name: str) -> SceneSource:
    """The source registered as ``name`` (one line naming ``task.source`` otherwise)."""
    require(name in SOURCES, "task.source", f"one of {source_names()}", name)
    return SOURCES[name]
