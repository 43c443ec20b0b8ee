"""A plan's tables (the paper's Tables 1-3) rendered from result records, in the board's one
interval convention: SUM's mean over seeds with its 95% bootstrap interval (two-level over scenes
and seeds for several seeds), the other metrics' means; the best submission's SUM in bold; the
rows from outside the plan tagged for what they are (floor, reference, or a submission shown for
comparison)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from oostraj_bench.board.formatting import INTERVAL, fmt_interval, fmt_sig, md_escape
from oostraj_bench.board.rows import FLOOR_MODELS, Row
from oostraj_bench.evaluation.plan import Plan
from oostraj_bench.evaluation.results import ResultRecord

#: Columns of the plan tables: the model, then each metric (SUM with its interval), then the seeds.
TABLE_METRICS = (("sum", "SUM"), ("mse_d", "MSE-D"), ("mse_p", "MSE-P"), ("ade_p", "ADE-P px"))
TABLE_HEADER = ("Model", *(f"{h} [{INTERVAL}]" if k == "sum" else h for k, h in TABLE_METRICS), "seeds")


def _cells(recs: list[ResultRecord]) -> list[str]:
    """A row's cells: SUM ``mean [lo, hi]`` (:meth:`Row.value`), the other metrics' means over
    the seeds that scored them (``n/a`` where none did), the number of seeds."""
    out = []
    for key, _ in TABLE_METRICS:
        scored = [r for r in recs if key in r.score.metrics]
        if not scored:
            out.append("n/a")
            continue
        v = Row(scored[0].name, scored[0].model, scored[0].reference, scored).value(key)
        out.append(fmt_interval(*v) if key == "sum" else fmt_sig(v[0]))
    return out + [str(len(recs))]


def _tag(recs: list[ResultRecord]) -> str:
    """What a row from outside the plan is: ``floor``, ``reference`` or ``for comparison``."""
    if any(r.reference for r in recs):
        return "reference"
    return "floor" if recs and recs[0].model in FLOOR_MODELS else "for comparison"


def _mean_sum(recs: list[ResultRecord]) -> float:
    v = [r.score.mean("sum") for r in recs if "sum" in r.score.metrics]
    return float(np.mean(v)) if v else float("nan")


@dataclass
class TableBlock:
    """One plan table as data: its title and note, and per task its rows ``(name, cells, tag)``,
    cells in :data:`TABLE_HEADER` order after the name, ``tag`` "" for a row of the plan, else
    :func:`_tag`'s; ``best``: per task label, the name of its best submission by SUM (a plan row
    or one shown for comparison, never a floor or a reference)."""

    title: str
    note: str
    tasks: list[tuple[str, list[tuple[str, list[str], str]]]]
    best: dict[str, str] = field(default_factory=dict)


def table_blocks(plan: Plan, records: list[ResultRecord]) -> list[TableBlock]:
    """Every table of the plan, filled from ``records`` (the module's convention).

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
        per_task, best = [], {}
        for task in plan.tasks:
            for h in sorted(hashes.get(task, [""])):
                rows, sums = [], {}
                for name in t.rows:
                    m = plan.model(name)
                    recs = [r for r in by.get((task, h, name, m.model), []) if r.config == m.config]
                    rows.append((name, _cells(recs), ""))
                    sums[name] = _mean_sum(recs)
                for name in t.references:  # rows from other records of the task (e.g. geometric baselines)
                    recs = [r for (tk, hh, n, _), rs in by.items() if tk == task and hh == h and n == name for r in rs]
                    if recs:
                        tag = _tag(recs)
                        rows.append((name, _cells(recs), tag))
                        if tag == "for comparison":
                            sums[name] = _mean_sum(recs)
                label = task if len(hashes.get(task, [])) <= 1 else f"{task} (data {h[:12]})"
                per_task.append((label, rows))
                finite = {n: v for n, v in sums.items() if np.isfinite(v)}
                if finite:
                    best[label] = min(finite, key=finite.get)
        blocks.append(TableBlock(t.title, t.note, per_task, best))
    return blocks


def render_tables(plan: Plan, records: list[ResultRecord]) -> list[str]:
    """Markdown lines: each table of the plan, one block per task (the module's convention)."""
    lines: list[str] = []
    for b in table_blocks(plan, records):
        lines += [f"### {b.title}", ""]
        if b.note:
            lines += [b.note, ""]
        for task, rows in b.tasks:
            lines += [f"{task}:", "", "| " + " | ".join(TABLE_HEADER) + " |", "|---" * len(TABLE_HEADER) + "|"]
            for name, cells, tag in rows:
                label = f"*{md_escape(name)}* ({tag})" if tag else md_escape(name)
                if b.best.get(task) == name:
                    cells = [f"**{cells[0]}**", *cells[1:]]
                lines.append(f"| {label} | " + " | ".join(cells) + " |")
            lines.append("")
    return lines
