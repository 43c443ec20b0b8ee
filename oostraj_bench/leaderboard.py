"""Rendering the leaderboard from result records alone: one Markdown table per task.

Rows are sorted by SUM (the paper's headline); the best value of each column is in bold. Every
figure is ``mean [lo, hi]`` with its 95% scene-level bootstrap interval; where a model has records
for several seeds, the mean over seeds is shown with the spread (min..max) instead.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oostraj_bench.atomic import save_figure_atomic
from oostraj_bench.results import ResultRecord
from oostraj_bench.scoring import HIGHER_IS_BETTER

COLUMNS = (
    ("sum", "SUM"),
    ("mse_d", "MSE-D"),
    ("mse_p", "MSE-P"),
    ("mse_p_future", "MSE-P future"),
    ("ade_d", "ADE-D px"),
    ("ade_p", "ADE-P px"),
    ("fde_p", "FDE-P px"),
    ("iou_d", "IoU-D"),
    ("iou_p", "IoU-P"),
)


@dataclass
class Row:
    """One model with one config on one task's data: its records over seeds, aggregated."""

    name: str
    model: str
    reference: bool
    records: list[ResultRecord]
    config_hash: str = ""
    label: str = ""

    def __post_init__(self) -> None:
        self.label = self.label or self.name

    def value(self, metric: str) -> tuple[float, float, float]:
        """(mean, lo, hi): the interval for one seed, the min..max over seeds for several."""
        ms = [r.score["metrics"].get(metric) for r in self.records]
        ms = [m for m in ms if m is not None]
        if not ms:
            return (float("nan"),) * 3
        if len(ms) == 1:
            return ms[0]["mean"], ms[0]["lo"], ms[0]["hi"]
        means = np.array([m["mean"] for m in ms])
        return float(means.mean()), float(means.min()), float(means.max())


@dataclass
class Board:
    """One table of the board: the rows of one task on one data hash."""

    task: str
    task_hash: str
    rows: list[Row]
    several: bool = False  # the task has records on other data hashes too

    @property
    def title(self) -> str:
        return f"{self.task} (data {self.task_hash[:12]})" if self.several else self.task

    @property
    def stem(self) -> str:
        """The file-name stem of this table's figures (a slug: task names are checked on read)."""
        return f"{self.task}-{self.task_hash[:12]}" if self.several else self.task


def group_rows(records: list[ResultRecord]) -> list[Board]:
    """Records grouped by (task, data hash) into tables, then by (name, model, config hash) into
    rows; rows sorted by SUM. Records of different data never share a table or a row, and one
    model run with two configs gives two rows (labelled with their config hash)."""
    by: dict[tuple[str, str], dict[tuple[str, str, str], list[ResultRecord]]] = defaultdict(lambda: defaultdict(list))
    for r in records:
        by[(r.task, r.task_hash)][(r.name, r.model, r.config_hash())].append(r)
    per_task = defaultdict(int)
    for task, _ in by:
        per_task[task] += 1
    out = []
    for (task, h) in sorted(by):
        groups = by[(task, h)]
        n_cfg = defaultdict(int)
        for (n, m, _) in groups:
            n_cfg[(n, m)] += 1
        rows = [Row(n, m, any(x.reference for x in rs), sorted(rs, key=lambda x: x.seed), c,
                    f"{n} [config {c}]" if n_cfg[(n, m)] > 1 else n)
                for (n, m, c), rs in groups.items()]
        rows.sort(key=lambda row: (np.nan_to_num(row.value("sum")[0], nan=np.inf), row.label))
        out.append(Board(task, h, rows, per_task[task] > 1))
    return out


def md_escape(text: str) -> str:
    """``text`` safe inside a Markdown table cell: HTML-escaped (no raw tags), ``|`` and
    backticks escaped, line breaks removed."""
    from html import escape

    t = escape(str(text), quote=False).replace("|", "\\|").replace("`", "\\`")
    return " ".join(t.split())


#: Strata shown on the board (all are in the records).
BOARD_STRATA = ("agent_type", "reason", "noise", "n_context")


def strata_table(rows: list[Row]) -> tuple[list[str], list[tuple[str, list[str]]]]:
    """Header ``kind=label`` columns and, per row, the SUM (first seed) of each stratum."""
    cols: list[tuple[str, str]] = []
    for kind in BOARD_STRATA:
        labels = sorted({lab for row in rows for lab in row.records[0].score.get("strata", {}).get(kind, {})},
                        key=lambda s: (len(s), s))
        cols += [(kind, lab) for lab in labels]
    body = []
    for row in rows:
        strata = row.records[0].score.get("strata", {})
        cells = []
        for kind, lab in cols:
            e = strata.get(kind, {}).get(lab, {}).get("sum")
            cells.append("n/a" if e is None else f"{e['mean']:.2f} ({e['n_windows']})")
        body.append((row.label, cells))
    return [f"{k}={v}" for k, v in cols], body


#: The HTML attribute of a best cell.
BEST_ATTR = " class='best'"


def board_cells(rows: list[Row]) -> list[list[tuple[float, str, bool]]]:
    """Per row, per :data:`COLUMNS` entry: (mean, formatted ``mean [lo, hi]``, whether it is the
    column's best among the submissions; references are never best)."""
    best = {}
    for key, _ in COLUMNS:
        vals = [v for v in (row.value(key)[0] for row in rows if not row.reference) if np.isfinite(v)]
        if vals:
            best[key] = max(vals) if key in HIGHER_IS_BETTER else min(vals)
    out = []
    for row in rows:
        cells = []
        for key, _ in COLUMNS:
            v = row.value(key)
            digits = 3 if key.startswith("iou") else 2
            is_best = (not row.reference and key in best and bool(np.isfinite(v[0]))
                       and round(v[0], digits) == round(best[key], digits))
            cells.append((v[0], _fmt(v, digits), is_best))
        out.append(cells)
    return out


def _fmt(v: tuple[float, float, float], digits: int) -> str:
    m, lo, hi = v
    if not np.isfinite(m):
        return "n/a"
    return f"{m:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def horizon_figure(task: str, rows: list[Row], path: str | Path) -> Path:
    """Plot each row's per-horizon future centre error (first seed) into a PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    for row in rows:
        curves = row.records[0].score.get("curves", {})
        y = np.asarray(curves.get("future_center_px", []), dtype=np.float64)
        if y.size == 0:
            continue
        x = np.arange(1, y.size + 1) * float(curves.get("dt", 0.1))
        ax.plot(x, y, label=row.label, linestyle="--" if row.reference else "-")
    ax.set_xlabel("prediction horizon (s)")
    ax.set_ylabel("box-centre error (px)")
    ax.set_title(f"{task}: future error by horizon (test windows)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure_atomic(fig, path)


def examples_png(task: str, rows: list[Row], figures: str | Path, n_models: int = 3, stem: str | None = None) -> Path | None:
    """The example-trajectory figure of a task (``{figures}/{stem}-examples.png``, ``stem`` default
    ``task``): the reference rows and the ``n_models`` best others."""
    from oostraj_bench.examples import examples_figure

    chosen = [r for r in rows if r.reference] + [r for r in rows if not r.reference][:n_models]
    chosen = [r for r in chosen if r.records[0].extra.get("examples")]
    if not chosen:
        return None
    size = chosen[0].records[0].extra.get("image_size")
    return examples_figure(task, [(r.label, r.records[0].extra["examples"]) for r in chosen],
                           tuple(size) if size else None, Path(figures) / f"{stem or task}-examples.png")


def render_markdown(records: list[ResultRecord], problems: list[str] | None = None,
                    figures: str | Path | None = None, plan=None) -> str:
    """The board as Markdown: a header, one table per task, then any skipped records.

    With ``figures`` (a directory), each task's per-horizon error curves are drawn into
    ``{figures}/{task}-horizon.png`` and linked, relative to that directory, below its table.
    """
    lines = ["# oostraj-bench leaderboard", "",
             "Rendered by `oostraj leaderboard` from the result records alone. Lower is better except IoU.",
             "SUM, MSE-D and MSE-P are the paper's metrics exactly as the released code computes them",
             "(mean squared pixel error / 2048; MSE-P over all observed + predicted steps). `MSE-P future`",
             "scores the future alone; ADE/FDE are box-centre distances in pixels. Brackets: 95% scene-level",
             "bootstrap interval (one seed) or min..max over seeds (several).", ""]
    for board in group_rows(records):
        task, rows = board.title, board.rows
        n_test = rows[0].records[0].n_windows.get("test", 0)
        lines += [f"## {task}", "", f"Data hash `{board.task_hash[:12]}`, {n_test} test windows.", ""]
        lines.append("| Model | Seeds | " + " | ".join(h for _, h in COLUMNS) + " |")
        lines.append("|---|---|" + "---|" * len(COLUMNS))
        for row, row_cells in zip(rows, board_cells(rows)):
            cells = [f"**{text}**" if best else text for _, text, best in row_cells]
            label = f"{row.label} (reference, not a submission)" if row.reference else row.label
            lines.append(f"| {md_escape(label)} <code>{md_escape(row.model)}</code> | {len(row.records)} | "
                         + " | ".join(cells) + " |")
        lines.append("")
        head, body = strata_table(rows)
        if head:
            lines += ["SUM by stratum (windows in brackets):", "",
                      "| Model | " + " | ".join(head) + " |", "|---|" + "---|" * len(head)]
            lines += [f"| {md_escape(name)} | " + " | ".join(cells) + " |" for name, cells in body]
            lines.append("")
        if figures is not None:
            png = horizon_figure(task, rows, Path(figures) / f"{board.stem}-horizon.png")
            lines += [f"![{task}: future error by horizon]({png.name})", ""]
            ex = examples_png(task, rows, figures, stem=board.stem)
            if ex is not None:
                lines += [f"![{task}: example trajectories]({ex.name})", ""]
    if plan is not None and plan.tables:
        from oostraj_bench.plan import render_tables

        lines += ["## The paper's tables", "", "Mean ± standard deviation over seeds of each model's test figures.", ""]
        lines += render_tables(plan, records)
    if problems:
        lines += ["## Skipped records", ""] + [f"- {md_escape(p)}" for p in problems] + [""]
    return "\n".join(lines)


def _plan_tables_html(plan, records: list[ResultRecord]) -> str:
    """The plan's tables (:func:`oostraj_bench.plan.table_blocks`) as sortable HTML tables."""
    from html import escape

    from oostraj_bench.plan import TABLE_HEADER, table_blocks

    out = []
    for b in table_blocks(plan, records):
        out.append(f"<h3>{escape(b.title)}</h3>")
        if b.note:
            out.append(f"<p>{escape(b.note)}</p>")
        for task, rows in b.tasks:
            out.append(f"<p>{escape(task)}:</p><table class='board'><thead><tr>"
                       + "".join(f"<th>{escape(h)}</th>" for h in TABLE_HEADER) + "</tr></thead><tbody>")
            for name, cells, ref in rows:
                label = f"{name} (reference)" if ref else name
                out.append(f"<tr{' class=ref' if ref else ''}><td class='name' data-v='{escape(name)}'>{escape(label)}</td>"
                           + "".join(f"<td data-v='{escape(c.split(' ')[0])}'>{escape(c)}</td>" for c in cells) + "</tr>")
            out.append("</tbody></table>")
    return "\n".join(out)


_SORT_JS = """
document.querySelectorAll('table.board').forEach(function (t) {
  t.querySelectorAll('th').forEach(function (th, col) {
    th.addEventListener('click', function () {
      var body = t.tBodies[0], rows = Array.from(body.rows);
      var asc = th.dataset.order !== 'asc';
      rows.sort(function (a, b) {
        var x = parseFloat(a.cells[col].dataset.v), y = parseFloat(b.cells[col].dataset.v);
        if (isNaN(x) || isNaN(y)) { x = a.cells[col].textContent; y = b.cells[col].textContent; }
        return (x > y ? 1 : x < y ? -1 : 0) * (asc ? 1 : -1);
      });
      rows.forEach(function (r) { body.appendChild(r); });
      t.querySelectorAll('th').forEach(function (h) { delete h.dataset.order; });
      th.dataset.order = asc ? 'asc' : 'desc';
    });
  });
});
"""


def render_html(records: list[ResultRecord], problems: list[str] | None = None,
                figures: str | Path | None = None, plan=None) -> str:
    """The board as one static HTML page: a sortable table per task (click a header), the
    per-horizon error figure of each task (drawn into ``figures``), and any skipped records."""
    from html import escape

    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>oostraj-bench leaderboard</title>",
             "<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}"
             "th,td{border:1px solid #ccc;padding:4px 8px;text-align:right}th{cursor:pointer;background:#f4f4f4}"
             "td.name{text-align:left}tr.ref{color:#666;font-style:italic}.best{font-weight:bold}</style></head><body>",
             "<h1>oostraj-bench leaderboard</h1>",
             "<p>Rendered from the result records alone. Lower is better except IoU. SUM, MSE-D and MSE-P are the "
             "paper's metrics as the released code computes them (mean squared pixel error / 2048). Brackets: 95% "
             "scene-level bootstrap interval (one seed) or min..max over seeds. Click a header to sort.</p>"]
    for board in group_rows(records):
        task, rows = board.title, board.rows
        n_test = rows[0].records[0].n_windows.get("test", 0)
        parts.append(f"<h2 id='{escape(board.stem)}'>{escape(task)}</h2><p>Data hash <code>{escape(board.task_hash[:12])}"
                     f"</code>, {n_test} test windows.</p>")
        parts.append("<table class='board'><thead><tr><th>Model</th><th>Seeds</th>"
                     + "".join(f"<th>{escape(h)}</th>" for _, h in COLUMNS) + "</tr></thead><tbody>")
        for row, row_cells in zip(rows, board_cells(rows)):
            label = f"{row.label} (reference, not a submission)" if row.reference else row.label
            cells = [f"<td class='name' data-v='{escape(row.label)}'>{escape(label)} <code>{escape(row.model)}</code></td>",
                     f"<td data-v='{len(row.records)}'>{len(row.records)}</td>"]
            cells += [f"<td{BEST_ATTR if best else ''} data-v='{v:.6g}'>{escape(text)}</td>"
                      for v, text, best in row_cells]
            parts.append(f"<tr{' class=ref' if row.reference else ''}>" + "".join(cells) + "</tr>")
        parts.append("</tbody></table>")
        head, body = strata_table(rows)
        if head:
            parts.append("<p>SUM by stratum (windows in brackets):</p><table class='board'><thead><tr><th>Model</th>"
                         + "".join(f"<th>{escape(h)}</th>" for h in head) + "</tr></thead><tbody>")
            for name, cells in body:
                parts.append(f"<tr><td class='name' data-v='{escape(name)}'>{escape(name)}</td>"
                             + "".join(f"<td data-v='{escape(c.split(' ')[0])}'>{escape(c)}</td>" for c in cells) + "</tr>")
            parts.append("</tbody></table>")
        if figures is not None:
            png = horizon_figure(task, rows, Path(figures) / f"{board.stem}-horizon.png")
            parts.append(f"<p><img src='{escape(png.name)}' alt='{escape(task)}: future error by horizon'></p>")
            ex = examples_png(task, rows, figures, stem=board.stem)
            if ex is not None:
                parts.append("<h3>Example trajectories</h3><p>Green: true boxes (solid observed, dashed future); "
                             "grey: the sensor track seen through the true camera; blue: denoised; red: predicted."
                             f"</p><p><img class='examples' src='{escape(ex.name)}' "
                             f"alt='{escape(task)}: example trajectories'></p>")
    if plan is not None and plan.tables:
        parts.append("<h2>The paper's tables</h2><p>Mean ± standard deviation over seeds.</p>")
        parts.append(_plan_tables_html(plan, records))
    if problems:
        parts.append("<h2>Skipped records</h2><ul>" + "".join(f"<li>{escape(p)}</li>" for p in problems) + "</ul>")
    parts.append(f"<script>{_SORT_JS}</script></body></html>")
    return "\n".join(parts)
