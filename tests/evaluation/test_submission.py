"""Predictions-file submissions: export the inputs, score a file, refuse every malformed one."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from oostraj_bench.baselines.constant import SensorConstant
from oostraj_bench.cli import main
from oostraj_bench.evaluation.harness import evaluate
from oostraj_bench.evaluation.task_data import load_task
from oostraj_bench.evaluation.results import read_record


@pytest.fixture(scope="module")
def task(tiny_dataset: Path):
    return load_task("tiny-test", data=tiny_dataset, progress=False)


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def _write_npz(path: Path, task, pred, order=None, **override) -> Path:
    ids = task.test.inputs.window_id.astype(str)
    order = np.arange(len(ids)) if order is None else order
    arrays = {"task_hash": np.array(task.dataset.meta.content_hash), "window_id": ids[order],
              "denoised_box": pred.denoised_box[order], "future_box": pred.future_box[order]}
    arrays.update(override)
    np.savez(path, **{k: v for k, v in arrays.items() if v is not None})
    return path


def test_export_inputs_has_no_truth(task, tiny_dataset: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "inputs.npz"
    code, msg, err = run(capsys, "export-inputs", "--task", "tiny-test", "--data", str(tiny_dataset),
                         "--out", str(out), "--no-progress")
    assert code == 0, err
    with np.load(out, allow_pickle=False) as z:
        keys = set(z.files)
        assert str(z["task_hash"]) == task.dataset.meta.content_hash
        assert len(z["window_id"]) == len(task.test)
        np.testing.assert_array_equal(z["target_sensor"], task.test.inputs.target_sensor)
    assert not keys & {"box_obs", "box_future", "world_obs", "world_future", "camera_P", "reason", "noise_rms"}


def test_a_shuffled_npz_and_a_parquet_file_score_like_the_harness(task, tiny_dataset: Path, tmp_path: Path, capsys) -> None:
    pred = SensorConstant().predict(task.test.inputs)
    ref = evaluate(task, "baselines.constant:SensorConstant", seed=0, n_boot=50)
    ref.score.metrics.pop("world_ade_d")  # the file carries no denoised world track
    order = np.random.default_rng(0).permutation(len(task.test))
    f = _write_npz(tmp_path / "mine.npz", task, pred, order)
    code, out, err = run(capsys, "score", "--task", "tiny-test", "--data", str(tiny_dataset),
                         "--predictions", str(f), "--results", str(tmp_path / "r"), "--n-boot", "50", "--no-progress")
    assert code == 0, err
    rec = read_record(next((tmp_path / "r").glob("*.json")))
    assert rec.name == "mine" and rec.model == "predictions-file" and rec.task_hash == task.dataset.meta.content_hash
    assert rec.score.metrics == ref.score.metrics
    ids = task.test.inputs.window_id.astype(str)
    B = len(ids)
    table = pa.table({"window_id": ids, "denoised_box": pa.array(list(pred.denoised_box.reshape(B, -1))),
                      "future_box": pa.array(list(pred.future_box.reshape(B, -1)))})
    table = table.replace_schema_metadata({"task_hash": task.dataset.meta.content_hash})
    pq.write_table(table, tmp_path / "mine.parquet")
    code, _, err = run(capsys, "score", "--task", "tiny-test", "--data", str(tiny_dataset),
                       "--predictions", str(tmp_path / "mine.parquet"), "--results", str(tmp_path / "r2"),
                       "--n-boot", "50", "--no-progress")
    assert code == 0, err
    assert read_record(next((tmp_path / "r2").glob("*.json"))).score.metrics == ref.score.metrics


def test_malformed_prediction_files_are_refused_one_line_each(task, tiny_dataset: Path, tmp_path: Path, capsys) -> None:
    pred = SensorConstant().predict(task.test.inputs)
    B = len(task.test)
    ids = task.test.inputs.window_id.astype(str)
    nan = pred.future_box.copy()
    nan[1, 3, 2] = np.inf
    cases = {
        "missing": (dict(order=np.arange(1, B)), "1 windows missing"),
        "duplicate": (dict(order=np.r_[np.arange(B), 0]), "appears 2 times"),
        "unknown": (dict(window_id=np.r_[ids[:-1], ["s9999:0:ghost"]]), "'s9999:0:ghost' is not a window"),
        "hash": (dict(task_hash=np.array("0" * 64)), "predictions are for data"),
        "shape": (dict(future_box=pred.future_box[:, :-1]), "prediction.future_box: expected shape"),
        "nan": (dict(future_box=nan), "non-finite values (first in window 1)"),
        "extra": (dict(secret=np.zeros(3)), "unexpected array 'secret'"),
    }
    for name, (kw, match) in cases.items():
        order = kw.pop("order", None)
        f = tmp_path / f"{name}.npz"
        if name == "extra":
            _write_npz(f, task, pred, order)
            with np.load(f) as z:
                arrays = dict(z)
            np.savez(f, **arrays, **kw)
        else:
            _write_npz(f, task, pred, order, **kw)
        code, _, err = run(capsys, "score", "--task", "tiny-test", "--data", str(tiny_dataset),
                           "--predictions", str(f), "--results", str(tmp_path / "r"), "--no-progress")
        assert code == 2 and match in err and err.count("\n") == 1, (name, err)
    bad = tmp_path / "truncated.npz"
    bad.write_bytes((tmp_path / "nan.npz").read_bytes()[:100])
    code, _, err = run(capsys, "score", "--task", "tiny-test", "--data", str(tiny_dataset),
                       "--predictions", str(bad), "--no-progress")
    assert code == 2 and "not a readable .npz file" in err
    pickled = tmp_path / "pickled.npz"
    np.savez(pickled, task_hash=np.array(task.dataset.meta.content_hash), window_id=np.array(list(ids), dtype=object),
             denoised_box=pred.denoised_box, future_box=pred.future_box)
    code, _, err = run(capsys, "score", "--task", "tiny-test", "--data", str(tiny_dataset),
                       "--predictions", str(pickled), "--no-progress")
    assert code == 2 and "holds Python objects (pickled)" in err and err.count("\n") == 1
    # issue 22: a text file named .npz was "pickled (object) data"
    text = tmp_path / "notes.npz"
    text.write_text("window_id,box\n")
    code, _, err = run(capsys, "score", "--task", "tiny-test", "--data", str(tiny_dataset),
                       "--predictions", str(text), "--no-progress")
    assert code == 2 and "not a .npz file" in err and "begins with b'wind'" in err and "pickle" not in err, err
    assert not (tmp_path / "r").exists() or not list((tmp_path / "r").glob("*.json"))
