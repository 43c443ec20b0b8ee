"""The work directory of a generation (``.OUT.work`` beside ``out``): each finished scene's files
(its tables, then its summary, which marks it finished), so that a stopped run resumes; and the
digest of a scene's files, the bytes the identity manifest publishes."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path
from typing import Any

import pyarrow as pa

from oostraj_bench.infra.names import synthetic_scene_id
from oostraj_bench.infra.errors import ConfigError
from oostraj_bench.infra.atomic import atomic_directory, write_bytes_atomic, write_text_atomic
from oostraj_bench.data.storage import parquet_bytes
from oostraj_bench.generators.scene_tables import run_scene
from oostraj_bench.generators.task_config import GenerationConfig





def part_path(work: Path, scene_id: str, kind: str) -> Path:
    return work / f"{scene_id}.{kind}.parquet"


def scene_files(cfg: GenerationConfig, index: int) -> tuple[str, dict[str, bytes]]:
    """Run scene ``index``; return its id and its work files by name (the Parquet tables, then the
    summary ``{scene}.json``, last: it marks the scene finished). Nothing is written: a Ray task on
    another machine returns them, and the driver keeps them in its own work directory."""
    scene_id = synthetic_scene_id(index)
    return scene_id, work_files(scene_id, *run_scene(cfg, index))


def work_files(scene_id: str, tables: dict[str, pa.Table], buildings: list[list[float]],
               version: str) -> dict[str, bytes]:
    """The work files of a scene run by :func:`run_scene` (its tables, buildings and simulator
    version), by name, in the order :func:`keep_scene_files` writes them."""
    files = {part_path(Path(), scene_id, kind).name: parquet_bytes(table) for kind, table in tables.items()}
    files[f"{scene_id}.json"] = json.dumps({"buildings": buildings, "version": version}).encode()
    return files


def files_digest(files: dict[str, bytes]) -> str:
    """sha256 (hex) over a scene's work files (:func:`work_files`), in their order, each prefixed by
    its name, a NUL and its length (8 bytes, little endian): the scene's bytes in one string, as the
    published manifest (``identities.json``, ``first_test_scene``) holds them."""
    h = hashlib.sha256()
    for name, data in files.items():
        h.update(name.encode() + b"\0" + len(data).to_bytes(8, "little"))
        h.update(data)
    return h.hexdigest()


def keep_scene_files(work: Path, files: dict[str, bytes]) -> None:
    """Write a scene's work files (:func:`scene_files`) into ``work``, each atomically, in their order."""
    for name, data in files.items():
        write_bytes_atomic(work / name, data)


def run_scene_to_work(cfg: GenerationConfig, index: int, work: Path) -> str:
    """Run scene ``index`` and keep its tables in the work directory ``work``; returns its id.

    The scene's summary (``{scene}.json``: buildings, simulator version) is written last and
    atomically: it marks the scene as finished for a resumed run.
    """
    scene_id, files = scene_files(cfg, index)
    keep_scene_files(work, files)
    return scene_id


def scene_finished(work: Path, scene_id: str) -> bool:
    """Whether the work directory holds scene ``scene_id`` complete (its summary, written last, is there)."""
    return (work / f"{scene_id}.json").is_file()


def work_dir(out: Path) -> Path:
    """Where a generation into ``out`` keeps its finished scenes until the dataset is written."""
    return out.parent / f".{out.name}.work"


def open_work(out: Path, stamp: str, overwrite: bool) -> Path:
    """The work directory of ``out`` for the config ``stamp``: kept if it is of this config (the run
    resumes), else refused, or with ``overwrite`` removed; created (atomically) when missing."""
    work = work_dir(out)
    if work.exists():
        try:
            same = (work / "config.json").read_text() == stamp
        except (OSError, UnicodeDecodeError):
            same = False
        if same:
            return work
        if not overwrite:
            raise ConfigError(f"{work}: holds the scenes of another config "
                              "(pass --overwrite to discard them, or delete it)")
        shutil.rmtree(work)
    with atomic_directory(work) as tmp:
        write_text_atomic(tmp / "config.json", stamp)
    return work


def work_stamp(full: dict[str, Any], cfg: GenerationConfig) -> str:
    """What a work directory must hold to be resumed: the full config and, under a held-out test
    seed, a digest of the scene draws it makes (so that scenes of two seeds never mix; not the seed)."""
    if not any(p.held_out for p in cfg.scenes):
        return json.dumps(full, sort_keys=True)
    digest = hashlib.sha256(repr(cfg.scenes).encode()).hexdigest()
    return json.dumps({"config": full, "held_out_test": digest}, sort_keys=True)
