"""Result records: one JSON file per (task, model, config, seed), written atomically.

The leaderboard is rendered from these records alone.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from oostraj_bench.atomic import write_text_atomic
from oostraj_bench.errors import DataError

RECORD_VERSION = 1


@dataclass
class ResultRecord:
    """Everything needed to place one evaluation on a board and to reproduce it."""

    task: str
    task_hash: str
    model: str
    name: str
    config: dict[str, Any]
    seed: int
    score: dict[str, Any]
    timing: dict[str, float]
    peak_rss_mb: float
    n_windows: dict[str, int]
    package_version: str
    git_commit: str
    date: str
    reference: bool = False
    record_version: int = RECORD_VERSION
    extra: dict[str, Any] = field(default_factory=dict)

    def filename(self) -> str:
        """``{task}__{name}__{config digest}__seed{seed}.json`` (safe characters only)."""
        return record_filename(self.task, self.name, self.config, self.seed)


def record_filename(task: str, name: str, config: dict[str, Any], seed: int) -> str:
    """The file name of the record of (task, name, config, seed)."""
    digest = hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()[:8]
    slug = re.sub(r"[^A-Za-z0-9_.-]+", "-", f"{task}__{name}__{digest}__seed{seed}")
    return slug + ".json"


_NUMBER_LIST = re.compile(r"\[[-0-9.eEinfaNIy,\s]*\]")


def dumps_record(rec: ResultRecord) -> str:
    """The record as indented JSON, with lists of numbers kept on one line."""
    text = json.dumps(dataclasses.asdict(rec), indent=1, sort_keys=True, allow_nan=True)
    return _NUMBER_LIST.sub(lambda m: re.sub(r"\s+", " ", m.group(0)).replace("[ ", "[").replace(" ]", "]"), text) + "\n"


def write_record(directory: str | Path, rec: ResultRecord) -> Path:
    """Write ``rec`` into ``directory`` atomically; return the file's path."""
    path = Path(directory) / rec.filename()
    write_text_atomic(path, dumps_record(rec))
    return path


def read_record(path: str | Path) -> ResultRecord:
    """Read one record; a malformed file is a :class:`DataError` naming it."""
    p = Path(path)
    try:
        raw = json.loads(p.read_text(encoding="utf-8"))
        if not isinstance(raw, dict):
            raise ValueError("expected a JSON object")
        names = {f.name for f in dataclasses.fields(ResultRecord)}
        unknown = sorted(set(raw) - names)
        if unknown:
            raise ValueError(f"unknown field {unknown[0]!r}")
        rec = ResultRecord(**raw)
        if rec.record_version != RECORD_VERSION:
            raise ValueError(f"record_version {rec.record_version!r}, expected {RECORD_VERSION}")
        if not isinstance(rec.score, dict) or "metrics" not in rec.score:
            raise ValueError("score.metrics missing")
        return rec
    except (OSError, ValueError, TypeError, UnicodeDecodeError) as exc:
        raise DataError(f"{p}: not a valid result record ({exc})") from None


def read_records(directory: str | Path) -> tuple[list[ResultRecord], list[str]]:
    """All valid records of ``directory`` (sorted by file name) and one line per bad file."""
    d = Path(directory)
    if not d.is_dir():
        raise DataError(f"{d}: results directory not found")
    good, bad = [], []
    for p in sorted(d.glob("*.json")):
        try:
            good.append(read_record(p))
        except DataError as exc:
            bad.append(str(exc))
    return good, bad
