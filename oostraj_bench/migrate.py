"""Migrating datasets and result records: from identity v1 to identity v2, and records to the file
names that carry their model.

Identity v1 (:func:`~oostraj_bench.data.identity.legacy_identity`) hashed the Parquet bytes only, so
two datasets with the same tables and different metadata (another name, swapped splits, another
window protocol) shared it. Identity v2 (:func:`~oostraj_bench.data.identity.dataset_identity`) covers
the task-defining metadata too. The data of a published task does not change, only the
definition of its identity, so its records are not refitted: :func:`migrate_dataset` recomputes
both identities from the same dataset and rewrites ``dataset.json``; :func:`migrate_records`
rewrites only the records of that task whose hash is the old identity, leaving every other
record as it was.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path

from oostraj_bench.infra.atomic import write_text_atomic
from oostraj_bench.infra.errors import DataError
from oostraj_bench.data.identity import dataset_identity, legacy_identity
from oostraj_bench.evaluation.results import dumps_record, read_record
from oostraj_bench.data.storage import TABLE_FILES, dumps_meta, file_hash, read_meta, with_identity


@dataclass(frozen=True)
class Migration:
    """A dataset's old (v1) and new (v2) identity, and whether its ``dataset.json`` was rewritten."""

    task: str
    old: str
    new: str
    rewrote_dataset: bool


def migrate_dataset(path: str | Path, dry_run: bool = False) -> Migration:
    """Give the dataset at ``path`` its v2 identity; refuse data that matches neither identity.

    A dataset that already has its v2 identity is left as it is (``rewrote_dataset`` False).
    """
    root = Path(path)
    meta = read_meta(root)
    files = [root / f"{k}.parquet" for k in TABLE_FILES if (root / f"{k}.parquet").is_file()]
    data = file_hash(files)
    old, new = legacy_identity(data), dataset_identity(data, meta)
    if meta.content_hash == new and meta.data_hash == data:
        return Migration(meta.name, old, new, False)
    if meta.content_hash != old:
        raise DataError(f"{root / 'dataset.json'}: content_hash matches neither the v1 identity of its Parquet files nor "
                        f"the v2 identity of its data and metadata (corrupted or edited): not migrated")
    if not dry_run:
        write_text_atomic(root / "dataset.json", dumps_meta(with_identity(dataclasses.replace(meta, data_hash=""), data)))
    return Migration(meta.name, old, new, True)


def migrate_records(results: str | Path, mig: Migration, dry_run: bool = False) -> list[tuple[Path, Path]]:
    """Rewrite the records in ``results`` of task ``mig.task`` whose ``task_hash`` is ``mig.old``
    with ``mig.new`` (under their new file name, which carries the hash); return (old path, new
    path) of each. Unreadable records and records of other tasks or hashes are left untouched."""
    d = Path(results)
    if not d.is_dir():
        raise DataError(f"{d}: results directory not found")
    moved = []
    for p in sorted(d.glob("*.json")):
        try:
            rec = read_record(p)
        except DataError:
            continue
        if rec.task != mig.task or rec.task_hash != mig.old:
            continue
        rec = dataclasses.replace(rec, task_hash=mig.new)
        target = d / rec.filename()
        if not dry_run:
            write_text_atomic(target, dumps_record(rec))
            if target != p:
                os.unlink(p)
        moved.append((p, target))
    return moved


def rename_records(results: str | Path, dry_run: bool = False) -> list[tuple[Path, Path]]:
    """Give every valid record in ``results`` its current file name (:meth:`ResultRecord.filename`:
    since record identity covers the model, the digest in the name is of the model and its config,
    not the config alone); the bytes are kept. Return (old path, new path) of each record moved.
    Unreadable files are left untouched; a record whose new name is taken by a file with other
    bytes is one :class:`DataError` naming both, raised before anything is moved."""
    d = Path(results)
    if not d.is_dir():
        raise DataError(f"{d}: results directory not found")
    moves = []
    for p in sorted(d.glob("*.json")):
        try:
            target = d / read_record(p).filename()
        except DataError:
            continue
        if target == p:
            continue
        if target.exists() and target.read_bytes() != p.read_bytes():
            raise DataError(f"{p}: its current name {target.name} is taken by another record: nothing moved")
        moves.append((p, target))
    if not dry_run:
        for old, new in moves:
            os.replace(old, new)
    return moves
