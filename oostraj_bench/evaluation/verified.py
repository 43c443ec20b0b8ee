"""The verification manifest (``leaderboard/verified.json``): which records ``oostraj verify`` re-scored.

Keyed by the sha256 of a record file's bytes, so that a record changed after it was verified
(one byte) is no longer in it and loses its mark on the board. Each entry: the record's file name
(for people reading the file), the date and commit of the verification, how the record was
re-run, and the largest differences found. Written atomically by ``oostraj verify --write``,
merged with what the file already holds.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import hashlib
import json
import math
from pathlib import Path
from typing import Any

from oostraj_bench.evaluation.record_checks import VERIFIED_KEY
from oostraj_bench.evaluation.results import ResultRecord
from oostraj_bench.evaluation.verify import Verdict
from oostraj_bench.infra.atomic import write_text_atomic
from oostraj_bench.infra.errors import DataError

MANIFEST_FORMAT = "oostraj-verified/1"


def file_digest(path: str | Path) -> str:
    """``sha256:<64 hex>`` of a file's bytes."""
    return "sha256:" + hashlib.sha256(Path(path).read_bytes()).hexdigest()


def read_manifest(path: str | Path) -> dict[str, dict[str, Any]]:
    """The manifest's entries by record digest (empty where the file does not exist); a malformed
    file is one :class:`DataError` naming it."""
    p = Path(path)
    if not p.exists():
        return {}
    try:
        raw = json.loads(p.read_text(encoding="utf-8"))
        if not isinstance(raw, dict) or raw.get("format") != MANIFEST_FORMAT or not isinstance(raw.get("records"), dict):
            raise ValueError(f"expected {{'format': {MANIFEST_FORMAT!r}, 'records': {{...}}}}")
        return raw["records"]
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise DataError(f"{p}: not a verification manifest ({exc})") from None


def manifest_entry(verdict: Verdict, commit: str) -> dict[str, Any]:
    """What the manifest keeps of a verified record."""
    c = verdict.comparison
    assert c is not None
    return {"file": verdict.path.name, "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "commit": commit, "how": verdict.how, "max_rel": c.max_rel,
            "max_px": None if math.isnan(c.max_px) else c.max_px, "same_digest": c.same_digest}


def write_manifest(path: str | Path, verdicts: list[Verdict], rtol: float, atol_px: float, commit: str,
                   exact: bool = False) -> int:
    """Add the records of ``verdicts`` that verified to the manifest at ``path`` (atomically;
    entries of other records kept, an entry of the same bytes replaced); return how many."""
    entries = read_manifest(path)
    n = 0
    for v in verdicts:
        if v.ok(rtol, atol_px, exact):
            entries[file_digest(v.path)] = {**manifest_entry(v, commit), "rtol": rtol, "atol_px": atol_px,
                                            "exact": exact}
            n += 1
    text = json.dumps({"format": MANIFEST_FORMAT, "records": dict(sorted(entries.items()))}, indent=1, sort_keys=True)
    write_text_atomic(Path(path), text + "\n")
    return n


def verified_files(results: str | Path, manifest: str | Path) -> dict[str, dict[str, Any]]:
    """The record files of ``results`` (by name) whose bytes the manifest at ``manifest`` lists."""
    entries = read_manifest(manifest)
    out = {}
    for p in sorted(Path(results).glob("*.json")):
        entry = entries.get(file_digest(p))
        if entry is not None:
            out[p.name] = entry
    return out


def mark_verified(records: list[ResultRecord], results: str | Path, manifest: str | Path) -> list[ResultRecord]:
    """``records`` (read from ``results``) with those whose file bytes the manifest lists marked
    verified (``extra.verified``: the manifest's entry), in memory; the others as they are."""
    marked = verified_files(results, manifest)
    return [dataclasses.replace(r, extra={**r.extra, VERIFIED_KEY: marked[r.filename()]}) if r.filename() in marked
            else r for r in records]
