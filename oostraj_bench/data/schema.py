"""The on-disk dataset schema shared by every source (synthetic and real).

A dataset directory holds ``dataset.json`` (:class:`DatasetMeta`), ``agents.parquet``,
``tracks.parquet`` and, where the camera is known, ``cameras.parquet``. This module defines the
columns and their Arrow types, and validates tables against them; :mod:`oostraj_bench.data.storage`
reads and writes them.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa

from oostraj_bench.infra.errors import ConfigError, DataError

if TYPE_CHECKING:
    from oostraj_bench.data.samples import WindowSpec
    from oostraj_bench.data.visibility_rule import VisibilityConfig
    from oostraj_bench.geometry.noise import GpsNoiseConfig

SCHEMA_VERSION = 1

#: The form of a dataset's ``source`` (``dataset.json``): the name of a scene source of the
#: generators (:data:`oostraj_bench.generators.sources.SOURCES`) or of a real-data importer
#: (:data:`oostraj_bench.datasets.registry.IMPORTERS`), the registries that hold them.
SOURCE_NAME = re.compile(r"[a-z][a-z0-9]*(?:-[a-z0-9]+)*")
CAMERA_MODES = ("static", "ego", "unknown")
SPLITS = ("train", "val", "test")
AGENT_TYPES = ("pedestrian", "vehicle", "cyclist")
#: How the learned models group the agent types (a type id per type): they learn two kinds of
#: motion and size, people and vehicles, and a cyclist is grouped with the pedestrians (no task
#: has cyclists yet). The one map of it (``oostraj_bench.baselines.tensors`` reads it).
LEARNED_TYPE_GROUPS = {"pedestrian": 0, "vehicle": 1, "cyclist": 0}

AGENTS_SCHEMA = pa.schema(
    [
        ("scene_id", pa.string()),
        ("agent_id", pa.string()),
        ("type", pa.string()),
        ("length", pa.float64()),
        ("width", pa.float64()),
        ("height", pa.float64()),
    ]
)

TRACKS_SCHEMA = pa.schema(
    [
        ("scene_id", pa.string()),
        ("agent_id", pa.string()),
        ("frame", pa.int32()),
        ("t", pa.float64()),
        ("world_x", pa.float64()),
        ("world_y", pa.float64()),
        ("heading", pa.float64()),
        ("sensor_x", pa.float64()),
        ("sensor_y", pa.float64()),
        ("sensor_nearest_x", pa.float64()),
        ("sensor_nearest_y", pa.float64()),
        ("box_x", pa.float64()),
        ("box_y", pa.float64()),
        ("box_w", pa.float64()),
        ("box_h", pa.float64()),
        ("visible", pa.bool_()),
        ("in_image", pa.bool_()),
        ("occlusion", pa.float32()),
    ]
)

#: Optional tracks columns (synthetic data with buildings): the part of ``occlusion`` due to them.
OPTIONAL_TRACKS = {"occlusion_building": pa.float32()}

CAMERA_ROTATION = tuple(f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))
CAMERAS_SCHEMA = pa.schema(
    [("scene_id", pa.string()), ("frame", pa.int32())]
    + [(c, pa.float64()) for c in ("fx", "fy", "cx", "cy")]
    + [("width", pa.int32()), ("height", pa.int32())]
    + [(c, pa.float64()) for c in CAMERA_ROTATION + ("t1", "t2", "t3")]
)

#: Optional cameras columns (a moving camera with ego inputs): the carrier's own signals on each
#: frame: its noisy GPS (m), its measured speed (m/s) and yaw rate (rad/s), and the plan it makes
#: on that frame (``T_plan`` x (forward m, left m, heading change rad), flattened row-major).
OPTIONAL_CAMERAS = {"ego_sensor_x": pa.float64(), "ego_sensor_y": pa.float64(), "ego_speed": pa.float64(),
                    "ego_yaw_rate": pa.float64(), "ego_plan": pa.list_(pa.float32())}
#: The optional columns of each table.
OPTIONAL_COLUMNS = {"tracks": OPTIONAL_TRACKS, "cameras": OPTIONAL_CAMERAS}

TABLE_SCHEMAS = {"agents": AGENTS_SCHEMA, "tracks": TRACKS_SCHEMA, "cameras": CAMERAS_SCHEMA}


@dataclass
class DatasetMeta:
    """The contents of ``dataset.json``.

    Attributes:
        name: the task's name (a slug).
        source: the scene source or importer that made it (``sumo``, ``highway-env``, ``vifi``, ...).
        source_version: that source's version (SUMO's, the label format's).
        hz: frames per second.
        splits: ``train``/``val``/``test`` -> scene ids.
        config: the full generator or import config, every default filled in (plain dict).
        noise: the sensor-noise config (plain dict).
        camera_mode: ``static``, ``ego`` or ``unknown``.
        created_with: what made it (package and stack versions, machine, CPU dispatch); not part
            of the identity.
        schema_version: :data:`SCHEMA_VERSION`.
        content_hash: the dataset's identity (:mod:`oostraj_bench.data.identity`): sha256 over
            ``data_hash`` and the task-defining metadata; filled in on write.
        extra: what a source adds (image size, buildings, camera separation, import notes).
        data_hash: sha256 over the Parquet files' bytes; filled in on write.
        file_digests: sha256 of each table file by name; not part of the identity.
    """

    name: str
    source: str
    source_version: str
    hz: float
    splits: dict[str, list[str]]
    config: dict[str, Any]
    noise: dict[str, Any]
    camera_mode: str
    created_with: str | dict[str, Any]
    schema_version: int = SCHEMA_VERSION
    content_hash: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    data_hash: str = ""
    #: sha256 (hex) of each table file by name (``tracks.parquet``); not part of the identity: it
    #: names the file a corruption is in (datasets written before the digests were kept have none).
    file_digests: dict[str, str] = field(default_factory=dict)

    def validate(self, where: str = "dataset.json") -> None:
        """Raise :class:`DataError` naming the field that violates the schema."""
        from oostraj_bench.infra.names import check_scene_id, check_task_name

        if self.schema_version != SCHEMA_VERSION:
            raise DataError(f"{where}: schema_version: expected {SCHEMA_VERSION}, got {self.schema_version!r}")
        if not (isinstance(self.source, str) and SOURCE_NAME.fullmatch(self.source)):
            raise DataError(f"{where}: source: expected a source name (lowercase letters, digits and '-'), "
                            f"got {self.source!r}")
        if self.camera_mode not in CAMERA_MODES:
            raise DataError(f"{where}: camera_mode: expected one of {CAMERA_MODES}, got {self.camera_mode!r}")
        if not (isinstance(self.hz, (int, float)) and self.hz > 0):
            raise DataError(f"{where}: hz: expected a rate > 0, got {self.hz!r}")
        check_task_name(self.name, f"{where}: name")
        if not isinstance(self.created_with, (str, dict)):
            raise DataError(f"{where}: created_with: expected a string or an object, got {type(self.created_with).__name__}")
        if not isinstance(self.splits, dict) or set(self.splits) != set(SPLITS):
            raise DataError(f"{where}: splits: expected keys {SPLITS}, got {sorted(self.splits)}")
        seen: dict[str, str] = {}
        for split, ids in self.splits.items():
            for sid in ids:
                check_scene_id(sid, f"{where}: splits.{split}")
                if sid in seen:
                    raise DataError(f"{where}: splits: scene {sid!r} is in both {seen[sid]!r} and {split!r}")
                seen[sid] = split

    # Typed views of the stored config, each parsed once (on first use; all of them by
    # :meth:`check_settings` at read time). They are not fields: dataset.json is unchanged.

    @cached_property
    def image_size(self) -> tuple[int, int]:
        """(width, height) pixels of the dataset's images (``extra.image_size``)."""
        size = self.extra.get("image_size")
        if not (isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) and not isinstance(v, bool)
                                                                   and v > 0 for v in size)):
            raise DataError(f"dataset.json: extra.image_size: expected [width, height] in pixels, got {size!r}")
        return int(size[0]), int(size[1])

    @cached_property
    def window_spec(self) -> "WindowSpec":
        """The task's :class:`~oostraj_bench.data.samples.WindowSpec` (``config.windows``)."""
        from oostraj_bench.data.samples import window_spec

        return self._parsed(lambda: window_spec(self.config, "dataset.json: config.windows"))

    @cached_property
    def task_seed(self) -> int:
        """The seed of the window cut's target and context choices (``config.task.seed``, default 0)."""
        seed = (self.config.get("task") or {}).get("seed", 0)
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise DataError(f"dataset.json: config.task.seed: expected an integer >= 0, got {seed!r}")
        return seed

    @cached_property
    def visibility(self) -> "VisibilityConfig":
        """The visibility rule the data was made with (``config.visibility``; its defaults where absent)."""
        from oostraj_bench.data.visibility_rule import VisibilityConfig
        from oostraj_bench.infra.config import from_dict

        return self._parsed(lambda: from_dict(VisibilityConfig, self.config.get("visibility") or {},
                                              "dataset.json: config.visibility"))

    @cached_property
    def gps_noise(self) -> "GpsNoiseConfig | None":
        """The simulated GPS noise of the sensor tracks (``noise.gps``), None where none was simulated."""
        from oostraj_bench.geometry.noise import GpsNoiseConfig
        from oostraj_bench.infra.config import from_dict

        gps = self.noise.get("gps")
        return None if not gps else self._parsed(lambda: from_dict(GpsNoiseConfig, gps, "dataset.json: noise.gps"))

    def _parsed(self, parse):
        try:
            return parse()
        except ConfigError as exc:
            raise DataError(str(exc)) from None

    def check_settings(self) -> None:
        """Parse every typed view, so that a bad stored setting fails at read time, naming its key."""
        for name in ("image_size", "window_spec", "task_seed", "visibility", "gps_noise"):
            getattr(self, name)


def validate_table(table: pa.Table, kind: str, where: str) -> None:
    """Check a table's columns and types against the schema of ``kind`` (agents/tracks/cameras).

    Extra columns are allowed only for tracks (the ``imu_`` prefix and :data:`OPTIONAL_TRACKS`)
    and cameras (:data:`OPTIONAL_CAMERAS`).
    """
    schema = TABLE_SCHEMAS[kind]
    for f in schema:
        if f.name not in table.column_names:
            raise DataError(f"{where}: missing column {f.name!r}")
        got = table.schema.field(f.name).type
        if got != f.type:
            raise DataError(f"{where}: column {f.name!r}: expected type {f.type}, got {got}")
    extra = [c for c in table.column_names if c not in schema.names]
    optional = OPTIONAL_COLUMNS.get(kind, {})
    bad = [c for c in extra if not ((kind == "tracks" and c.startswith("imu_")) or c in optional)]
    for c in extra:
        if c in optional and table.schema.field(c).type != optional[c]:
            raise DataError(f"{where}: column {c!r}: expected type {optional[c]}, got {table.schema.field(c).type}")
    if bad:
        raise DataError(f"{where}: unexpected column {bad[0]!r}")
    if kind == "agents":
        types = set(table.column("type").to_pylist())
        unknown = sorted(types - set(AGENT_TYPES))
        if unknown:
            raise DataError(f"{where}: column 'type': expected one of {AGENT_TYPES}, got {unknown[0]!r}")
    if kind == "tracks" and table.num_rows:
        occ = table.column("occlusion").to_numpy(zero_copy_only=False)
        finite = occ[np.isfinite(occ)]
        if finite.size and (finite.min() < 0 or finite.max() > 1):
            raise DataError(f"{where}: column 'occlusion': expected values in [0, 1]")


def table_from_columns(kind: str, columns: dict[str, np.ndarray]) -> pa.Table:
    """Build a table of ``kind`` from numpy columns, cast to the schema's types, in schema order.

    Optional columns (:data:`OPTIONAL_COLUMNS`, then for tracks any ``imu_*`` as float32, sorted)
    present in ``columns`` follow the schema's. A list column (``ego_plan``) is given as a 2D
    array, one row per table row.
    """
    schema = TABLE_SCHEMAS[kind]
    schema = pa.schema(list(schema) + [(c, t) for c, t in OPTIONAL_COLUMNS.get(kind, {}).items() if c in columns]
                       + [(c, pa.float32()) for c in sorted(columns) if kind == "tracks" and c.startswith("imu_")])
    missing = [n for n in schema.names if n not in columns]
    if missing:
        raise DataError(f"{kind}: missing column {missing[0]!r}")
    def column(f: pa.Field) -> pa.Array:
        if pa.types.is_list(f.type):
            rows = np.asarray(columns[f.name], dtype=np.float32)
            rows = rows.reshape(len(rows), -1)
            offsets = pa.array(np.arange(len(rows) + 1, dtype=np.int32) * rows.shape[1], type=pa.int32())
            return pa.ListArray.from_arrays(offsets, pa.array(rows.ravel(), type=f.type.value_type), type=f.type)
        return pa.array(np.asarray(columns[f.name], dtype=object if f.type == pa.string() else None), type=f.type)

    arrays = [column(f) for f in schema]
    return pa.Table.from_arrays(arrays, schema=schema)


def cameras_columns(scene_id: str, frames: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray,
                    width: int, height: int) -> dict[str, np.ndarray]:
    """Schema columns of ``cameras.parquet``: one row per frame (F,) with intrinsics ``K`` (3, 3)
    px, R (F, 3, 3), t (F, 3) metres and the image size (px)."""
    n = len(frames)
    out = {"scene_id": np.full(n, scene_id, dtype=object), "frame": np.asarray(frames),
           "fx": np.full(n, K[0, 0]), "fy": np.full(n, K[1, 1]), "cx": np.full(n, K[0, 2]), "cy": np.full(n, K[1, 2]),
           "width": np.full(n, width), "height": np.full(n, height)}
    for k, name in enumerate(CAMERA_ROTATION):
        out[name] = R.reshape(n, 9)[:, k]
    for k in range(3):
        out[f"t{k + 1}"] = t[:, k]
    return out
