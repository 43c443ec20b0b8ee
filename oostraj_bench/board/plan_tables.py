"""A plan's tables (the paper's Tables 1-3) rendered from result records: mean +- std over seeds."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oostraj_bench.board.formatting import decimals_for, md_escape
from oostraj_bench.evaluation.plan import Plan
from oostraj_bench.evaluation.results import ResultRecord


def _cell(recs: list[ResultRecord], metric: str) -> str:
    v = np.array([r.score.mean(metric) for r in recs if metric in r.score.metrics])
    if v.size == 0:
        return "n/a"
    d = decimals_for(float(v.mean()))  # three significant digits, the spread with the mean's decimals
    return f"{v.mean():.{d}f} ± {v.std():.{d}f}" if v.size > 1 else f"{v[0]:.{d}f}"


#: Columns of the plan tables: the model, then mean ± sd over seeds of each metric, then the seeds.
TABLE_METRICS = (("sum", "SUM"), ("mse_d", "MSE-D"), ("mse_p", "MSE-P"), ("ade_p", "ADE-P px"))
TABLE_HEADER = ("Model", *(h for _, h in TABLE_METRICS), "seeds")


@dataclass
class TableBlock:
    """One plan table as data: its title and note, and per task its rows
    ``(name, cells, is_reference)`` with cells in :data:`TABLE_HEADER` order after the name."""

    title: str
    note: str
    tasks: list[tuple[str, list[tuple[str, list[str], bool]]]]


def _cells(recs: list[ResultRecord]) -> list[str]:
    return [_cell(recs, key) for key, _ in TABLE_METRICS] + [str(len(recs))]


def table_blocks(plan: Plan, records: list[ResultRecord]) -> list[TableBlock]:
    """Every table of the plan, filled from ``records`` (mean ± sd over seeds).

    Records of different data (task hashes) never share a table: a task with records on several
    hashes gets one block per hash, labelled with it.
    """
    by: dict[tuple[str, str, str, str], list[ResultRecord]] = {}
    hashes: dict[str, list[str]] = {}
    for r in records:
        by.setdefault((r.task, r.task_hash, r.name, r.model), []).append(r)
        if r.task_hash not in hashes.setdefault(r.task, []):
            hashes[r.task].append(r.task_hash)
    blocks = []
    for t in plan.tables:
        per_task = []
        for task in plan.tasks:
            for h in sorted(hashes.get(task, [""])):
                rows = []
                for name in t.rows:
                    m = plan.model(name)
                    recs = [r for r in by.get((task, h, name, m.model), []) if r.config == m.config]
                    rows.append((name, _cells(recs), False))
                for name in t.references:  # rows from other records of the task (e.g. geometric baselines)
                    recs = [r for (tk, hh, n, _), rs in by.items() if tk == task and hh == h and n == name for r in rs]
                    if recs:
                        rows.append((name, _cells(recs), True))
                label = task if len(hashes.get(task, [])) <= 1 else f"{task} (data {h[:12]})"
                per_task.append((label, rows))
        blocks.append(TableBlock(t.title, t.note, per_task))
    return blocks


def render_tables(plan: Plan, records: list[ResultRecord]) -> list[str]:
    """Markdown lines: each table of the plan, one block per task, mean ± sd over seeds."""
    lines: list[str] = []
    for b in table_blocks(plan, records):
        lines += [f"### {b.title}", ""]
        if b.note:
            lines += [b.note, ""]
        for task, rows in b.tasks:
            lines += [f"{task}:", "", "| " + " | ".join(TABLE_HEADER) + " |", "|---" * len(TABLE_HEADER) + "|"]
            lines += [f"| {f'*{md_escape(name)}* (reference)' if ref else md_escape(name)} | " + " | ".join(cells) + " |"
                      for name, cells, ref in rows]
            lines.append("")
    return lines
