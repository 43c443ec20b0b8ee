"""The marks of a table's rows, from the records' per-scene SUM sums.

A submission that is not significantly better than the better floor is marked, and every
submission gets a rank range, the ranks the noise allows it (:func:`rank_ranges`); both by a
paired scene bootstrap of the SUM difference
(:func:`~oostraj_bench.evaluation.bootstrap.paired_cluster_bootstrap`). A submission whose
per-window protocol the harness did not check (a predictions file, a record older than the
check) is marked too, with the reason in a footnote.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oostraj_bench.board.formatting import fmt_sig
from oostraj_bench.board.rows import PROTOCOL_SYMBOLS, Row
from oostraj_bench.evaluation.bootstrap import Estimate, paired_cluster_bootstrap


#: The paired scene bootstrap behind the marks: resamples, seed, coverage.
MARK_N_BOOT, MARK_SEED, MARK_LEVEL = 1000, 0, 0.95


#: The marks of a row, after its model name.
BELOW_FLOOR = "▼"
#: A submission whose fit read the training windows' true cameras; one a fit of which the
#: wall-clock safety stopped; one whose seeds were fitted by different commits.
TRAINING_CAMERAS, CAPPED, MIXED_COMMITS = "◎", "⏱", "⚑"
#: A submission significantly below the true-camera reference (a reference, not a bound).
BEATS_REFERENCE = "★"
#: A row whose records ``oostraj verify`` re-scored (every one; "✓k/n" where k of n seeds).
VERIFIED = "✓"


def paired_difference(a: Row, b: Row) -> Estimate | None:
    """mean SUM of ``a`` minus that of ``b`` with its paired scene-bootstrap interval, or None
    where either row lacks per-scene sums or they are not on the same scenes and windows."""
    sa, sb = a.scene_sums(), b.scene_sums()
    if sa is None or sb is None or set(sa) != set(sb) or any(sa[k][1] != sb[k][1] for k in sa):
        return None
    keys = sorted(sa)
    return paired_cluster_bootstrap(np.array([sa[k][0] for k in keys]), np.array([sa[k][1] for k in keys]),
                                    np.array([sb[k][0] for k in keys]), np.array([sb[k][1] for k in keys]),
                                    n_boot=MARK_N_BOOT, seed=MARK_SEED, level=MARK_LEVEL)


@dataclass
class Marks:
    """The marks of one table: per row the symbols after its name (and a tooltip), and the
    footnotes that explain the symbols used."""

    symbols: list[list[str]]
    tips: list[list[str]]
    notes: list[str]


def row_marks(rows: list[Row]) -> Marks:
    """The marks of ``rows`` (sorted by SUM) on one table.

    A submission row is marked :data:`BELOW_FLOOR` where it is not significantly better than the
    better floor (the floor row of lower mean SUM): the 95% paired scene-bootstrap interval of
    mean SUM (row) - mean SUM (floor) is not entirely below 0. Rows without per-scene sums
    (records older than them) are not marked. A submission whose fit read the
    training cameras, one a fit of which the wall-clock safety stopped, and one whose seeds come
    from different commits are marked :data:`TRAINING_CAMERAS`, :data:`CAPPED` and
    :data:`MIXED_COMMITS`. A submission whose per-window protocol was not checked gets a footnote
    symbol (:data:`PROTOCOL_SYMBOLS`) naming the reason.
    """
    symbols: list[list[str]] = [[] for _ in rows]
    tips: list[list[str]] = [[] for _ in rows]
    notes: list[str] = []
    floors = [r for r in rows if r.floor and r.scene_sums() is not None and np.isfinite(r.value("sum")[0])]
    best_floor = min(floors, key=lambda r: r.value("sum")[0]) if floors else None
    refs = [r for r in rows if r.reference and not r.untuned and r.scene_sums() is not None]
    reference = refs[0] if refs else None
    reasons: dict[str, str] = {}
    used_floor = False
    used_flags: set[str] = set()
    for i, row in enumerate(rows):
        if row.verified:
            n = len(row.records)
            symbols[i].append(VERIFIED if row.verified == n else f"{VERIFIED}{row.verified}/{n}")
            tips[i].append(f"{row.verified} of {n} records re-scored by oostraj verify")
            used_flags.add(VERIFIED)
        if not row.submission:
            continue
        if best_floor is not None:
            d = paired_difference(row, best_floor)
            if d is not None and not d.hi < 0:
                symbols[i].append(BELOW_FLOOR)
                tips[i].append(f"SUM minus {best_floor.label}: {d.mean:.3g} [{d.lo:.3g}, {d.hi:.3g}]")
                used_floor = True
        if reference is not None:
            d = paired_difference(row, reference)
            if d is not None and d.hi < 0:
                symbols[i].append(BEATS_REFERENCE)
                tips[i].append(f"SUM minus the reference: {d.mean:.3g} [{d.lo:.3g}, {d.hi:.3g}]")
                used_flags.add(BEATS_REFERENCE)
        for flag, sym, tip in ((row.reads_training_cameras, TRAINING_CAMERAS, "fit read the training cameras"),
                               (row.capped, CAPPED, "a fit stopped by the wall-clock safety"),
                               (len(row.commits) > 1, MIXED_COMMITS, f"seeds from {len(row.commits)} commits")):
            if flag:
                symbols[i].append(sym)
                tips[i].append(tip)
                used_flags.add(sym)
        reason = row.protocol_reason()
        if reason is not None:
            if reason not in reasons and len(reasons) < len(PROTOCOL_SYMBOLS):
                reasons[reason] = PROTOCOL_SYMBOLS[len(reasons)]
            symbols[i].append(reasons.get(reason, PROTOCOL_SYMBOLS[-1]))
    pct = f"{MARK_LEVEL:.0%}"
    if used_floor:
        assert best_floor is not None
        notes.append(f"{BELOW_FLOOR} not significantly better than the better floor ({best_floor.label}, SUM "
                     f"{fmt_sig(best_floor.value('sum')[0])}): the {pct} paired scene-bootstrap interval of the SUM "
                     "difference is not entirely below 0 (its mean may still be lower).")
    for sym, note in ((BEATS_REFERENCE, "below the true-camera reference: the 95% paired scene-bootstrap interval of "
                       "the SUM difference is entirely below 0 (the reference is not a bound)"),
                      (TRAINING_CAMERAS, "its fit read the training windows' true cameras (the rig), as the "
                       "reference is told the test ones: a model that may not is not given them"),
                      (CAPPED, "a fit was stopped by the wall-clock safety, not by its epochs or early stopping: "
                       "under-trained"),
                      (MIXED_COMMITS, "its seeds were fitted by different commits: the mean is over different code"),
                      (VERIFIED, "verified: oostraj verify scored its records again (from their checkpoint, a "
                       "refit or their predictions file) and found every figure the same (leaderboard/verified.json); "
                       "a row without the mark is self-reported")):
        if sym in used_flags:
            notes.append(f"{sym} {note}.")
    for reason, sym in reasons.items():
        notes.append(f"{sym} per-window protocol not checked: {reason}.")
    return Marks(symbols, tips, notes)


#: What a task table's rank column says (Markdown and HTML alike).
RANK_NOTE = ("Rank: the ranks among the submissions that the noise allows a row: from 1 + the number of "
             "submissions significantly better than it to the number of submissions not significantly worse "
             "(95% paired scene bootstrap of each pair's SUM difference); rows whose ranges overlap are not "
             "told apart by the test scenes.")


def ranked_row(row: Row) -> bool:
    """Whether :func:`rank_ranges` gives ``row`` a rank: a submission with per-scene sums."""
    return row.submission and row.scene_sums() is not None


def rank_ranges(rows: list[Row]) -> list[tuple[int, int] | None]:
    """Per row of a table, its rank range among the submissions (1 = best), or None for a
    reference, a floor, a control and a submission without per-scene sums.

    With the N submissions that have per-scene sums, a row's range runs from 1 + the number of
    them significantly better than it (the 95% paired scene-bootstrap interval of their SUM
    minus its SUM entirely below 0) to N - the number significantly worse (entirely above 0):
    every pair is compared, so that a tie group shows as rows sharing ranks, whatever lies
    between them in the table's order.
    """
    ranked = [i for i, r in enumerate(rows) if ranked_row(r)]
    better = {i: 0 for i in ranked}
    worse = {i: 0 for i in ranked}
    for a_pos, a in enumerate(ranked):
        for b in ranked[a_pos + 1:]:
            d = paired_difference(rows[a], rows[b])          # SUM(a) - SUM(b)
            if d is None:
                continue
            if d.hi < 0:
                better[b] += 1
                worse[a] += 1
            elif d.lo > 0:
                better[a] += 1
                worse[b] += 1
    n = len(ranked)
    out: list[tuple[int, int] | None] = [None] * len(rows)
    for i in ranked:
        out[i] = (1 + better[i], n - worse[i])
    return out


def rank_text(r: tuple[int, int] | None) -> str:
    """A rank range as a table shows it: "1", "2–4"; "–" for none."""
    if r is None:
        return "–"
    return str(r[0]) if r[0] == r[1] else f"{r[0]}–{r[1]}"
