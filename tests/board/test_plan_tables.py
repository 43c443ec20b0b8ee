"""A plan's tables (:mod:`oostraj_bench.board.plan_tables`) tested directly on hand-written
records: each row's cell is the mean +- sd over the seeds of that entry's records (its name,
model and config, on the task's data), a row without records shows n/a, references are shown
after the rows, and records of different data never share a block."""

from __future__ import annotations

import pytest

from oostraj_bench.board.plan_tables import TABLE_HEADER, TABLE_METRICS, TableBlock, render_tables, table_blocks
from oostraj_bench.evaluation.plan import parse_plan
from oostraj_bench.evaluation.results import ResultRecord
from oostraj_bench.evaluation.scores import Score

HASH = "ab" * 32
NA = ["n/a"] * len(TABLE_METRICS)


def _rec(name: str, seed: int, sum_: float, mse_d: float | None = None, mse_p: float | None = None,
         ade_p: float | None = None, task: str = "t1", model: str | None = None, config: dict | None = None,
         task_hash: str = HASH, reference: bool = False) -> ResultRecord:
    """A record of ``name`` on ``task`` whose headline means are the given numbers (absent: not scored)."""
    metrics = {}
    for key, v in (("sum", sum_), ("mse_d", mse_d), ("mse_p", mse_p), ("ade_p", ade_p)):
        if v is not None:
            metrics[key] = {"mean": v, "lo": v - 1, "hi": v + 1, "n_windows": 30, "n_scenes": 3}
    score = Score.from_dict({"n_windows": 30, "n_scenes": 3, "metrics": metrics})
    return ResultRecord(task=task, task_hash=task_hash, model=model or f"pkg.models:{name}", name=name,
                        config=dict(config or {}), seed=seed, score=score, timing={}, peak_rss_mb=1.0,
                        n_windows={"test": 30}, package_version="0", git_commit="x", date="2024-01-01",
                        reference=reference)


def _plan(tasks=("t1",), rows=("A", "B"), references=(), note="", models=None, tables=None):
    models = models or [{"name": n, "model": f"pkg.models:{n}"} for n in ("A", "B", "C")]
    tables = tables or [{"id": "table1", "title": "Table 1", "rows": list(rows), "note": note,
                         "references": list(references)}]
    return parse_plan({"tasks": list(tasks), "seeds": [0, 1, 2], "model": models, "table": tables})


def _rows(block: TableBlock, task: str | None = None) -> dict[str, tuple[list[str], bool]]:
    label, rows = block.tasks[0] if task is None else next(t for t in block.tasks if t[0] == task)
    return {name: (cells, ref) for name, cells, ref in rows}


def test_the_header_is_the_model_the_metrics_and_the_seeds() -> None:
    assert TABLE_HEADER == ("Model", "SUM [95% CI]", "MSE-D", "MSE-P", "ADE-P px", "seeds")
    assert [k for k, _ in TABLE_METRICS] == ["sum", "mse_d", "mse_p", "ade_p"]


def test_a_cell_is_the_mean_over_seeds_and_sum_keeps_the_boards_interval() -> None:
    """Issue 26, item 4: one interval convention. Without per-scene sums three seeds give SUM no
    interval (the spread of three seeds is not one: it used to read "12.0 ± 1.6"); the other
    metrics are means."""
    recs = [_rec("A", 0, 10.0, 0.1, 3.0, 20.0), _rec("A", 1, 12.0, 0.3, 5.0, 30.0), _rec("A", 2, 14.0, 0.2, 4.0, 40.0)]
    (block,) = table_blocks(_plan(rows=["A"]), recs)
    assert block.title == "Table 1" and block.note == "" and [t for t, _ in block.tasks] == ["t1"]
    cells, tag = _rows(block)["A"]
    assert tag == "" and cells == ["12.0", "0.200", "4.00", "30.0", "3"] and block.best == {"t1": "A"}
    # one seed: its scene-bootstrap interval, each bound in three significant digits
    (block,) = table_blocks(_plan(rows=["A"]), [_rec("A", 0, 99.5)])
    assert _rows(block)["A"][0][0] == "99.5 [98.5, 100]"


def test_one_seed_is_shown_without_a_spread_and_a_row_without_records_is_na() -> None:
    (block,) = table_blocks(_plan(rows=["A", "B", "C"]), [_rec("B", 0, 7.25, 0.5, 1.0)])
    rows = _rows(block)
    assert list(rows) == ["A", "B", "C"]  # the table's order, every row shown
    assert rows["B"] == (["7.25 [6.25, 8.25]", "0.500", "1.00", "n/a", "1"], "")  # ade_p was not scored: n/a
    assert rows["A"] == (NA + ["0"], "") and rows["C"] == (NA + ["0"], "")


def test_a_metric_scored_by_some_seeds_only_is_averaged_over_those() -> None:
    recs = [_rec("A", 0, 2.0, ade_p=10.0), _rec("A", 1, 4.0), _rec("A", 2, 6.0, ade_p=20.0)]
    cells, _ = _rows(table_blocks(_plan(rows=["A"]), recs)[0])["A"]
    assert cells[0] == "4.00" and cells[3] == "15.0" and cells[-1] == "3"


def test_only_the_records_of_the_entry_count() -> None:
    plan = _plan(rows=["A"], models=[{"name": "A", "model": "pkg.models:A", "config": {"k": 1}}])
    recs = [_rec("A", 0, 10.0, config={"k": 1}), _rec("A", 1, 20.0, config={"k": 1}),
            _rec("A", 2, 1000.0, config={"k": 2}),               # another config
            _rec("A", 3, 2000.0, config={"k": 1}, model="other.pkg:A"),  # another model under the name
            _rec("A", 4, 3000.0, config={"k": 1}, task="t9"),    # another task (not in the plan)
            _rec("B", 0, 4000.0, config={"k": 1})]               # another name
    blocks = table_blocks(plan, recs)
    assert [t for t, _ in blocks[0].tasks] == ["t1"]
    assert _rows(blocks[0])["A"] == (["15.0", "n/a", "n/a", "n/a", "2"], "")


def test_references_are_shown_after_the_rows_when_they_have_records() -> None:
    recs = [_rec("A", 0, 10.0), _rec("Ref", 0, 30.0, 2.0, reference=True, model="ref.pkg:Oracle"),
            _rec("Ref", 1, 34.0, 4.0, reference=True, model="ref.pkg:Oracle"), _rec("Geo", 0, 50.0, model="g:H")]
    (block,) = table_blocks(_plan(rows=["A"], references=["Ref", "Geo", "Missing"]), recs)
    (label, rows), = block.tasks
    assert [(n, r) for n, _, r in rows] == [("A", ""), ("Ref", "reference"), ("Geo", "for comparison")]  # "Missing": no row
    assert rows[1][1] == ["32.0", "3.00", "n/a", "n/a", "2"]
    assert rows[2][1] == ["50.0 [49.0, 51.0]", "n/a", "n/a", "n/a", "1"]


def test_records_of_other_data_get_a_block_of_their_own() -> None:
    h1, h2 = "11" * 32, "22" * 32
    recs = [_rec("A", 0, 10.0, task_hash=h2), _rec("A", 1, 20.0, task_hash=h2), _rec("A", 0, 100.0, task_hash=h1),
            _rec("Ref", 0, 5.0, task_hash=h1)]
    (block,) = table_blocks(_plan(rows=["A", "B"], references=["Ref"]), recs)
    assert [t for t, _ in block.tasks] == [f"t1 (data {h1[:12]})", f"t1 (data {h2[:12]})"]  # sorted by hash
    first, second = _rows(block, f"t1 (data {h1[:12]})"), _rows(block, f"t1 (data {h2[:12]})")
    assert first["A"][0][0] == "100 [99.0, 101]" and first["A"][0][-1] == "1"
    assert first["Ref"] == (["5.00 [4.00, 6.00]"] + NA[1:] + ["1"], "for comparison")
    assert second["A"][0][0] == "15.0" and "Ref" not in second
    assert first["B"][0] == second["B"][0] == NA + ["0"]


def test_every_task_and_table_of_the_plan_gets_a_block() -> None:
    tables = [{"id": "t1", "title": "First", "rows": ["A"], "note": "the note"},
              {"id": "t2", "title": "Second", "rows": ["C", "B"]}]
    recs = [_rec("A", 0, 1.5, task="task-b"), _rec("B", 0, 2.5, task="task-a"), _rec("C", 1, 3.5, task="task-b")]
    blocks = table_blocks(_plan(tasks=("task-b", "task-a", "task-c"), tables=tables), recs)
    assert [(b.title, b.note) for b in blocks] == [("First", "the note"), ("Second", "")]
    for b in blocks:
        assert [t for t, _ in b.tasks] == ["task-b", "task-a", "task-c"]  # the plan's order; no records: still shown
    assert _rows(blocks[0], "task-b")["A"][0][0] == "1.50 [0.500, 2.50]" and _rows(blocks[0], "task-a")["A"][0] == NA + ["0"]
    second = _rows(blocks[1], "task-b")
    assert list(second) == ["C", "B"] and second["C"][0][0] == "3.50 [2.50, 4.50]" and second["B"][0] == NA + ["0"]
    assert _rows(blocks[1], "task-a")["B"][0][0] == "2.50 [1.50, 3.50]"
    assert all(cells == NA + ["0"] for cells, _ in _rows(blocks[1], "task-c").values())


def test_a_plan_without_tables_renders_nothing() -> None:
    plan = parse_plan({"tasks": ["t1"], "model": [{"name": "A", "model": "pkg.models:A"}]})
    assert table_blocks(plan, [_rec("A", 0, 1.0)]) == [] and render_tables(plan, [_rec("A", 0, 1.0)]) == []


def test_render_tables_writes_a_markdown_table_per_task() -> None:
    recs = [_rec("A", 0, 10.0, 0.5, 2.0, 7.0), _rec("A", 1, 14.0, 0.7, 4.0, 9.0), _rec("Ref", 0, 20.0)]
    lines = render_tables(_plan(rows=["A", "B"], references=["Ref"], note="Mean ± sd over 3 seeds."), recs)
    assert lines == [
        "### Table 1", "",
        "Mean ± sd over 3 seeds.", "",
        "t1:", "",
        "| Model | SUM [95% CI] | MSE-D | MSE-P | ADE-P px | seeds |",
        "|---|---|---|---|---|---|",
        "| A | **12.0** | 0.600 | 3.00 | 8.00 | 2 |",
        "| B | n/a | n/a | n/a | n/a | 0 |",
        "| *Ref* (for comparison) | 20.0 [19.0, 21.0] | n/a | n/a | n/a | 1 |",
        "",
    ]


def test_rendered_names_are_escaped_for_markdown() -> None:
    models = [{"name": "A|B <i>", "model": "pkg.models:AB"}]
    plan = parse_plan({"tasks": ["t1"], "model": models,
                       "table": [{"id": "x", "title": "T", "rows": ["A|B <i>"], "references": ["R|ef"]}]})
    recs = [_rec("A|B <i>", 0, 1.0, model="pkg.models:AB"), _rec("R|ef", 0, 2.0)]
    lines = render_tables(plan, recs)
    assert "| A\\|B &lt;i&gt; | **1.00 [0, 2.00]** | n/a | n/a | n/a | 1 |" in lines
    assert "| *R\\|ef* (for comparison) | 2.00 [1.00, 3.00] | n/a | n/a | n/a | 1 |" in lines
    assert not any(ln.startswith("### ") and ln != "### T" for ln in lines)


