"""Cheap identities of a synthetic task, as ``identities.json`` publishes them: the digest of its
first test scene's bytes and of its task-defining metadata (no whole task generated)."""

from __future__ import annotations

import hashlib
from typing import Any


from oostraj_bench.data.identity import canonical_json, identity_fields
from oostraj_bench.generators.pipeline import dataset_meta, draw_task
from oostraj_bench.generators.stored_config import normalized_config
from oostraj_bench.generators.task_config import parse_config
from oostraj_bench.generators.work_files import files_digest, scene_files





def first_test_scene_digest(config: dict[str, Any]) -> str:
    """:func:`files_digest` of the first test scene of the task ``config`` (parsed TOML), planned
    and run as :func:`generate` does (a held-out test seed in the environment is ignored)."""
    cfg, splits = draw_task(parse_config(config))
    return files_digest(scene_files(cfg, int(splits["test"][0][1:]))[1])


def metadata_digest(config: dict[str, Any]) -> str:
    """sha256 (hex) of the task-defining metadata ``generate`` writes for the task ``config``
    (parsed TOML): the canonical JSON of :func:`oostraj_bench.data.identity.identity_fields` (name,
    source, rate, splits, stored config, noise, camera mode, image size), the half of the identity
    that is not the tables' bytes. Cheap: no scene is run."""
    cfg = parse_config(config)
    planned, splits = draw_task(cfg)
    summaries = {sid: {"buildings": [], "version": ""} for sid in splits["train"][:1]}
    meta = dataset_meta(planned, normalized_config(cfg, config), splits, summaries)
    return hashlib.sha256(canonical_json(identity_fields(meta))).hexdigest()
