"""Scores nobody can bend: every window counts, the data's identity covers its metadata, rows by
configuration, custom tasks, migration of published records, names that become paths."""

from __future__ import annotations

import copy
import dataclasses
import json
import pickle
from pathlib import Path

import numpy as np
import pytest

from conftest import synthetic_dataset
from oostraj_bench.cli import main
from oostraj_bench.infra.errors import DataError, ModelError, ScoringError, TaskError
from oostraj_bench.evaluation.harness import evaluate
from oostraj_bench.evaluation.task_data import load_task
from oostraj_bench.data.identity import data_digest, dataset_identity
from oostraj_bench.board.rows import group_rows
from oostraj_bench.board.markdown import render_markdown
from oostraj_bench.migrate import migrate_dataset, migrate_records
from oostraj_bench.evaluation.protocol import Prediction
from oostraj_bench.evaluation.results import dumps_record, read_record, read_records, write_record
from oostraj_bench.evaluation.scoring import score
from oostraj_bench.data.storage import TABLE_FILES, read_dataset, read_meta


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


class Flood:
    """A submitter's exploit: a huge box on the windows it would score badly on (chosen from
    the inputs alone), a constant box elsewhere."""

    def fit(self, train, val=None):
        pass

    def predict(self, inputs):
        B, T = inputs.target_sensor.shape[:2]
        den = np.full((B, T, 4), 100.0)
        fut = np.full((B, inputs.horizon, 4), 100.0)
        far = inputs.target_sensor[:, -1, 0] > np.median(inputs.target_sensor[:, -1, 0])
        den[far] = 1e200
        fut[far] = 1e200
        return Prediction(den, fut)


class Wide:
    """Boxes just inside the bound: 99 image sizes up and to the left."""

    def fit(self, train, val=None):
        pass

    def predict(self, inputs):
        B, T = inputs.target_sensor.shape[:2]
        W, H = inputs.image_size
        box = np.array([-99.0 * W, -99.0 * H, 10.0, 20.0])
        return Prediction(np.broadcast_to(box, (B, T, 4)).copy(), np.broadcast_to(box, (B, inputs.horizon, 4)).copy())


def test_flooding_windows_with_huge_boxes_is_refused_naming_a_window(tiny_task) -> None:
    with pytest.raises(ModelError, match=r"window \d+ \(.+\) has a box value beyond 100 image sizes"):
        evaluate(tiny_task, f"{__name__}:Flood", n_boot=20)
    rec = evaluate(tiny_task, f"{__name__}:Wide", n_boot=20)  # inside the bound: scored, every window
    B = len(tiny_task.test)
    assert rec.score.n_windows == B and rec.score.metrics["sum"].n_windows == B
    assert np.isfinite(rec.score.metrics["sum"].mean) and rec.score.metrics["sum"].mean > 1e5


def test_a_non_finite_metric_is_an_error_not_a_dropped_window(tiny_task) -> None:
    t = tiny_task.test
    B, T = len(t), t.inputs.target_sensor.shape[1]
    den = np.array(t.truth.box_obs, dtype=np.float64)
    fut = np.array(t.truth.box_future, dtype=np.float64)
    good = score(Prediction(den, fut), t.inputs, t.truth, n_boot=20)
    assert good.metrics["sum"].mean == pytest.approx(0.0, abs=1e-9)
    den[0, 0, 0] = 1e200  # squared: inf in float64 (the bootstrap used to drop such windows)
    with pytest.raises(ScoringError, match=f"metric mse_d is not finite for 1 of {B} windows"):
        score(Prediction(den, fut), t.inputs, t.truth, n_boot=20)
    assert T > 0


def _edit_meta(path: Path, fn) -> None:
    p = path / "dataset.json"
    raw = json.loads(p.read_text())
    fn(raw)
    p.write_text(json.dumps(raw))


@pytest.mark.parametrize("edit", [
    lambda m: m["splits"].update(train=m["splits"]["test"], test=m["splits"]["train"]),
    lambda m: m.update(name="synth-urban-static-v1"),
    lambda m: m["config"].setdefault("windows", {}).update(stride=7),
    lambda m: m.update(hz=20.0),
    lambda m: m["extra"].update(image_size=[640, 480]),
    lambda m: m.update(camera_mode="unknown"),
])
def test_metadata_outside_the_hash_is_refused(tmp_path: Path, edit) -> None:
    p = synthetic_dataset(tmp_path / "d")
    read_dataset(p)
    _edit_meta(p, edit)
    with pytest.raises(DataError, match="does not match the task-defining metadata"):
        read_dataset(p)


def test_version_and_descriptions_are_not_part_of_the_identity(tmp_path: Path) -> None:
    p = synthetic_dataset(tmp_path / "d")
    before = read_meta(p).content_hash
    _edit_meta(p, lambda m: m.update(created_with="oostraj-bench 9.9", source_version="other"))
    _edit_meta(p, lambda m: m["extra"].update(description="a note"))
    assert read_dataset(p).meta.content_hash == before


def test_identity_covers_name_and_data(tmp_path: Path) -> None:
    a = read_meta(synthetic_dataset(tmp_path / "a"))
    b = read_meta(synthetic_dataset(tmp_path / "b", noise_m=1.0))
    assert a.data_hash != b.data_hash and a.content_hash != b.content_hash
    renamed = dataclasses.replace(a, name="other-task")
    assert dataset_identity(a.data_hash, renamed) != a.content_hash
    # the identity is recomputable from the files alone
    blobs = [(tmp_path / "a" / f"{k}.parquet").read_bytes() for k in TABLE_FILES if (tmp_path / "a" / f"{k}.parquet").is_file()]
    assert dataset_identity(data_digest(blobs), a) == a.content_hash


def _legacy(path: Path) -> str:
    """Turn a dataset into one written before identity v2 (content_hash = Parquet digest)."""
    meta = read_meta(path)
    _edit_meta(path, lambda m: (m.update(content_hash=meta.data_hash), m.pop("data_hash")))
    return meta.data_hash


def _record(task_rec, **changes):
    return dataclasses.replace(task_rec, **changes)


def test_migration_rewrites_only_records_of_the_old_identity(tmp_path: Path, tiny_task) -> None:
    # one dataset, two names: the same Parquet bytes (as static-v1 and masked-v1 share)
    a = synthetic_dataset(tmp_path / "a")
    b = tmp_path / "b"
    import shutil

    shutil.copytree(a, b)
    _edit_meta(b, lambda m: m.update(name="synthetic-other"))
    written = read_meta(a).content_hash  # what writing the dataset today gives
    old = _legacy(a)
    assert _legacy(b) == old
    with pytest.raises(DataError, match="identity v1.*oostraj migrate"):
        read_dataset(a)
    rec = evaluate(tiny_task, "baselines.constant:SensorConstant", n_boot=10)
    res = tmp_path / "res"
    mine = write_record(res, _record(rec, task="synthetic-test", task_hash=old))
    other_task = write_record(res, _record(rec, task="synthetic-other", task_hash=old))
    other_hash = write_record(res, _record(rec, task="synthetic-test", task_hash="ab" * 32))
    untouched = {p: p.read_bytes() for p in (other_task, other_hash)}
    mig = migrate_dataset(a)
    assert mig.old == old and mig.rewrote_dataset and mig.new != old and mig.new == written
    assert read_dataset(a).meta.content_hash == mig.new
    moved = migrate_records(res, mig)
    assert [m[0] for m in moved] == [mine]
    assert not mine.exists() and moved[0][1].exists() and mig.new[:12] in moved[0][1].name
    new_rec = read_record(moved[0][1])
    assert new_rec.task_hash == mig.new
    assert dumps_record(dataclasses.replace(new_rec, task_hash=old)) == dumps_record(_record(rec, task="synthetic-test", task_hash=old))
    assert {p: p.read_bytes() for p in untouched} == untouched
    # idempotent: a second run changes nothing
    assert not migrate_dataset(a).rewrote_dataset and migrate_records(res, migrate_dataset(a)) == []
    # an edited dataset is not migrated
    _edit_meta(b, lambda m: m.update(content_hash="cd" * 32))
    with pytest.raises(DataError, match="matches neither"):
        migrate_dataset(b)


def test_migrate_command(tmp_path: Path, capsys) -> None:
    a = synthetic_dataset(tmp_path / "a")
    _legacy(a)
    code, out, err = run(capsys, "migrate", str(a), "--results", str(tmp_path / "none"))
    assert code == 2 and "results directory not found" in err
    (tmp_path / "res").mkdir()
    code, out, err = run(capsys, "migrate", str(a), "--results", str(tmp_path / "res"))
    assert code == 0, err
    assert "rewrote to identity v2" in out and "0 records" in out
    read_dataset(a)


def test_rows_by_config_tables_by_hash_and_file_names_by_hash(tmp_path: Path, tiny_task) -> None:
    rec = evaluate(tiny_task, "baselines.constant:SensorConstant", n_boot=10)
    res = tmp_path / "res"
    p1 = write_record(res, rec)
    p2 = write_record(res, _record(rec, config={"mode": "position"}))
    p3 = write_record(res, _record(rec, task_hash="ef" * 32))
    assert len({p1, p2, p3}) == 3  # another config or other data never overwrites a record
    boards = group_rows(read_records(res)[0])
    assert [(b.task, b.task_hash) for b in boards] == sorted([("tiny-test", rec.task_hash), ("tiny-test", "ef" * 32)])
    main_board = [b for b in boards if b.task_hash == rec.task_hash][0]
    assert len(main_board.rows) == 2 and all(len(r.records) == 1 for r in main_board.rows)
    assert len({r.label for r in main_board.rows}) == 2 and all("[config " in r.label for r in main_board.rows)
    md = render_markdown(read_records(res)[0])
    assert md.count("## tiny-test (data ") == 2 and "Seeds 2" not in md


def test_markdown_board_escapes_names(tmp_path: Path, tiny_task) -> None:
    rec = evaluate(tiny_task, "baselines.constant:SensorConstant", n_boot=10)
    md = render_markdown([_record(rec, name="a|b <script>alert(1)</script>")])
    row = [line for line in md.splitlines() if "alert" in line][0]
    assert "<script>" not in md and "a\\|b &lt;script&gt;" in row
    assert row.count(" | ") == md.splitlines()[md.splitlines().index(row) - 2].count(" | ")  # same cell count as the header


def test_a_record_with_a_non_numeric_metric_or_a_path_as_task_is_skipped(tmp_path: Path, tiny_task, capsys) -> None:
    rec = evaluate(tiny_task, "baselines.constant:SensorConstant", n_boot=10)
    res = tmp_path / "res"
    good = write_record(res, rec)
    raw = json.loads(good.read_text())
    bad = copy.deepcopy(raw)
    bad["score"]["metrics"]["sum"]["mean"] = "low"
    (res / "bad-metric.json").write_text(json.dumps(bad))
    evil = copy.deepcopy(raw)
    evil["task"] = "../../escaped"
    (res / "evil.json").write_text(json.dumps(evil))
    site = tmp_path / "site" / "board.md"
    code, out, err = run(capsys, "leaderboard", "--results", str(res), "--out", str(site))
    assert code == 0, err
    assert "bad-metric.json" in err and "score.metrics.sum" in err and "evil.json" in err and "task" in err
    assert not list(tmp_path.glob("escaped*")) and not (tmp_path.parent / "escaped-horizon.png").exists()
    assert (tmp_path / "site" / "tiny-test-horizon.png").is_file()


def test_names_from_data_files_must_be_slugs(tmp_path: Path, capsys, monkeypatch) -> None:
    p = synthetic_dataset(tmp_path / "d")
    _edit_meta(p, lambda m: m.update(name="../../x"))
    with pytest.raises(DataError, match="name: expected a task name"):
        read_meta(p)
    monkeypatch.setenv("OOSTRAJ_HOME", str(tmp_path / "home"))
    cfg = tmp_path / "evil.toml"
    cfg.write_text('[task]\nname = "../../../x"\nseed = 1\nn_scenes = 1\n')
    code, _, err = run(capsys, "generate", "--config", str(cfg))
    assert code == 2 and "task.name: expected a task name" in err
    assert not (tmp_path / "x").exists() and not (tmp_path / "home").exists()
    q = synthetic_dataset(tmp_path / "q")
    _edit_meta(q, lambda m: m["splits"].update(test=["../s0002"]))
    with pytest.raises(DataError, match="splits.test: expected a scene id"):
        read_meta(q)


def test_an_edited_copy_of_a_registered_config_is_not_the_official_task(tmp_path: Path, capsys, monkeypatch) -> None:
    from oostraj_bench.data.tasks import read_task_config
    from oostraj_bench.evaluation.catalogue import check_official, default_registry

    monkeypatch.setenv("OOSTRAJ_HOME", str(tmp_path / "home"))
    official = read_task_config(default_registry().get("synth-urban-static-mini"))
    check_official("synth-urban-static-mini", official, "x")  # the registered config itself is fine
    edited = copy.deepcopy(official)
    edited["task"]["n_scenes"] = 4
    f = tmp_path / "copy.json"
    f.write_text(json.dumps(edited))
    code, _, err = run(capsys, "generate", "--config", str(f), "--out", str(tmp_path / "out"))
    assert code == 2 and "a registered task, but its config" in err and not (tmp_path / "out").exists()
    with pytest.raises(TaskError, match="give it its own"):
        check_official("synth-urban-static-mini", edited, "copy.toml")


def test_a_dataset_claiming_a_registered_name_with_another_config_is_refused(tiny_dataset: Path, tmp_path: Path) -> None:
    import shutil

    d = tmp_path / "claim"
    shutil.copytree(tiny_dataset, d)
    from oostraj_bench.data.schema import DatasetMeta

    raw = json.loads((d / "dataset.json").read_text())
    raw["name"] = "synth-urban-static-mini"
    raw["content_hash"] = dataset_identity(raw["data_hash"], DatasetMeta(**raw))  # a careful forger rehashes
    (d / "dataset.json").write_text(json.dumps(raw))
    with pytest.raises(TaskError, match="a registered task, but its config"):
        load_task("synth-urban-static-mini", data=d, progress=False)
    with pytest.raises(TaskError, match="a registered task, but its config"):
        load_task(None, data=d, progress=False)


def test_evaluate_a_custom_task_by_its_data_alone(tmp_path: Path, tiny_dataset: Path, capsys) -> None:
    code, out, err = run(capsys, "evaluate", "--data", str(tiny_dataset), "--model", "baselines.constant:SensorConstant",
                         "--results", str(tmp_path / "res"), "--n-boot", "10", "--no-progress")
    assert code == 0, err
    rec = read_record(next((tmp_path / "res").glob("*.json")))
    assert rec.task == "tiny-test" and rec.task_hash == read_meta(tiny_dataset).content_hash
    assert f"{rec.score.metrics['sum'].n_windows} test windows scored" in out
    code, _, err = run(capsys, "evaluate", "--model", "baselines.constant:SensorConstant")
    assert code == 2 and "give --task TASK, or --data DIR" in err


def test_restricted_unpickler_refuses_allocation_bombs(tmp_path: Path) -> None:
    from oostraj_bench.infra.safe_pickle import load_restricted

    class Bomb:
        def __init__(self, fn, args):
            self.fn, self.args = fn, args

        def __reduce__(self):
            return self.fn, self.args

    for fn, args, msg in ((bytearray, (2 ** 42,), "bytearray"), (bytes, (2 ** 42,), "bytes"),
                          (np.ndarray, ((2 ** 38,),), "numpy.ndarray"), (range, (2 ** 42,), "range")):
        f = tmp_path / "bomb.pkl"
        f.write_bytes(pickle.dumps(Bomb(fn, args)))
        with pytest.raises(DataError, match=msg):
            load_restricted(f)
    ok = {"x": [np.arange(6.0).reshape(2, 3)], "b": b"ab", "ba": bytearray(b"c"), "s": {1, 2}}
    for proto in (2, 4, 5):
        f = tmp_path / f"ok{proto}.pkl"
        f.write_bytes(pickle.dumps(ok, protocol=proto))
        back = load_restricted(f)
        np.testing.assert_array_equal(back["x"][0], ok["x"][0])
        assert back["b"] == b"ab" and back["ba"] == bytearray(b"c") and back["s"] == {1, 2}


def test_deprecated_tasks_are_marked_and_come_after_current_ones(tmp_path: Path, tiny_task) -> None:
    from oostraj_bench.board.site import render_html
    from oostraj_bench.evaluation.catalogue import default_registry

    rec = evaluate(tiny_task, "baselines.constant:SensorConstant", n_boot=10)
    recs = [_record(rec, task="synth-urban-static-v2"), _record(rec, task="synth-urban-static-v3")]
    md = render_markdown(recs)
    reason = default_registry().get("synth-urban-static-v2").deprecated
    assert reason and not default_registry().get("synth-urban-static-v3").deprecated
    assert md.index("## synth-urban-static-v3") < md.index("## synth-urban-static-v2")
    v1 = md[md.index("## synth-urban-static-v2"):]
    assert v1.splitlines()[2].startswith("**Deprecated**:") and "**Deprecated**" not in md[:md.index("## synth-urban-static-v2")]
    assert "<p class='deprecated'><b>Deprecated</b>" in render_html(recs)


def test_a_fixed_camera_task_is_declared_on_the_board(tiny_task) -> None:
    from oostraj_bench.board.task_info import FIXED_CAMERA_NOTE
    from oostraj_bench.board.site import render_html

    rec = evaluate(tiny_task, "baselines.constant:SensorConstant", n_boot=10)
    recs = [_record(rec, task="synth-urban-static-fixed-v3"), _record(rec, task="synth-urban-static-v3")]
    md = render_markdown(recs)
    fixed = md[md.index("## synth-urban-static-fixed-v3"):]
    assert f"**{FIXED_CAMERA_NOTE}**" in fixed and FIXED_CAMERA_NOTE not in md[md.index("## synth-urban-static-v3"):
                                                                               md.index("## synth-urban-static-fixed-v3")]
    assert "[synth-urban-static-fixed-v3](#synth-urban-static-fixed-v3) (fixed camera)" in md
    html = render_html(recs)
    assert html.count("<span class='tag'>fixed camera</span>") == 1 and html.count("<p class='fixed'>") == 1
