"""Result records: one JSON file per (task, data hash, name, model, config, seed), written atomically.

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

from oostraj_bench.evaluation.record_checks import record_problem
from oostraj_bench.evaluation.scores import Score
from oostraj_bench.infra.atomic import write_text_atomic
from oostraj_bench.infra.errors import DataError
from oostraj_bench.infra.names import canonical_model, check_task_name, slugify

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
    score: Score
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
        """``{task}__{name}__{model and config digest}__{data hash}__seed{seed}.json`` (safe characters only)."""
        return record_filename(self.task, self.name, self.model, self.config, self.seed, self.task_hash)

    def config_hash(self) -> str:
        """The first 8 hex digits of the sha256 of the model config's canonical JSON."""
        return config_digest(self.config)

    @property
    def bootstrap_seed(self) -> int:
        """The seed of the scene bootstrap behind the intervals: ``extra.bootstrap_seed``, or, in a
        record written before it was separate from the run seed, the run seed ``seed``."""
        return int(self.extra.get("bootstrap_seed", self.seed))

    def as_dict(self) -> dict[str, Any]:
        """The record as its JSON object (the score in its JSON form)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["score"] = self.score.as_dict()
        return json.loads(json.dumps(out, allow_nan=True))


def config_digest(config: dict[str, Any]) -> str:
    """8 hex digits identifying a model config (canonical JSON, sorted keys)."""
    return hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()[:8]


def model_digest(model: str, config: dict[str, Any]) -> str:
    """8 hex digits identifying a model and its config: the sha256 of the canonical JSON of
    ``{"config": config, "model": canonical_model(model)}``."""
    text = json.dumps({"config": config, "model": canonical_model(model)}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:8]


def record_filename(task: str, name: str, model: str, config: dict[str, Any], seed: int, task_hash: str) -> str:
    """The file name of the record of (task, name, model, config, seed) on the data ``task_hash``.

    The data hash is in the name, so that a record for other data never overwrites this one; the
    model with its config (:func:`model_digest`), so that a record of another model given a name
    already taken is written beside that one's, never over it.
    """
    check_task_name(task, "record: task")
    return (f"{task}__{slugify(name)}__{model_digest(model, config)}__{slugify(task_hash[:12])}"
            f"__seed{int(seed)}.json")


_NUMBER_LIST = re.compile(r"\[[-0-9.eEinfaNIy,\s]*\]")


def dumps_record(rec: ResultRecord) -> str:
    """The record as indented JSON, with lists of numbers kept on one line."""
    text = json.dumps(rec.as_dict(), indent=1, sort_keys=True, allow_nan=True)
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
        rec = ResultRecord(**{**raw, "score": Score.from_dict(raw.get("score"))})
        if rec.record_version != RECORD_VERSION:
            raise ValueError(f"record_version {rec.record_version!r}, expected {RECORD_VERSION}")
        check_record(rec)
        return rec
    except (OSError, ValueError, TypeError, UnicodeDecodeError, DataError) as exc:
        raise DataError(f"{p}: not a valid result record ({exc})") from None


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_record(rec: ResultRecord) -> None:
    """Raise ``ValueError`` naming the first field of ``rec`` a board cannot use as it is."""
    check_task_name(rec.task, "task")
    for key in ("task_hash", "model", "name"):
        if not isinstance(getattr(rec, key), str) or not getattr(rec, key):
            raise ValueError(f"{key}: expected a non-empty string")
    if not re.fullmatch(r"[0-9a-f]{12,64}", rec.task_hash):
        raise ValueError(f"task_hash: expected hex digits, got {rec.task_hash[:20]!r}")
    if not isinstance(rec.seed, int) or isinstance(rec.seed, bool):
        raise ValueError(f"seed: expected an integer, got {rec.seed!r}")
    if not isinstance(rec.config, dict):
        raise ValueError("config: expected an object")
    if not isinstance(rec.score, Score):
        raise ValueError("score: expected a Score")
    if not isinstance(rec.n_windows, dict) or not all(_number(v) for v in rec.n_windows.values()):
        raise ValueError("n_windows: expected numbers")
    if not isinstance(rec.extra, dict):
        raise ValueError("extra: expected an object")


def read_records(directory: str | Path) -> tuple[list[ResultRecord], list[str]]:
    """All valid, self-consistent records of ``directory`` (sorted by file name) and one line per
    file refused: unreadable, or at odds with itself (:func:`~oostraj_bench.evaluation.record_checks.record_problem`:
    a file name its content does not give, a malformed digest, headline figures that do not follow
    from its per-scene and per-stratum ones)."""
    d = Path(directory)
    if not d.is_dir():
        raise DataError(f"{d}: results directory not found")
    good, bad = [], []
    for p in sorted(d.glob("*.json")):
        try:
            rec = read_record(p)
        except DataError as exc:
            bad.append(str(exc))
            continue
        problem = record_problem(rec, p.name)
        if problem is None:
            good.append(rec)
        else:
            bad.append(f"{p}: refused, the record disagrees with itself ({problem})")
    return good, bad
