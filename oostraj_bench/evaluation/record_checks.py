"""Whether a result record agrees with itself: the checks a board runs before it shows a record.

A record holds its headline figures and, beside them, the figures they are made of: the per-scene
totals of SUM and the per-stratum estimates. An edit that changes one without the others (SUM
104.2 written as 0.01) leaves the record at odds with itself; this module finds that. A record
edited consistently (every figure scaled alike) passes here and fails ``oostraj verify``, which
scores the predictions again.

:func:`record_problem` is a pure function of a record and its file name; it returns the first
problem as one line, or None.
"""

from __future__ import annotations

import math
import re
from typing import Any

#: A :class:`~oostraj_bench.evaluation.results.ResultRecord` (results.py reads records through
#: this module, so it cannot import that one).
ResultRecord = Any

#: How far a headline mean may lie from the mean its parts give (relative): float64 sums of up to
#: a few tens of thousands of windows, in another order, agree far closer than this.
REL_TOL = 1e-6
#: A digest as records hold them.
DIGEST = re.compile(r"sha256:[0-9a-f]{64}")
#: The digests a record may hold (``extra.digests``).
DIGEST_KINDS = ("predictions", "checkpoint")
#: The key of a record's ``extra`` that marks it verified on the board: set in memory from the
#: verification manifest (:func:`~oostraj_bench.evaluation.verified.mark_verified`), so a record
#: file that carries it is refused.
VERIFIED_KEY = "verified"


def _close(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=REL_TOL, abs_tol=1e-9)


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _digest_problem(extra: dict[str, Any]) -> str | None:
    digests = extra.get("digests")
    if digests is None:
        return None   # a record written before digests existed
    if not isinstance(digests, dict) or not digests:
        return "extra.digests: expected an object of digests"
    for kind, value in digests.items():
        if kind not in DIGEST_KINDS:
            return f"extra.digests.{kind}: unknown digest (expected {', '.join(DIGEST_KINDS)})"
        if not isinstance(value, str) or not DIGEST.fullmatch(value):
            return f"extra.digests.{kind}: expected 'sha256:' and 64 hex digits, got {str(value)[:24]!r}"
    if "predictions" not in digests:
        return "extra.digests: no predictions digest"
    return None


def _per_scene_problem(rec: ResultRecord) -> str | None:
    score, head = rec.score, rec.score.metrics["sum"]
    if score.per_scene is None:
        return None   # a record written before per-scene figures existed
    try:
        total = math.fsum(float(v[0]) for v in score.per_scene.values())
        n = sum(int(v[1]) for v in score.per_scene.values())
    except (TypeError, ValueError, IndexError):
        return "score.per_scene: expected [sum of SUM, windows] per scene"
    if n != score.n_windows or len(score.per_scene) != score.n_scenes:
        return (f"score.per_scene: {len(score.per_scene)} scenes of {n} windows, the headline says "
                f"{score.n_scenes} scenes of {score.n_windows}")
    if n and not _close(total / n, head.mean):
        return f"score.metrics.sum: mean {head.mean:.6g}, its per-scene figures give {total / n:.6g}"
    return None


def _strata_problem(rec: ResultRecord) -> str | None:
    score = rec.score
    for kind, labels in score.strata.items():
        n = sum(int(ests["sum"].n_windows) for ests in labels.values() if "sum" in ests)
        if n != score.n_windows:
            return f"score.strata.{kind}: {n} windows over its labels, the headline says {score.n_windows}"
        for metric, head in score.metrics.items():
            parts = [(e[metric].mean, e[metric].n_windows) for e in labels.values() if metric in e]
            if not parts or not all(_finite(m) for m, _ in parts) or not _finite(head.mean):
                continue
            weight = sum(w for _, w in parts)
            if weight != score.n_windows:
                continue   # a metric scored on some windows only: no partition to check
            mean = math.fsum(m * w for m, w in parts) / weight
            if not _close(mean, head.mean):
                return f"score.metrics.{metric}: mean {head.mean:.6g}, its {kind} strata give {mean:.6g}"
    return None


def _headline_problem(rec: ResultRecord) -> str | None:
    m = rec.score.metrics
    for name, e in m.items():
        if _finite(e.mean) and _finite(e.lo) and _finite(e.hi) and not (e.lo - 1e-9 * abs(e.mean) <= e.mean
                                                                         <= e.hi + 1e-9 * abs(e.mean)):
            return f"score.metrics.{name}: mean {e.mean:.6g} outside its interval [{e.lo:.6g}, {e.hi:.6g}]"
    if {"sum", "mse_d", "mse_p"} <= set(m) and not _close(m["sum"].mean, m["mse_d"].mean + m["mse_p"].mean):
        return f"score.metrics.sum: {m['sum'].mean:.6g} is not MSE-D + MSE-P ({m['mse_d'].mean + m['mse_p'].mean:.6g})"
    if m["sum"].n_windows != rec.score.n_windows:
        return f"score.metrics.sum: {m['sum'].n_windows} windows, the record says {rec.score.n_windows}"
    if rec.n_windows.get("test", rec.score.n_windows) != rec.score.n_windows:
        return f"n_windows.test: {rec.n_windows['test']}, the score has {rec.score.n_windows}"
    return None


def record_problem(rec: ResultRecord, filename: str) -> str | None:
    """The first way ``rec``, read from a file named ``filename``, disagrees with itself, as one
    line naming the field; None where it agrees: its file name is the one its content gives
    (:meth:`ResultRecord.filename`), its digests are well formed, SUM is MSE-D + MSE-P within its
    intervals, and the headline means follow from its per-scene totals and from each stratum."""
    if filename != rec.filename():
        return f"file name: its content gives {rec.filename()}"
    if VERIFIED_KEY in rec.extra:
        return f"extra.{VERIFIED_KEY}: the board marks a verified record from the verification manifest, a record does not"
    for check in (_digest_problem(rec.extra), _headline_problem(rec), _per_scene_problem(rec), _strata_problem(rec)):
        if check is not None:
            return check
    return None
