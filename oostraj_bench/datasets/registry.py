"""The importers of real datasets: name -> :class:`Importer`, the one place the CLI and the task
catalogue look them up, and the import template every one of them runs through
(:func:`run_import`).

A new dataset is one module with its reader, ``read_<name>(root: Path, cfg: ImportConfig, *,
progress: bool, **options) -> ImportRead`` (its files to
:class:`~oostraj_bench.datasets.scene.SceneData`), plus one line in :data:`IMPORTERS`. The
template owns the rest: the import config's parse, its synthetic noise and split protocol, the
tables (source = the importer's name), the window check and the atomic write.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from oostraj_bench.data.storage import write_dataset
from oostraj_bench.data.tasks import resolve
from oostraj_bench.datasets.assemble import build_dataset, check_imported_windows, finish_scenes
from oostraj_bench.datasets.import_config import parse_import_config
from oostraj_bench.datasets.scene import ImportRead
from oostraj_bench.infra.errors import ConfigError, DataError


@dataclass(frozen=True)
class Importer:
    """One importer.

    Attributes:
        name: as the CLI spells it (``oostraj import NAME ROOT``); the ``source`` of its datasets.
        reader: ``module:function`` of its reader (imported when used), ``read(root, cfg, *,
            progress, **options) -> ImportRead``.
        root: what ROOT is, for ``--help``.
        kinds: the import config kinds (``[source] kind``) it reads; the first is the default.
        options: the CLI options it takes beyond the common ones (``--camera-pose`` -> ``camera_pose``).
        default_tasks: (kind, protocol) -> the registered task whose config is the default.
    """

    name: str
    reader: str
    root: str
    kinds: tuple[str, ...]
    options: tuple[str, ...] = ()
    default_tasks: dict[tuple[str, str], str] = field(default_factory=dict)

    def load(self) -> Callable[..., ImportRead]:
        """The reader."""
        return resolve(self.reader)

    def config_kind(self, options: dict[str, Any]) -> str:
        """The import config kind to read (``--kind`` where the importer takes it, else its only one)."""
        kind = options.get("kind", self.kinds[0])
        if kind not in self.kinds:
            raise DataError(f"--kind {kind!r}: expected " + " or ".join(repr(k) for k in self.kinds))
        return kind

    def default_task(self, kind: str, protocol: str) -> str:
        """The registered task whose import config is used when none is given."""
        return self.default_tasks[(kind, protocol)]


_TASKS = {(k, p): f"{k}-{p}" for k in ("vifi", "jrdb") for p in ("paper", "clean")}

IMPORTERS: dict[str, Importer] = {
    "vifi": Importer("vifi", "oostraj_bench.datasets.vifi:read_vifi", "Vi-Fi sequence folders", ("vifi",),
                     ("camera_pose",), {k: v for k, v in _TASKS.items() if k[0] == "vifi"}),
    "jrdb": Importer("jrdb", "oostraj_bench.datasets.jrdb:read_jrdb", "the JRDB folder holding labels/", ("jrdb",),
                     (), {k: v for k, v in _TASKS.items() if k[0] == "jrdb"}),
    "oostraj-pkl": Importer("oostraj-pkl", "oostraj_bench.datasets.oostraj_pkl:read_oostraj_pkl",
                            "the paper's vifi_data.pkl or jrdb.pkl", ("vifi", "jrdb"), ("kind",), dict(_TASKS)),
}


def get_importer(name: str) -> Importer:
    """The importer ``name``; an unknown one is a one-line ConfigError listing the known ones."""
    if name not in IMPORTERS:
        raise ConfigError(f"import {name!r}: unknown importer (expected one of {', '.join(sorted(IMPORTERS))})")
    return IMPORTERS[name]


def run_import(name: str, root: str | Path, out: str | Path, config: dict[str, Any], *, overwrite: bool = False,
               progress: bool = True, **options: Any) -> str:
    """Import ``root`` with importer ``name`` under import ``config`` into a dataset at ``out``;
    return its content hash. ``options``: the importer's own (those it does not take must be None).
    """
    imp = get_importer(name)
    extra = {k: v for k, v in options.items() if v is not None}
    bad = sorted(set(extra) - set(imp.options))
    if bad:
        raise ConfigError(f"--{bad[0].replace('_', '-')}: the {name} importer does not take it")
    cfg = parse_import_config(config, imp.config_kind(extra))
    read = imp.load()(Path(root), cfg, progress=progress, **extra)
    scenes, splits = (read.scenes, read.splits) if read.splits is not None else finish_scenes(read.scenes, cfg)
    ds = build_dataset(scenes, name=cfg.task.name, source=imp.name, source_version=read.source_version, hz=read.hz,
                       splits=splits, config=config, noise=cfg.noise, image_size=read.image_size, extra=read.extra,
                       panorama=read.panorama)
    check_imported_windows(ds, cfg, scenes)
    return write_dataset(out, ds, overwrite=overwrite)
