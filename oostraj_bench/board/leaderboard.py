"""Rendering the leaderboard from result records alone: one Markdown table per task.

Rows are sorted by SUM (the paper's headline); the best value of each column is in bold. Every
figure is ``mean [lo, hi]`` with its 95% scene-level bootstrap interval; where a model has records
for several seeds, the mean over seeds is shown with the spread (min..max) instead. Beside SUM:
the median window SUM and the share of SUM held by the worst 1% of windows.

Marks (:func:`row_marks`, from the records' per-scene SUM sums): the floors (:data:`FLOOR_MODELS`,
predictions that ignore the target's sensor track) are reference rows, and a submission that does
not beat the better floor, or whose difference from the submission above it is within the noise,
is marked; both by a paired scene bootstrap of the SUM difference
(:func:`~oostraj_bench.evaluation.bootstrap.paired_cluster_bootstrap`). A submission whose per-window
protocol the harness did not check (a predictions file, a record older than the check) is marked
too, with the reason in a footnote.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oostraj_bench.board.formatting import fmt_interval, fmt_sig
from oostraj_bench.infra.atomic import save_figure_atomic
from oostraj_bench.evaluation.bootstrap import Estimate, paired_cluster_bootstrap
from oostraj_bench.evaluation.results import ResultRecord
from oostraj_bench.evaluation.protocol import MAX_MODES
from oostraj_bench.evaluation.scoring import HIGHER_IS_BETTER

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

#: The multi-modal columns (at most MAX_MODES = 6 modes per window: the best mode's errors, and the share of windows
#: whose every mode ends more than 64 px off), shown on a task's board where a record has them.
MULTIMODAL_COLUMNS = (("min_ade_k", f"minADE-{MAX_MODES} px"), ("min_fde_k", f"minFDE-{MAX_MODES} px"),
                      ("miss_rate", "miss rate"))


#: The columns of a task's main table (the rest, and the distribution, one click away): the
#: paper's SUM and its two parts, the future's centre errors, and minADE-6 and the miss rate where
#: a row predicts several modes.
MAIN_KEYS = frozenset({"sum", "mse_d", "mse_p", "ade_p", "fde_p", "min_ade_k", "miss_rate"})


def board_columns(rows: list["Row"], main: bool = False) -> tuple[tuple[str, str], ...]:
    """The metric columns of a task's board: :data:`COLUMNS`, plus :data:`MULTIMODAL_COLUMNS`
    where one of its rows predicts several modes; with ``main``, only :data:`MAIN_KEYS`."""
    multi = any("min_ade_k" in r.score.metrics for row in rows for r in row.records)
    cols = COLUMNS + (MULTIMODAL_COLUMNS if multi else ())
    return tuple(c for c in cols if c[0] in MAIN_KEYS) if main else cols


#: The SUM distribution columns shown beside SUM (``score.distribution``): key, header.
DISTRIBUTION_COLUMNS = (("sum_median", "SUM median"), ("sum_worst1pct_share", "worst-1% share of SUM"))

#: The floors, by model spec: predictions that ignore the target's sensor track, shown as
#: reference rows; every submission is compared with the better of them.
FLOOR_MODELS = {"baselines.constant:MeanBox": "MeanBox", "baselines.constant:ContextMean": "ContextMean"}

#: The paired scene bootstrap behind the marks: resamples, seed, coverage.
MARK_N_BOOT, MARK_SEED, MARK_LEVEL = 1000, 0, 0.95

#: The marks of a row, after its model name.
BELOW_FLOOR, TIED = "▼", "≈"
#: Footnote symbols of the reasons a row's per-window protocol was not checked, in order of use.
PROTOCOL_SYMBOLS = ("†", "‡", "§")
#: The reason given for records written before the harness checked the per-window protocol.
PRE_CHECK_REASON = "record written before the harness checked it"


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
        ms = [r.score.metrics.get(metric) for r in self.records]
        ms = [m for m in ms if m is not None]
        if not ms:
            return (float("nan"),) * 3
        if len(ms) == 1:
            return ms[0].mean, ms[0].lo, ms[0].hi
        means = np.array([m.mean for m in ms])
        return float(means.mean()), float(means.min()), float(means.max())

    @property
    def floor(self) -> bool:
        """Whether this row is a floor (:data:`FLOOR_MODELS`)."""
        return self.model in FLOOR_MODELS

    @property
    def untuned(self) -> bool:
        """A reference run with given, untuned noise parameters (real data, no world truth)."""
        return self.reference and any("parameters" in r.config for r in self.records)

    @property
    def submission(self) -> bool:
        """Neither a reference nor a floor: a row that is ranked, bolded and marked."""
        return not (self.reference or self.floor)

    def distribution(self, key: str) -> float:
        """``score.distribution[key]``, the mean over seeds; NaN where no record has it."""
        vals = [(r.score.distribution or {}).get(key) for r in self.records]
        vals = [float(v) for v in vals if isinstance(v, (int, float))]
        return float(np.mean(vals)) if vals else float("nan")

    def scene_sums(self) -> dict[str, tuple[float, int]] | None:
        """``{scene: (sum of SUM, windows)}``, the sums averaged over seeds, from every record's
        ``score.per_scene``; None where a record has none or the records disagree on the
        scenes or their window counts (then the row is not marked)."""
        per = [r.score.per_scene for r in self.records]
        if not per or any(not isinstance(p, dict) or not p for p in per):
            return None
        try:
            counts = [{k: int(v[1]) for k, v in p.items()} for p in per]
            sums = [{k: float(v[0]) for k, v in p.items()} for p in per]
        except (TypeError, ValueError, IndexError):
            return None
        if any(c != counts[0] for c in counts):
            return None
        return {k: (float(np.mean([s[k] for s in sums])), counts[0][k]) for k in counts[0]}

    def protocol_reason(self) -> str | None:
        """Why the per-window protocol was not checked for this submission row (the first record
        that says so), or None where every record was checked (and for references and floors)."""
        if not self.submission:
            return None
        for r in self.records:
            p = r.extra.get("protocol")
            if not isinstance(p, dict):
                return PRE_CHECK_REASON
            if not p.get("batch_checked"):
                return str(p.get("reason") or "not checked")
        return None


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

    A submission row is marked :data:`BELOW_FLOOR` where it does not beat the better floor (the
    floor row of lower mean SUM): the 95% paired scene-bootstrap interval of mean SUM (row) - mean
    SUM (floor) is not entirely below 0; and :data:`TIED` where its difference from the nearest
    submission row above it is within that noise (the interval contains 0). Rows without
    per-scene sums (records older than them) are not marked. A submission whose per-window
    protocol was not checked gets a footnote symbol (:data:`PROTOCOL_SYMBOLS`) naming the reason.
    """
    symbols: list[list[str]] = [[] for _ in rows]
    tips: list[list[str]] = [[] for _ in rows]
    notes: list[str] = []
    floors = [r for r in rows if r.floor and r.scene_sums() is not None and np.isfinite(r.value("sum")[0])]
    best_floor = min(floors, key=lambda r: r.value("sum")[0]) if floors else None
    reasons: dict[str, str] = {}
    above: Row | None = None
    used_floor = used_tie = False
    for i, row in enumerate(rows):
        if not row.submission:
            continue
        if best_floor is not None:
            d = paired_difference(row, best_floor)
            if d is not None and not d.hi < 0:
                symbols[i].append(BELOW_FLOOR)
                tips[i].append(f"SUM minus {best_floor.label}: {d.mean:.3g} [{d.lo:.3g}, {d.hi:.3g}]")
                used_floor = True
        if above is not None:
            d = paired_difference(row, above)
            if d is not None and d.lo <= 0 <= d.hi:
                symbols[i].append(TIED)
                tips[i].append(f"SUM minus {above.label}: {d.mean:.3g} [{d.lo:.3g}, {d.hi:.3g}]")
                used_tie = True
        reason = row.protocol_reason()
        if reason is not None:
            if reason not in reasons and len(reasons) < len(PROTOCOL_SYMBOLS):
                reasons[reason] = PROTOCOL_SYMBOLS[len(reasons)]
            symbols[i].append(reasons.get(reason, PROTOCOL_SYMBOLS[-1]))
        above = row
    pct = f"{MARK_LEVEL:.0%}"
    if used_floor:
        assert best_floor is not None
        notes.append(f"{BELOW_FLOOR} does not beat the better floor ({best_floor.label}, SUM "
                     f"{best_floor.value('sum')[0]:.4g}): the {pct} paired scene-bootstrap interval of the SUM "
                     "difference is not entirely below 0.")
    if used_tie:
        notes.append(f"{TIED} within the noise of the submission above it: the {pct} paired scene-bootstrap "
                     "interval of the SUM difference contains 0.")
    for reason, sym in reasons.items():
        notes.append(f"{sym} per-window protocol not checked: {reason}.")
    return Marks(symbols, tips, notes)


def distribution_cells(row: Row) -> list[tuple[float, str]]:
    """Per :data:`DISTRIBUTION_COLUMNS` entry: (value, text): the median window SUM, and the
    worst 1%'s share of SUM as a percentage; ``n/a`` for records without them."""
    med, share = (row.distribution(k) for k, _ in DISTRIBUTION_COLUMNS)
    return [(med, fmt_sig(med)),
            (share, f"{100 * share:.0f}%" if np.isfinite(share) else "n/a")]


def _label(row: Row) -> str:
    if row.floor:
        return f"{row.label} (floor, not a submission)"
    if row.untuned:
        return f"{row.label} (reference with given, untuned noise parameters: no world truth; not a submission)"
    return f"{row.label} (reference, not a submission)" if row.reference else row.label


def deprecation(task: str) -> str:
    """Why ``task`` is deprecated ("" for a current or unregistered task), from the registry."""
    from oostraj_bench.data.tasks import default_registry

    reg = default_registry()
    return reg.get(task).deprecated if reg.has(task) else ""


#: What the board says of a fixed-camera task (:attr:`~oostraj_bench.data.tasks.TaskSpec.fixed_camera`).
FIXED_CAMERA_NOTE = ("Fixed camera: every scene, train and test alike, is seen by the same pole (the paper's regime, "
                     "as Vi-Fi's one camera); exempt from the distinct-camera rule, which this task exists to break. "
                     "A model may memorise the camera here; compare it with the other tasks to see how much it did.")


def fixed_camera(task: str) -> bool:
    """Whether ``task`` is registered as a fixed-camera task."""
    from oostraj_bench.data.tasks import default_registry

    reg = default_registry()
    return reg.has(task) and reg.get(task).fixed_camera


def ordered(boards: list[Board]) -> list[Board]:
    """Current tasks' tables first, deprecated ones after; within each, registered tasks in the
    registry's order (the static task first, the highway last), then any other task by name."""
    from oostraj_bench.data.tasks import default_registry

    ids = default_registry().registration_order()
    pos = {t: i for i, t in enumerate(ids)}
    return sorted(boards, key=lambda b: (bool(deprecation(b.task)), pos.get(b.task, len(ids)), b.task, b.task_hash))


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
        labels = sorted({lab for row in rows for lab in row.records[0].score.strata.get(kind, {})},
                        key=lambda s: (len(s), s))
        cols += [(kind, lab) for lab in labels]
    body = []
    for row in rows:
        strata = row.records[0].score.strata
        cells = []
        for kind, lab in cols:
            e = strata.get(kind, {}).get(lab, {}).get("sum")
            cells.append("n/a" if e is None else f"{fmt_sig(e.mean)} ({e.n_windows})")
        body.append((row.label, cells))
    return [f"{k}={v}" for k, v in cols], body


#: The HTML attribute of a best cell.
BEST_ATTR = " class='best'"


def board_cells(rows: list[Row], main: bool = False) -> list[list[tuple[float, str, bool]]]:
    """Per row, per :func:`board_columns` entry (``main``: the main table's): (mean, ``mean [lo,
    hi]`` in :data:`~oostraj_bench.board.formatting.SIG_DIGITS` significant digits (``main``: the
    interval of SUM alone, the other columns' in the full table), whether it is the
    column's best among the submissions, ties at the digits shown included; references and floors
    are never best)."""
    best = {}
    columns = board_columns(rows, main)
    for key, _ in columns:
        vals = [v for v in (row.value(key)[0] for row in rows if row.submission) if np.isfinite(v)]
        if vals:
            best[key] = fmt_sig(max(vals) if key in HIGHER_IS_BETTER else min(vals))
    out = []
    for row in rows:
        cells = []
        for key, _ in columns:
            v = row.value(key)
            is_best = row.submission and key in best and bool(np.isfinite(v[0])) and fmt_sig(v[0]) == best[key]
            text = fmt_sig(v[0]) if main and key != "sum" else fmt_interval(*v)  # main: SUM's interval only
            cells.append((v[0], text, is_best))
        out.append(cells)
    return out


#: How many submissions the horizon figure draws (the best by SUM), beside the better floor and
#: the references.
FIGURE_SUBMISSIONS = 4


def figure_rows(rows: list[Row], n: int = FIGURE_SUBMISSIONS) -> list[Row]:
    """The rows a task's figure draws: the references, the ``n`` best submissions and the better
    floor (``rows`` sorted by SUM), rows without a finite SUM left out."""
    ok = [r for r in rows if np.isfinite(r.value("sum")[0])]
    floors = [r for r in ok if r.floor][:1]
    return [r for r in ok if r.reference] + [r for r in ok if r.submission][:n] + floors


def short_label(label: str, reference: bool) -> str:
    """A reference's label without its parenthesised explanation (figures and the overview have no
    room for it): "True-camera reference (true camera + ...)" -> "True-camera reference"; any other
    label as it is (its brackets tell models apart: "OOSTraj (projective VPP)")."""
    return label.split(" (", 1)[0] if reference and not label.startswith("(") else label


def horizon_figure(task: str, rows: list[Row], path: str | Path) -> Path:
    """Plot the per-horizon future centre error (first seed) of :func:`figure_rows` into a PNG at
    ``path``: submissions solid in distinct colours, the floor dashed grey, references dotted
    black; the legend outside the axes; a log error axis where the curves span over a decade."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4), dpi=110)
    colours = plt.get_cmap("tab10").colors
    lows, highs, k = [], [], 0
    for row in figure_rows(rows):
        curves = row.records[0].score.curves
        y = np.asarray(curves.get("future_center_px", []), dtype=np.float64)
        if y.size == 0:
            continue
        x = np.arange(1, y.size + 1) * float(curves.get("dt", 0.1))
        if row.reference:
            style = dict(color="black", linestyle=":", linewidth=2.0)
        elif row.floor:
            style = dict(color="0.55", linestyle="--", linewidth=1.5)
        else:
            style = dict(color=colours[k % len(colours)], linestyle="-", linewidth=1.8)
            k += 1
        ax.plot(x, y, label=short_label(row.label, row.reference), **style)
        pos = y[np.isfinite(y) & (y > 0)]
        if pos.size:
            lows.append(pos.min())
            highs.append(pos.max())
    if lows and max(highs) > 10 * min(lows):
        from matplotlib.ticker import FuncFormatter, LogLocator

        ax.set_yscale("log")
        ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(FuncFormatter(lambda v, _: ""))
    ax.set_xlabel("prediction horizon (s)")
    ax.set_ylabel("box-centre error (px)" + (", log scale" if ax.get_yscale() == "log" else ""))
    ax.set_title(f"{task}: future error by horizon (test windows)")
    ax.grid(alpha=0.3, which="both")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    fig.tight_layout()
    return save_figure_atomic(fig, path)


def examples_png(task: str, rows: list[Row], figures: str | Path, n_models: int = 3, stem: str | None = None) -> Path | None:
    """The example-trajectory figure of a task (``{figures}/{stem}-examples.png``, ``stem`` default
    ``task``): the reference rows and the ``n_models`` best submissions."""
    from oostraj_bench.evaluation.examples import examples_figure

    chosen = [r for r in rows if r.reference] + [r for r in rows if r.submission][:n_models]
    chosen = [r for r in chosen if r.records[0].extra.get("examples")]
    if not chosen:
        return None
    size = chosen[0].records[0].extra.get("image_size")
    return examples_figure(task, [(r.label, r.records[0].extra["examples"]) for r in chosen],
                           tuple(size) if size else None, Path(figures) / f"{stem or task}-examples.png")


def as_plans(plan) -> list:
    """``plan`` (None, one :class:`~oostraj_bench.evaluation.plan.Plan` or several) as a list."""
    if plan is None:
        return []
    return list(plan) if isinstance(plan, (list, tuple)) else [plan]


def plan_is_deprecated(plan) -> bool:
    """Whether every task of ``plan`` is deprecated (its tables are folded with those tasks)."""
    return bool(plan.tasks) and all(deprecation(t) for t in plan.tasks)


#: What the board's header says about its figures (Markdown and HTML alike).
INTRO = ("Rendered by `oostraj leaderboard` from the result records alone. Lower is better except IoU. "
         "SUM, MSE-D and MSE-P are the paper's metrics exactly as the released code computes them "
         "(mean squared pixel error / 2048; MSE-P over all observed + predicted steps); ADE/FDE are "
         "box-centre distances in pixels; minADE-6/minFDE-6 the best of at most 6 modes, the miss rate "
         "the share of windows whose every mode ends over 64 px off. Brackets: 95% scene-level bootstrap "
         "interval (one seed) or min..max over seeds (several); three significant digits. Floors (MeanBox, "
         "ContextMean) ignore the target's sensor track; a submission that does not beat the better floor "
         "is marked ▼, one within the noise of the submission above it ≈ (95% paired scene bootstrap of "
         "the SUM difference), one whose per-window protocol was not checked with a footnote symbol. "
         "Each task's full metrics (the SUM distribution: its median window, the worst 1%'s share; "
         "MSE-P of the future alone; IoU) and its SUM by stratum are folded below its main table.")


def table_headers(rows: list[Row], main: bool) -> list[str]:
    """The metric headers of a task's table (``main``: its main columns; else every column, the
    SUM distribution's two after SUM)."""
    headers = [h for _, h in board_columns(rows, main)]
    if not main:
        headers[1:1] = [h for _, h in DISTRIBUTION_COLUMNS]
    return headers


def _md_table(rows: list[Row], main: bool) -> list[str]:
    marks = row_marks(rows)
    headers = table_headers(rows, main)
    lines = ["| Model | Seeds | " + " | ".join(headers) + " |", "|---|---|" + "---|" * len(headers)]
    for row, row_cells, syms in zip(rows, board_cells(rows, main), marks.symbols):
        cells = [f"**{text}**" if best else text for _, text, best in row_cells]
        if not main:
            cells[1:1] = [text for _, text in distribution_cells(row)]
        mark = (" " + " ".join(syms)) if syms else ""
        lines.append(f"| {md_escape(_label(row))} <code>{md_escape(row.model)}</code>{mark} | {len(row.records)} | "
                     + " | ".join(cells) + " |")
    return lines


def _md_overview(boards: list[Board]) -> list[str]:
    from oostraj_bench.board.overview import overview

    ov = overview(boards)
    if not ov.rows:
        return []
    lines = ["## Overview", "", "Test SUM of every model on each current task (mean over seeds; the task's table has "
             "the intervals). Bold: the task's best submission; ▼: does not beat the task's better floor; –: not "
             "scored there. References first, then submissions by mean rank, floors last.", "",
             "| Model | " + " | ".join(f"[{md_escape(t)}](#{a})" + (" (fixed camera)" if fixed_camera(i) else "")
                                       for t, a, i in zip(ov.tasks, ov.anchors, ov.ids)) + " |",
             "|---|" + "---|" * len(ov.tasks)]
    for r in ov.rows:
        name = md_escape(r.label) + {"reference": " *(reference)*", "floor": " *(floor)*"}.get(r.kind, "")
        cells = [(f"**{c.text}**" if c.best else c.text) + (f" {BELOW_FLOOR}" if c.below_floor else "") for c in r.cells]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines + [""]


def _md_task_section(board: Board, figures: str | Path | None) -> list[str]:
    """One task's Markdown section: heading, notes, main table, marks, the folded full metrics
    and strata, its figures (drawn into ``figures`` where given)."""
    task, rows = board.title, board.rows
    n_test = rows[0].records[0].n_windows.get("test", 0)
    lines = [f"## {task}", ""]
    if deprecation(board.task):
        lines += [f"**Deprecated**: {md_escape(deprecation(board.task))}", ""]
    if fixed_camera(board.task):
        lines += [f"**{md_escape(FIXED_CAMERA_NOTE)}**", ""]
    lines += [f"Data hash `{board.task_hash[:12]}`, {n_test} test windows.", ""]
    lines += _md_table(rows, main=True) + [""]
    marks = row_marks(rows)
    if marks.notes:
        lines += [f"- {md_escape(n)}" for n in marks.notes] + [""]
    lines += ["<details><summary>All metrics</summary>", ""] + _md_table(rows, main=False) + ["", "</details>", ""]
    head, body = strata_table(rows)
    if head:
        lines += ["<details><summary>SUM by stratum (windows in brackets)</summary>", "",
                  "| Model | " + " | ".join(head) + " |", "|---|" + "---|" * len(head)]
        lines += [f"| {md_escape(name)} | " + " | ".join(cells) + " |" for name, cells in body]
        lines += ["", "</details>", ""]
    if figures is not None:
        png = horizon_figure(task, rows, Path(figures) / f"{board.stem}-horizon.png")
        lines += [f"![{task}: future error by horizon]({png.name})", ""]
        ex = examples_png(task, rows, figures, stem=board.stem)
        if ex is not None:
            lines += [f"![{task}: example trajectories]({ex.name})", ""]
    return lines


def render_markdown(records: list[ResultRecord], problems: list[str] | None = None,
                    figures: str | Path | None = None, plan=None) -> str:
    """The board as Markdown: a header, the overview (models x current tasks), one section per
    current task (main table, marks, the full metrics and the strata folded), the current plans'
    tables (``plan``: one plan or several), then the deprecated tasks and their plans' tables,
    then any skipped records.

    With ``figures`` (a directory), each task's per-horizon error curves are drawn into
    ``{figures}/{stem}-horizon.png`` and linked, relative to that directory, below its table.
    """
    boards = ordered(group_rows(records))
    current = [b for b in boards if not deprecation(b.task)]
    old = [b for b in boards if deprecation(b.task)]
    plans = as_plans(plan)
    lines = ["# oostraj-bench leaderboard", "", INTRO, ""]
    lines += _md_overview(current)
    for board in current:
        lines += _md_task_section(board, figures)
    lines += _md_plan_tables([p for p in plans if not plan_is_deprecated(p)], records)
    if old:
        lines += ["# Deprecated tasks", "", "Kept so that their records can be reproduced; not comparable "
                  "with the current tasks.", ""]
    for board in old:
        lines += _md_task_section(board, figures)
    lines += _md_plan_tables([p for p in plans if plan_is_deprecated(p)], records)
    if problems:
        lines += ["## Skipped records", ""] + [f"- {md_escape(p)}" for p in problems] + [""]
    return "\n".join(lines)


def plan_heading(plan) -> str:
    """The heading of a plan's tables: the paper's tables on the plan's tasks."""
    return "The paper's tables on " + ", ".join(plan.tasks)


def _md_plan_tables(plans: list, records: list[ResultRecord]) -> list[str]:
    from oostraj_bench.board.plan_tables import render_tables

    lines: list[str] = []
    for p in plans:
        if p.tables:
            lines += [f"## {plan_heading(p)}", "", "Mean ± standard deviation over seeds of each model's test figures.", ""]
            lines += render_tables(p, records)
    return lines
