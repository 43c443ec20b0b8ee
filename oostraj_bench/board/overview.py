"""The board's overview: models x current tasks, one headline figure (test SUM) per cell.

One row per model label across the current (not deprecated) tasks' tables; the reference rows
first, the submissions by their mean rank over the tasks they were scored on, the floors last.
A cell is the row's mean SUM on that task (over seeds), marked where the task's table marks it
below the better floor; the best submission of each task is flagged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oostraj_bench.board.formatting import fmt_sig
from oostraj_bench.board.marks import BELOW_FLOOR, row_marks
from oostraj_bench.board.rows import Board


@dataclass(frozen=True)
class OverviewCell:
    """One model on one task: mean SUM (NaN where not scored), its text, whether it is the task's
    best submission, and whether it does not beat the task's better floor."""

    value: float
    text: str
    best: bool
    below_floor: bool


@dataclass(frozen=True)
class OverviewRow:
    """One model label: its kind (``reference``, ``submission`` or ``floor``) and a cell per task."""

    label: str
    kind: str
    cells: tuple[OverviewCell, ...]


@dataclass(frozen=True)
class Overview:
    """The overview table: the tasks (columns: their tables' titles, task ids and anchors) and the rows."""

    tasks: tuple[str, ...]
    anchors: tuple[str, ...]
    rows: tuple[OverviewRow, ...]
    ids: tuple[str, ...] = ()


_KIND_ORDER = {"reference": 0, "submission": 1, "floor": 2, "control": 3}
_MISSING = OverviewCell(float("nan"), "–", False, False)


def overview(boards: list[Board]) -> Overview:
    """The overview of ``boards`` (already the current tasks' tables, in board order)."""
    by_label: dict[str, dict[int, OverviewCell]] = {}
    kinds: dict[str, str] = {}
    ranks: dict[str, list[int]] = {}
    for j, board in enumerate(boards):
        marks = row_marks(board.rows)
        subs = [r for r in board.rows if r.submission and np.isfinite(r.value("sum")[0])]
        best = fmt_sig(subs[0].value("sum")[0]) if subs else None   # rows are sorted by SUM
        for rank, row in enumerate(subs):
            ranks.setdefault(row.label, []).append(rank)
        for row, syms in zip(board.rows, marks.symbols):
            v = row.value("sum")[0]
            text = fmt_sig(v)
            kind = ("reference" if row.reference else "floor" if row.floor else "control" if row.control
                    else "submission")
            kinds.setdefault(row.label, kind)
            by_label.setdefault(row.label, {})[j] = OverviewCell(
                v, text, kind == "submission" and text == best, BELOW_FLOOR in syms)

    def order(label: str) -> tuple:
        r = ranks.get(label, [])
        return (_KIND_ORDER[kinds[label]], float(np.mean(r)) if r else np.inf, label)

    rows = tuple(OverviewRow(label, kinds[label], tuple(by_label[label].get(j, _MISSING) for j in range(len(boards))))
                 for label in sorted(by_label, key=order))
    return Overview(tuple(b.title for b in boards), tuple(b.stem for b in boards), rows, tuple(b.task for b in boards))
