"""Evaluation plans tested directly: :func:`parse_plan` / :func:`load_plan` (every problem one
ConfigError naming its key) and :func:`run_plan` on a small hand-built dataset (each (model,
seed) evaluated once, resumable, and a record of other data never counts as done)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from oostraj_bench.data.storage import read_dataset, write_dataset
from oostraj_bench.evaluation import harness
from oostraj_bench.evaluation.plan import Plan, PlanModel, PlanTable, load_plan, parse_plan
from oostraj_bench.evaluation.results import read_record, read_records, record_filename, write_record
from oostraj_bench.evaluation.run_plan import run_plan
from oostraj_bench.infra.errors import ConfigError, TaskError

from conftest import synthetic_dataset

TASK = "synthetic-test"  # the name synthetic_dataset gives its dataset


def _model(name: str = "A", model: str = "a.b:C", **kw) -> dict:
    return {"name": name, "model": model, **kw}


def _raw(**kw) -> dict:
    raw = {"tasks": ["t"], "model": [_model()]}
    raw.update(kw)
    return raw


def _refused(raw: dict, match: str, where: str = "plan") -> str:
    with pytest.raises(ConfigError) as exc:
        parse_plan(raw, where)
    msg = str(exc.value)
    assert "\n" not in msg and match in msg, msg
    return msg


# --- parsing --------------------------------------------------------------------------------------


def test_a_minimal_plan_gets_the_defaults() -> None:
    plan = parse_plan({"tasks": ["t"], "model": [_model()]})
    assert plan == Plan(("t",), (0,), (PlanModel("A", "a.b:C", {}, None),), ())
    assert plan.seeds_of(plan.model("A")) == (0,)


def test_a_full_plan_is_parsed_into_its_entries_and_tables() -> None:
    plan = parse_plan({
        "tasks": ["t1", "t2"], "seeds": [2, 0, 1],
        "model": [_model("A", "pkg.m:A", config={"k": 1, "nested": {"x": [1, 2]}}),
                  _model("B", "pkg.m:B", seeds=[7])],
        "table": [{"id": "table1", "title": "Table 1", "rows": ["B", "A"], "note": "a note", "references": ["Ref"]},
                  {"id": "table2", "title": "Table 2", "rows": []}],
    })
    assert plan.tasks == ("t1", "t2") and plan.seeds == (2, 0, 1)  # order kept
    assert plan.models == (PlanModel("A", "pkg.m:A", {"k": 1, "nested": {"x": [1, 2]}}, None),
                           PlanModel("B", "pkg.m:B", {}, (7,)))
    assert plan.tables == (PlanTable("table1", "Table 1", ("B", "A"), "a note", ("Ref",)),
                           PlanTable("table2", "Table 2", (), "", ()))
    assert plan.model("B").model == "pkg.m:B"
    assert plan.seeds_of(plan.model("A")) == (2, 0, 1) and plan.seeds_of(plan.model("B")) == (7,)


@pytest.mark.parametrize("raw,match", [
    (_raw(tabel=[]), "plan: unknown key 'tabel' (expected ['model', 'seeds', 'table', 'tasks'])"),
    ({"model": [_model()]}, "plan: missing key 'tasks'"),
    ({"tasks": ["t"]}, "plan: missing key 'model'"),
    (_raw(tasks=[]), "plan: tasks: expected a non-empty list of task ids"),
    (_raw(tasks="t"), "plan: tasks: expected a non-empty list of task ids"),
    (_raw(tasks=["t", 3]), "plan: tasks: expected a non-empty list of task ids"),
    (_raw(model=[]), "plan: model: expected at least one [[model]] table"),
    (_raw(model=_model()), "plan: model: expected at least one [[model]] table"),  # [model], not [[model]]
    (_raw(model=["A"]), "plan: model[0]: expected a table"),
    (_raw(model=[_model(), _model("B", cfg={})]), "plan: model[1]: unknown key 'cfg'"),
    (_raw(model=[{"name": "A"}]), "plan: model[0]: missing key 'model'"),
    (_raw(model=[{"model": "a:B"}]), "plan: model[0]: missing key 'name'"),
    (_raw(model=[_model(config="vpp=linear")]), "plan: model[0]: config: expected a table"),
    (_raw(model=[_model(config=[1])]), "plan: model[0]: config: expected a table"),
    (_raw(model=[_model("A"), _model("B"), _model("A", "x:Y")]), "plan: model name 'A' appears twice"),
])
def test_a_bad_plan_is_one_error_naming_its_key(raw: dict, match: str) -> None:
    _refused(raw, match)


@pytest.mark.parametrize("seeds", [[], [0, 0], [-1], [1.0], ["1"], [False], 3, None])
def test_bad_seeds_are_refused_naming_where(seeds) -> None:
    _refused(_raw(seeds=seeds), "plan: seeds: expected a list of distinct integers in")
    _refused(_raw(model=[_model(), _model("B", seeds=seeds)]),
             "plan: model[1]: seeds: expected a list of distinct integers in")


@pytest.mark.parametrize("table,match", [
    ({"id": "t1", "title": "T", "rows": ["A", "Z"]}, "plan: table[0]: rows: 'Z' is not a model of the plan"),
    ({"title": "T", "rows": ["A"]}, "plan: table[0]: missing key 'id'"),
    ({"id": "t1", "rows": ["A"]}, "plan: table[0]: missing key 'title'"),
    ({"id": "t1", "title": "T"}, "plan: table[0]: missing key 'rows'"),
    ({"id": "t1", "title": "T", "rows": ["A"], "colour": "red"}, "plan: table[0]: unknown key 'colour'"),
    ({"id": "t1", "title": "T", "rows": ["A"], "references": "Ref"}, "references: expected a list of record names"),
    ({"id": "t1", "title": "T", "rows": ["A"], "references": ["R", 1]}, "references: expected a list of record names"),
    ({"id": "t1", "title": "T", "rows": 5}, "plan: table[0]: rows: expected a list of model names"),
    ({"id": "t1", "title": "T", "rows": "A"}, "plan: table[0]: rows: expected a list of model names"),
    ({"id": "t1", "title": "T", "rows": ["A", "A"]}, "plan: table[0]: rows: a model appears twice"),
    ({"id": 1, "title": "T", "rows": ["A"]}, "plan: table[0]: id: expected a non-empty string"),
])
def test_a_bad_table_is_one_error_naming_it(table: dict, match: str) -> None:
    good = {"id": "t0", "title": "T0", "rows": ["A"]}
    msg = _refused(_raw(table=[good, table]), match.replace("table[0]", "table[1]"))
    assert "table[1]" in msg


def test_tables_must_be_a_list_of_tables_and_names_strings() -> None:
    _refused(_raw(table={"id": "t", "title": "T", "rows": ["A"]}), "plan: table: expected [[table]] entries")
    _refused(_raw(table=[5]), "plan: table[0]: expected a table")
    _refused(_raw(model=[_model(name=1)]), "plan: model[0]: name: expected a non-empty string, got 1")
    _refused(_raw(tasks=["t", "t"]), "plan: tasks: a task appears twice")
    same = {"id": "t0", "title": "T", "rows": ["A"]}
    _refused(_raw(table=[same, dict(same)]), "plan: table ids: 't0' appears twice")


def test_the_long_spelling_of_a_baseline_is_recorded_short_so_tables_find_its_records() -> None:
    plan = parse_plan(_raw(model=[_model(model="oostraj_bench.baselines.constant:MeanBox")]))
    assert plan.models[0].model == "baselines.constant:MeanBox"


def test_a_table_row_must_name_a_model_entry_not_a_reference() -> None:
    # a name given only as a reference is not a model of the plan
    _refused(_raw(table=[{"id": "t", "title": "T", "rows": ["Ref"], "references": ["Ref"]}]),
             "rows: 'Ref' is not a model of the plan")


def test_errors_name_the_plan_they_come_from() -> None:
    _refused(_raw(model=[{"name": "A"}]), "my-plan.toml: model[0]: missing key 'model'", where="my-plan.toml")


PLAN_TOML = """\
tasks = ["t1"]
seeds = [0, 1]

[[model]]
name = "Learned"
model = "baselines.learned:OOSTraj"
config = { vpp = "linear", epochs = 2 }

[[model]]
name = "Floor"
model = "baselines.constant:MeanBox"
seeds = [0]

[[table]]
id = "table1"
title = "Table 1: comparison"
rows = ["Learned", "Floor"]
references = ["CalibratedPinhole"]
"""


def test_load_plan_reads_toml(tmp_path: Path) -> None:
    f = tmp_path / "plan.toml"
    f.write_text(PLAN_TOML)
    plan = load_plan(f)
    assert plan.tasks == ("t1",) and plan.seeds == (0, 1)
    assert plan.models == (PlanModel("Learned", "baselines.learned:OOSTraj", {"vpp": "linear", "epochs": 2}, None),
                           PlanModel("Floor", "baselines.constant:MeanBox", {}, (0,)))
    assert plan.tables == (PlanTable("table1", "Table 1: comparison", ("Learned", "Floor"), "",
                                     ("CalibratedPinhole",)),)
    assert load_plan(str(f)) == plan


def test_load_plan_reads_json_too(tmp_path: Path) -> None:
    f = tmp_path / "plan.json"
    f.write_text(json.dumps({"tasks": ["t"], "model": [_model()]}))
    assert load_plan(f) == parse_plan({"tasks": ["t"], "model": [_model()]})


def test_load_plan_errors_name_the_file(tmp_path: Path) -> None:
    f = tmp_path / "plan.toml"
    f.write_text(PLAN_TOML.replace('rows = ["Learned", "Floor"]', 'rows = ["Learned", "Flor"]'))
    with pytest.raises(ConfigError, match=r"plan\.toml: table\[0\]: rows: 'Flor' is not a model of the plan") as exc:
        load_plan(f)
    assert str(exc.value).startswith(str(f))
    f.write_text('tasks = ["t"]\n[[model]]\nname = "A"\n')
    with pytest.raises(ConfigError, match=r"plan\.toml: model\[0\]: missing key 'model'"):
        load_plan(f)
    f.write_text("tasks = [\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_plan(f)
    with pytest.raises(ConfigError, match="config file not found"):
        load_plan(tmp_path / "missing.toml")


# --- running --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A hand-built dataset of task ``synthetic-test`` with short windows (seconds to evaluate)."""
    root = tmp_path_factory.mktemp("plan")
    ds = read_dataset(synthetic_dataset(root / "raw", n_scenes=3, n_frames=60, noise_m=0.5))
    ds.meta = dataclasses.replace(ds.meta, config={"task": {"name": TASK, "seed": 0},
                                                   "windows": {"t_obs": 20, "t_pred": 10, "stride": 10,
                                                               "max_context": 3, "min_context": 2}})
    write_dataset(root / "data", ds)
    return root / "data"


@pytest.fixture()
def calls(monkeypatch: pytest.MonkeyPatch) -> list[tuple[str, str, int]]:
    """Every harness.evaluate call run_plan makes: (name, model, seed); the real evaluation runs."""
    seen: list[tuple[str, str, int]] = []
    real = harness.evaluate

    def counting(task, model_spec, config=None, seed=0, name=None, **kw):
        seen.append((name, model_spec, seed))
        return real(task, model_spec, config, seed=seed, name=name, **kw)

    monkeypatch.setattr(harness, "evaluate", counting)
    return seen


PLAN = parse_plan({"tasks": [TASK], "seeds": [0, 1],
                   "model": [_model("Floor", "baselines.constant:MeanBox", seeds=[5]),
                             _model("Sensor", "baselines.constant:SensorConstant", config={"mode": "position"})]})


def _run(plan: Plan, results: Path, data: Path, log=None, **kw) -> int:
    return run_plan(plan, results, {TASK: str(data)}, progress=False, n_boot=10,
                    log=log or (lambda *_: None), **kw)


def test_each_model_and_seed_is_evaluated_once_and_a_rerun_does_nothing(data: Path, tmp_path: Path, calls) -> None:
    res = tmp_path / "res"
    lines: list[str] = []
    assert _run(PLAN, res, data, log=lines.append) == 3
    assert sorted(calls) == [("Floor", "baselines.constant:MeanBox", 5),
                             ("Sensor", "baselines.constant:SensorConstant", 0),
                             ("Sensor", "baselines.constant:SensorConstant", 1)]
    recs, bad = read_records(res)
    assert not bad and sorted((r.name, r.seed) for r in recs) == [("Floor", 5), ("Sensor", 0), ("Sensor", 1)]
    content_hash = read_dataset(data).meta.content_hash
    assert {r.task for r in recs} == {TASK} and {r.task_hash for r in recs} == {content_hash}
    assert [r.config for r in recs if r.name == "Sensor"] == [{"mode": "position"}] * 2
    assert len(lines) == 3 and all(ln.startswith(f"{TASK} ") and "SUM" in ln and str(res) in ln for ln in lines)
    assert any(ln.startswith(f"{TASK} Floor seed 5:") for ln in lines)
    files = sorted(p.name for p in res.iterdir())
    # resumable: a second run evaluates nothing and leaves the records as they are
    calls.clear()
    lines.clear()
    assert _run(PLAN, res, data, log=lines.append) == 0
    assert calls == [] and lines == [f"{TASK}: 3 of 3 entries already have records"]
    assert sorted(p.name for p in res.iterdir()) == files   # no claim left behind either


def test_a_stopped_run_resumes_with_what_is_missing(data: Path, tmp_path: Path, calls) -> None:
    res = tmp_path / "res"
    assert _run(PLAN, res, data, only={"Floor"}) == 1
    assert calls == [("Floor", "baselines.constant:MeanBox", 5)]
    calls.clear()
    assert _run(PLAN, res, data) == 2  # only the Sensor seeds are left
    assert sorted(calls) == [("Sensor", "baselines.constant:SensorConstant", 0),
                             ("Sensor", "baselines.constant:SensorConstant", 1)]
    # a lost record is evaluated again, and only it
    rec = next(r for r in read_records(res)[0] if r.name == "Sensor" and r.seed == 1)
    (res / rec.filename()).unlink()
    calls.clear()
    assert _run(PLAN, res, data) == 1 and calls == [("Sensor", "baselines.constant:SensorConstant", 1)]


def test_a_record_for_other_data_does_not_count_as_done(data: Path, tmp_path: Path, calls) -> None:
    res = tmp_path / "res"
    floor = parse_plan({"tasks": [TASK], "model": [_model("Floor", "baselines.constant:MeanBox")]})
    assert _run(floor, res, data) == 1
    (path,) = res.iterdir()
    rec = read_record(path)
    h = rec.task_hash
    # the same record for other data (another hash) lies beside it under its own name...
    other = dataclasses.replace(rec, task_hash="0" * 64 if h != "0" * 64 else "1" * 64)
    alone = tmp_path / "alone"
    write_record(alone, other)
    assert other.filename() != path.name
    calls.clear()
    assert _run(floor, alone, data) == 1 and calls == [("Floor", "baselines.constant:MeanBox", 0)]
    assert {r.task_hash for r in read_records(alone)[0]} == {h, other.task_hash}
    # ... and one whose hash differs past the 12 digits the file name keeps, at this record's very path, is redone
    late = h[:12] + ("0" if h[12] != "0" else "1") + h[13:]
    assert record_filename(TASK, "Floor", "baselines.constant:MeanBox", {}, 0, late) == path.name
    raw = json.loads(path.read_text())
    raw["task_hash"] = late
    path.write_text(json.dumps(raw))
    calls.clear()
    assert _run(floor, res, data) == 1 and len(calls) == 1
    assert read_record(path).task_hash == h


def test_a_corrupt_record_is_evaluated_again(data: Path, tmp_path: Path, calls) -> None:
    res = tmp_path / "res"
    floor = parse_plan({"tasks": [TASK], "model": [_model("Floor", "baselines.constant:MeanBox")]})
    assert _run(floor, res, data) == 1
    (path,) = res.iterdir()
    path.write_text("{truncated")
    calls.clear()
    assert _run(floor, res, data) == 1 and len(calls) == 1
    assert read_record(path).name == "Floor"


def test_the_same_model_under_two_names_or_configs_gets_two_records(data: Path, tmp_path: Path, calls) -> None:
    plan = parse_plan({"tasks": [TASK], "model": [
        _model("Pos", "baselines.constant:SensorConstant", config={"mode": "position"}),
        _model("Vel", "baselines.constant:SensorConstant", config={"mode": "velocity"})]})
    res = tmp_path / "res"
    assert _run(plan, res, data) == 2
    recs, _ = read_records(res)
    assert sorted((r.name, r.config["mode"]) for r in recs) == [("Pos", "position"), ("Vel", "velocity")]


def test_unknown_data_models_and_tasks_are_refused_before_anything_runs(data: Path, tmp_path: Path, calls) -> None:
    res = tmp_path / "res"
    with pytest.raises(ConfigError, match=r"--data other-task=\.\.\.: not a task of the plan"):
        run_plan(PLAN, res, {"other-task": str(data)}, progress=False, log=lambda *_: None)
    with pytest.raises(ConfigError, match="--only 'Nobody': not a model of the plan"):
        _run(PLAN, res, data, only={"Floor", "Nobody"})
    with pytest.raises(ConfigError, match="--tasks 'other-task': not a task of the plan"):
        _run(PLAN, res, data, tasks={"other-task"})
    assert calls == [] and not res.exists()


def test_a_dataset_of_another_task_is_refused(data: Path, tmp_path: Path) -> None:
    plan = parse_plan({"tasks": ["another-task"], "model": [_model("Floor", "baselines.constant:MeanBox")]})
    with pytest.raises(TaskError, match=f"dataset is for task {TASK!r}, not 'another-task'"):
        run_plan(plan, tmp_path / "res", {"another-task": str(data)}, progress=False, log=lambda *_: None)
