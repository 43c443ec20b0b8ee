"""Reading and writing datasets on disk: Parquet tables + ``dataset.json``, atomically.

``content_hash`` is the dataset's identity (:mod:`oostraj_bench.data.identity`): a hash over the bytes
of ``agents.parquet``, ``tracks.parquet`` and ``cameras.parquet`` (where present; their digest is
kept as ``data_hash``) and over the metadata that defines the task (name, splits, config, noise,
rate, camera mode, image size). Reading checks both, so neither the tables nor ``dataset.json`` can
be edited under the same hash. Parquet is written with fixed options and no timestamps, so the same
tables give the same bytes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from oostraj_bench.infra.atomic import atomic_directory
from oostraj_bench.infra.errors import DataError
from oostraj_bench.data.identity import data_digest, dataset_identity, legacy_identity
from oostraj_bench.data.schema import DatasetMeta, validate_table

TABLE_FILES = ("agents", "tracks", "cameras")

#: Rows per Parquet row group (about two mini scenes of tracks): it bounds the memory of a streamed
#: write, and a streamed file and a one-shot file share it, so their bytes match.
ROW_GROUP_ROWS = 1 << 17
PARQUET_OPTIONS = {"compression": "zstd", "compression_level": 3, "use_dictionary": True, "write_statistics": True}


@dataclass
class Dataset:
    """A dataset in memory: its metadata and its Arrow tables (``cameras`` None where unknown)."""

    meta: DatasetMeta
    agents: pa.Table
    tracks: pa.Table
    cameras: pa.Table | None
    path: Path | None = None


def parquet_bytes(table: pa.Table) -> bytes:
    """Serialise ``table`` to Parquet bytes with fixed, deterministic options."""
    buf = io.BytesIO()
    pq.write_table(table, buf, row_group_size=ROW_GROUP_ROWS, **PARQUET_OPTIONS)
    return buf.getvalue()


def write_parquet_stream(path: Path, tables: Iterator[pa.Table], kind: str) -> None:
    """Write tables of ``kind`` one after another into one Parquet file at ``path``.

    Rows are buffered into row groups of :data:`ROW_GROUP_ROWS`, so memory stays bounded by one
    row group plus one input table, and the bytes equal those of :func:`parquet_bytes` on the
    concatenation.
    """
    writer = None
    pending: list[pa.Table] = []
    rows = 0

    def flush(final: bool) -> None:
        nonlocal pending, rows
        if not pending:
            return
        buf = pa.concat_tables(pending)
        n_full = buf.num_rows if final else (buf.num_rows // ROW_GROUP_ROWS) * ROW_GROUP_ROWS
        if n_full:
            writer.write_table(buf.slice(0, n_full), row_group_size=ROW_GROUP_ROWS)
        rest = buf.slice(n_full)
        pending, rows = ([rest] if rest.num_rows else []), rest.num_rows
        pa.default_memory_pool().release_unused()  # hand freed buffers back: memory stays flat

    try:
        for i, table in enumerate(tables):
            validate_table(table, kind, f"{kind}.parquet (part {i})")
            if writer is None:
                writer = pq.ParquetWriter(path, table.schema, **PARQUET_OPTIONS)
            elif table.schema != writer.schema:
                raise DataError(f"{kind}.parquet (part {i}): columns differ from the first part's")
            pending.append(table)
            rows += table.num_rows
            if rows >= ROW_GROUP_ROWS:
                flush(final=False)
        if writer is None:
            raise DataError(f"{kind}.parquet: no rows to write")
        flush(final=True)
    finally:
        if writer is not None:
            writer.close()


def is_dataset_dir(path: Path) -> bool:
    """Whether directory ``path`` is a dataset this package wrote: ``dataset.json`` and nothing
    but the tables beside it (what ``--overwrite`` may replace)."""
    names = {p.name for p in path.iterdir()}
    return "dataset.json" in names and names <= {"dataset.json", *(f"{k}.parquet" for k in TABLE_FILES)}


def file_hash(paths: list[Path]) -> str:
    """:func:`~oostraj_bench.data.identity.data_digest` of files, read in chunks."""
    return file_hashes(paths)[0]


def file_hashes(paths: list[Path]) -> tuple[str, dict[str, str]]:
    """:func:`file_hash` of ``paths`` and each file's own sha256 by name, in one read."""
    h = hashlib.sha256()
    each: dict[str, str] = {}
    for p in paths:
        h.update(p.stat().st_size.to_bytes(8, "little"))
        one = hashlib.sha256()
        with open(p, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 22), b""):
                h.update(chunk)
                one.update(chunk)
        each[p.name] = one.hexdigest()
    return h.hexdigest(), each


def write_dataset_streaming(path: str | Path, meta: DatasetMeta, parts: Callable[[str], Iterator[pa.Table] | None],
                            overwrite: bool = False) -> str:
    """Write a dataset whose tables arrive in parts (e.g. one per scene), atomically.

    ``parts(kind)`` yields the tables of ``agents``, ``tracks`` and ``cameras`` in order (None:
    no such table). Returns the identity, equal to :func:`write_dataset`'s on the same rows.
    """
    meta.validate()
    with atomic_directory(path, overwrite=overwrite, recognise=is_dataset_dir, what="a dataset") as tmp:
        files = []
        for kind in TABLE_FILES:
            stream = parts(kind)
            if stream is None:
                continue
            f = tmp / f"{kind}.parquet"
            write_parquet_stream(f, stream, kind)
            files.append(f)
        data_hash, each = file_hashes(files)
        meta = with_identity(dataclasses.replace(meta, file_digests=each), data_hash)
        (tmp / "dataset.json").write_text(dumps_meta(meta))
    return meta.content_hash


def with_identity(meta: DatasetMeta, data_hash: str) -> DatasetMeta:
    """``meta`` with ``data_hash`` and its identity ``content_hash`` filled in."""
    return dataclasses.replace(meta, data_hash=data_hash, content_hash=dataset_identity(data_hash, meta))


def dumps_meta(meta: DatasetMeta) -> str:
    """``dataset.json``'s text for ``meta``."""
    return json.dumps(dataclasses.asdict(meta), indent=2, sort_keys=True) + "\n"


def write_dataset(path: str | Path, ds: Dataset, overwrite: bool = False) -> str:
    """Validate and write ``ds`` to directory ``path`` atomically; return the content hash.

    Nothing is left at ``path`` if validation or writing fails.
    """
    ds.meta.validate()
    tables = {"agents": ds.agents, "tracks": ds.tracks, "cameras": ds.cameras}
    blobs: dict[str, bytes] = {}
    for kind in TABLE_FILES:
        if tables[kind] is None:
            continue
        validate_table(tables[kind], kind, f"{kind}.parquet")
        blobs[kind] = parquet_bytes(tables[kind])
    each = {f"{k}.parquet": hashlib.sha256(b).hexdigest() for k, b in blobs.items()}
    meta = with_identity(dataclasses.replace(ds.meta, file_digests=each),
                         data_digest([blobs[k] for k in TABLE_FILES if k in blobs]))
    with atomic_directory(path, overwrite=overwrite, recognise=is_dataset_dir, what="a dataset") as tmp:
        for kind, blob in blobs.items():
            (tmp / f"{kind}.parquet").write_bytes(blob)
        (tmp / "dataset.json").write_text(dumps_meta(meta))
    ds.meta = meta
    return meta.content_hash


def read_meta(path: str | Path) -> DatasetMeta:
    """Read and validate ``dataset.json`` of the dataset directory ``path``."""
    p = Path(path) / "dataset.json"
    if not p.is_file():
        raise DataError(f"{p}: not found (is {Path(path)} a dataset directory?)")
    try:
        raw = json.loads(p.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataError(f"{p}: not valid JSON: {exc}") from None
    names = {f.name for f in dataclasses.fields(DatasetMeta)}
    if not isinstance(raw, dict):
        raise DataError(f"{p}: expected a JSON object")
    unknown = sorted(set(raw) - names)
    if unknown:
        raise DataError(f"{p}: unknown field {unknown[0]!r}")
    try:
        meta = DatasetMeta(**raw)
    except TypeError as exc:
        raise DataError(f"{p}: {exc}") from None
    meta.validate(str(p))
    try:
        meta.check_settings()
    except DataError as exc:
        raise DataError(f"{p}: {str(exc).removeprefix('dataset.json: ')}") from None
    return meta


def check_identity(meta: DatasetMeta, data_hash: str, where: str | Path) -> None:
    """Refuse, in one line naming ``where``, metadata or data that do not match ``content_hash``.

    ``data_hash`` is the digest of the Parquet files as read.
    """
    if meta.data_hash and meta.data_hash != data_hash:
        raise DataError(f"{where}: data_hash does not match the Parquet files (corrupted or edited)")
    if meta.content_hash == dataset_identity(data_hash, meta):
        return
    if not meta.data_hash and meta.content_hash == legacy_identity(data_hash):
        raise DataError(f"{where}: content_hash is an identity v1 (Parquet bytes only), written before identity v2: "
                        f"run 'oostraj migrate {Path(where).parent}' (and --results DIR for its records)")
    if not meta.data_hash:
        raise DataError(f"{where}: content_hash does not match the Parquet files (corrupted or edited)")
    raise DataError(f"{where}: content_hash does not match the task-defining metadata (name, splits, config, noise, "
                    f"hz, camera mode, image size): dataset.json was edited")


def read_dataset(path: str | Path, verify_hash: bool = True) -> Dataset:
    """Read a dataset directory; every problem is a :class:`DataError` naming the file.

    With ``verify_hash`` the Parquet bytes and the task-defining metadata are checked against
    ``data_hash`` and ``content_hash`` (:func:`check_identity`).
    """
    root = Path(path)
    meta = read_meta(root)
    tables: dict[str, pa.Table | None] = {}
    files: list[Path] = []
    for kind in TABLE_FILES:
        f = root / f"{kind}.parquet"
        if not f.is_file():
            if kind == "cameras" and meta.camera_mode == "unknown":
                tables[kind] = None
                continue
            why = f" (dataset.json's camera mode is {meta.camera_mode!r}: its cameras are in this file)" \
                if kind == "cameras" else ""
            raise DataError(f"{f}: not found{why}")
        files.append(f)
    if verify_hash:  # streamed, before parsing: nothing unverified is parsed
        data_hash, each = file_hashes(files)
        for name, digest in each.items():
            recorded = meta.file_digests.get(name)
            if recorded is not None and recorded != digest:
                raise DataError(f"{root / name}: its bytes differ from those dataset.json records (corrupted or "
                                "edited: regenerate or re-download the dataset)")
        check_identity(meta, data_hash, root / "dataset.json")
    for f in files:
        kind = f.name.split(".")[0]
        try:
            # by path: reading from an in-memory BufferReader could abort the process at exit
            # (pyarrow 23 thread pool, "terminate called without an active exception")
            tables[kind] = pq.read_table(f)
        except (pa.ArrowException, OSError) as exc:
            raise DataError(f"{f}: not a readable Parquet file ({exc})") from None
        validate_table(tables[kind], kind, str(f))
    if tables["cameras"] is not None:
        check_image_size(tables["cameras"], meta.image_size, root / "cameras.parquet")
    return Dataset(meta=meta, agents=tables["agents"], tracks=tables["tracks"], cameras=tables["cameras"], path=root)


def check_image_size(cameras: pa.Table, image_size: tuple[int, int], where: Path) -> None:
    """The image size is stored twice (each camera row's ``width``/``height`` and ``dataset.json``
    ``extra.image_size``): a :class:`DataError` naming ``where`` unless they agree."""
    import numpy as np

    wh = np.stack([cameras.column("width").to_numpy(), cameras.column("height").to_numpy()], axis=1)
    other = wh[(wh != np.asarray(image_size)).any(axis=1)]
    if len(other):
        raise DataError(f"{where}: a camera of {int(other[0, 0])}x{int(other[0, 1])} px, but dataset.json "
                        f"extra.image_size is {image_size[0]}x{image_size[1]}")
