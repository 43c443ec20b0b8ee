"""Checkpoints: a trained model kept in a directory, so ``evaluate --checkpoint`` reuses it.

A checkpoint directory holds ``checkpoint.json`` (written by the harness: the model's
``module:Class``, its config, the seed, the task and the task's content hash, the fit's timing)
and whatever the model's ``save(directory)`` writes (the learned baselines: ``weights.pt``, a
state dict, and ``model.json``). A model supports checkpoints by having ``save(directory)`` and
``load(directory)`` methods. The directory is written atomically.
"""

from __future__ import annotations

import datetime as _dt
import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from oostraj_bench.infra.names import canonical_model
from oostraj_bench.infra.errors import DataError, ModelError

CHECKPOINT_FORMAT = "oostraj-checkpoint/1"
META_FILE = "checkpoint.json"


@dataclass
class CheckpointMeta:
    """What ``checkpoint.json`` records."""

    model: str
    config: dict[str, Any]
    seed: int
    task: str
    task_hash: str
    timing: dict[str, float] = field(default_factory=dict)
    date: str = ""
    format: str = CHECKPOINT_FORMAT


def supports_checkpoints(model: Any, spec: str) -> None:
    """Raise :class:`ModelError` unless ``model`` has ``save`` and ``load`` methods."""
    for meth in ("save", "load"):
        if not callable(getattr(model, meth, None)):
            raise ModelError(f"{spec}: the model has no {meth}(directory) method, so it cannot be checkpointed")


def is_checkpoint_dir(path: Path) -> bool:
    """Whether directory ``path`` is a checkpoint this package wrote (its ``checkpoint.json`` names
    :data:`CHECKPOINT_FORMAT`): what ``train --overwrite`` may replace."""
    try:
        return json.loads((path / META_FILE).read_text(encoding="utf-8")).get("format") == CHECKPOINT_FORMAT
    except (OSError, ValueError, AttributeError):
        return False


def write_meta(directory: Path, meta: CheckpointMeta) -> None:
    """Write ``checkpoint.json`` into ``directory`` (part of an atomic directory write)."""
    meta.date = meta.date or _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    (directory / META_FILE).write_text(json.dumps(asdict(meta), indent=1, sort_keys=True) + "\n", encoding="utf-8")


def read_meta(directory: str | Path) -> CheckpointMeta:
    """Read and check ``checkpoint.json``; every problem is one line naming the file."""
    p = Path(directory) / META_FILE
    if not Path(directory).is_dir():
        raise DataError(f"{directory}: checkpoint directory not found")
    try:
        raw = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DataError(f"{p}: not found (not a checkpoint written by 'oostraj train')") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataError(f"{p}: unreadable ({exc})") from None
    if not isinstance(raw, dict):
        raise DataError(f"{p}: expected a JSON object")
    if raw.get("format") != CHECKPOINT_FORMAT:
        raise DataError(f"{p}: format {raw.get('format')!r}, expected {CHECKPOINT_FORMAT!r}")
    names = {f.name for f in fields(CheckpointMeta)}
    unknown = sorted(set(raw) - names)
    missing = sorted({"model", "config", "seed", "task", "task_hash"} - set(raw))
    if unknown or missing:
        raise DataError(f"{p}: {'unknown field ' + repr(unknown[0]) if unknown else 'missing field ' + repr(missing[0])}")
    return CheckpointMeta(**raw)


def check_for_task(meta: CheckpointMeta, directory: str | Path, task: str, task_hash: str,
                   model: str | None = None, public_hash: str | None = None) -> None:
    """Refuse a checkpoint trained on another task, other data, or for another model. With
    ``public_hash`` (the data is the task's held-out twin: the same training scenes, test scenes
    redrawn from a maintainer's secret seed), a checkpoint trained on that public data is accepted."""
    if meta.task != task:
        raise DataError(f"{directory}: checkpoint trained on task {meta.task!r}, not {task!r}")
    if meta.task_hash != task_hash and (public_hash is None or meta.task_hash != public_hash):
        raise DataError(f"{directory}: checkpoint trained on data {meta.task_hash[:12]}, but task {task!r} "
                        f"has data {task_hash[:12]} (regenerated or another config)")
    if model is not None and canonical_model(model) != canonical_model(meta.model):
        raise ModelError(f"{directory}: checkpoint of model {meta.model!r}, not {model!r}")
