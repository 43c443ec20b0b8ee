"""A dataset's identity: one hash over every byte that defines its task.

The identity (``content_hash`` in ``dataset.json``, ``task_hash`` in records, checkpoints and
predictions files) is the sha256 of

* the **data digest**: sha256 over the Parquet files' bytes (``agents``, ``tracks``,
  ``cameras`` where present, each prefixed by its length), kept as ``data_hash``;
* the **canonical JSON** (sorted keys, no spaces, UTF-8) of the fields that define the task
  (:data:`IDENTITY_FIELDS`): its name, source, frame rate, splits, the full generator or import
  config (which holds the window protocol, ``config.windows``), the noise config, the camera mode
  and the image size.

It leaves out what may change without changing the task: ``created_with`` (the package version),
``source_version``, ``schema_version`` and descriptive extras. So swapping two splits, renaming a
dataset or editing its window protocol gives another identity, while a version bump or a refactor
that writes the same data and metadata keeps it.

Identity v1 (the first tasks') was the data digest alone; :func:`legacy_identity` names it so that
published records can be migrated (:mod:`oostraj_bench.migrate`).
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

#: The ``dataset.json`` fields an identity covers (``image_size`` comes from ``extra``).
IDENTITY_FIELDS = ("name", "source", "hz", "splits", "config", "noise", "camera_mode", "image_size")

#: Prefix of the hashed identity payload; bump only with a migration.
IDENTITY_TAG = b"oostraj-bench identity v2\n"


def canonical_json(obj: Any) -> bytes:
    """``obj`` as canonical JSON bytes: sorted keys, compact separators, no NaN."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False).encode("utf-8")


def data_digest(blobs: list[bytes]) -> str:
    """sha256 (hex) over Parquet blobs in :data:`~oostraj_bench.data.storage.TABLE_FILES` order, each
    prefixed by its length (8 bytes, little endian)."""
    h = hashlib.sha256()
    for b in blobs:
        h.update(len(b).to_bytes(8, "little"))
        h.update(b)
    return h.hexdigest()


def identity_fields(meta: Any) -> dict[str, Any]:
    """The task-defining metadata of a :class:`~oostraj_bench.data.schema.DatasetMeta` as a plain dict."""
    return {
        "name": meta.name,
        "source": meta.source,
        "hz": float(meta.hz),
        "splits": {k: list(v) for k, v in sorted(meta.splits.items())},
        "config": meta.config,
        "noise": meta.noise,
        "camera_mode": meta.camera_mode,
        "image_size": (meta.extra or {}).get("image_size"),
    }


def dataset_identity(data_hash: str, meta: Any) -> str:
    """sha256 (hex) identity of a dataset with data digest ``data_hash`` and metadata ``meta``."""
    try:
        payload = canonical_json(identity_fields(meta))
    except (TypeError, ValueError) as exc:
        from oostraj_bench.infra.errors import DataError

        raise DataError(f"dataset.json: the task-defining metadata is not plain finite JSON ({exc})") from None
    h = hashlib.sha256(IDENTITY_TAG)
    h.update(data_hash.encode("ascii") + b"\n")
    h.update(payload)
    return h.hexdigest()


def legacy_identity(data_hash: str) -> str:
    """The identity v1 gave the same data: the data digest alone."""
    return data_hash
