"""Every user error is one line ``oostraj: error: ...``, exit status 2, and nothing half-written:
models that raise, out-of-range numbers, malformed prediction files, unwritable outputs, and the
small things a user hits (plurals, the leaderboard's defaults, figure suffixes, inputs files)."""

from __future__ import annotations

import dataclasses
import os
import sys
import textwrap
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from conftest import synthetic_dataset
from oostraj_bench.evaluation.bootstrap import cluster_bootstrap
from oostraj_bench.cli import main
from oostraj_bench.infra.errors import ConfigError, DataError, ModelError
from oostraj_bench.evaluation.task_data import load_task
from oostraj_bench.evaluation.protocol import Prediction, call_model, validate_prediction
from oostraj_bench.data.storage import read_dataset, write_dataset
from oostraj_bench.evaluation.submission import export_inputs, load_inputs, read_predictions

TASK = "synthetic-test"

#: Short windows that fit the hand-built dataset's 60 frames.
WINDOWS = {"t_obs": 20, "t_pred": 10, "stride": 10, "max_context": 3, "min_context": 2}

#: Models that fail in each of the ways a submission can, imported by the CLI as module:Class.
MODELS = '''
import sys

import numpy as np

from oostraj_bench.evaluation.protocol import Prediction


class Ok:
    def fit(self, train, val=None):
        pass

    def predict(self, inputs):
        B, T = inputs.target_sensor.shape[:2]
        return Prediction(np.full((B, T, 4), 10.0), np.full((B, inputs.horizon, 4), 10.0))


class FitBoom(Ok):
    def fit(self, train, val=None):
        raise RuntimeError("fit failed\\nand a second line")


class PredictBoom(Ok):
    def predict(self, inputs):
        raise KeyError("no such thing")


class WritesInputs(Ok):
    def predict(self, inputs):
        inputs.target_sensor[0, 0, 0] = 1.0
        return super().predict(inputs)


class ExitInPredict(Ok):
    def predict(self, inputs):
        sys.exit(0)


class ExitInFit(Ok):
    def fit(self, train, val=None):
        raise SystemExit(0)


class InitBoom(Ok):
    def __init__(self):
        raise ValueError("cannot start")


class SaveBoom(Ok):
    def save(self, directory):
        (directory / "half.bin").write_bytes(b"x")
        raise OSError("disk full")

    def load(self, directory):
        pass


class LoadBoom(Ok):
    def save(self, directory):
        (directory / "weights.bin").write_bytes(b"x")

    def load(self, directory):
        raise EOFError("truncated weights")
'''


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The hand-built dataset of conftest with a window spec that fits it (4 windows per split)."""
    root = tmp_path_factory.mktemp("errors")
    ds = read_dataset(synthetic_dataset(root / "raw"))
    ds.meta = dataclasses.replace(ds.meta, config={"task": {"name": TASK, "seed": 0}, "windows": dict(WINDOWS)})
    write_dataset(root / "data", ds)
    return root / "data"


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory):
    """A directory on sys.path with the failing models (``errcase_models``), a module with a syntax
    error (``errcase_syntax``) and one that raises at import (``errcase_raises``)."""
    d = tmp_path_factory.mktemp("models")
    (d / "errcase_models.py").write_text(textwrap.dedent(MODELS))
    (d / "errcase_syntax.py").write_text("class M:\n    def fit(self, train val):\n        pass\n")
    (d / "errcase_raises.py").write_text("raise RuntimeError('no GPU here')\n")
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(d))
        yield d


@pytest.fixture(scope="module")
def task(data: Path):
    return load_task(TASK, data=data, progress=False)


@pytest.fixture()
def home(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("OOSTRAJ_HOME", str(tmp_path / "home"))
    return tmp_path


def run(capsys: pytest.CaptureFixture, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def one_line_error(code: int, err: str, match: str) -> None:
    """Exit status 2 and exactly one line on stderr, ``oostraj: error: ...``, containing ``match``."""
    assert code == 2, err
    assert err.startswith("oostraj: error: ") and err.count("\n") == 1, err
    assert match in err, err


def evaluate(capsys, data: Path, results: Path, model: str, *extra: str) -> tuple[int, str, str]:
    return run(capsys, "evaluate", "--task", TASK, "--data", str(data), "--model", model, "--results", str(results),
               "--n-boot", "20", "--no-progress", *extra)


def files_under(d: Path) -> list[str]:
    return sorted(str(p.relative_to(d)) for p in d.rglob("*"))


# --- 1. models that raise -------------------------------------------------------------------


@pytest.mark.parametrize("model,match", [
    ("errcase_syntax:M", "--model 'errcase_syntax:M': importing module 'errcase_syntax' raised SyntaxError: "),
    ("errcase_raises:M", "importing module 'errcase_raises' raised RuntimeError: no GPU here"),
    ("errcase_models:InitBoom", "errcase_models:InitBoom.__init__() raised ValueError: cannot start"),
    ("errcase_models:FitBoom", "errcase_models:FitBoom.fit() raised RuntimeError: fit failed"),
    ("errcase_models:PredictBoom", "errcase_models:PredictBoom.predict() raised KeyError: 'no such thing'"),
    ("errcase_models:WritesInputs",
     "errcase_models:WritesInputs.predict() raised ValueError: assignment destination is read-only"),
    ("errcase_models:ExitInPredict", "errcase_models:ExitInPredict.predict() raised SystemExit: 0"),
    ("errcase_models:ExitInFit", "errcase_models:ExitInFit.fit() raised SystemExit: 0"),
])
def test_a_model_that_raises_is_one_line_naming_model_method_and_exception(
        models, data: Path, tmp_path: Path, capsys, model: str, match: str) -> None:
    code, out, err = evaluate(capsys, data, tmp_path / "r", model)  # SystemExit would escape main() unfixed
    one_line_error(code, err, match)
    assert not (tmp_path / "r").exists() and out == ""


def test_train_with_a_failing_save_leaves_nothing(models, data: Path, tmp_path: Path, capsys) -> None:
    code, _, err = run(capsys, "train", "errcase_models:SaveBoom", "--task", TASK, "--data", str(data),
                       "--out", str(tmp_path / "ck"), "--no-progress")
    one_line_error(code, err, "errcase_models:SaveBoom.save() raised OSError: disk full")
    assert files_under(tmp_path) == []


def test_evaluate_from_a_checkpoint_whose_load_fails(models, data: Path, tmp_path: Path, capsys) -> None:
    code, _, err = run(capsys, "train", "errcase_models:LoadBoom", "--task", TASK, "--data", str(data),
                       "--out", str(tmp_path / "ck"), "--no-progress")
    assert code == 0, err
    code, _, err = run(capsys, "evaluate", "--task", TASK, "--data", str(data), "--checkpoint", str(tmp_path / "ck"),
                       "--results", str(tmp_path / "r"), "--no-progress")
    one_line_error(code, err, "errcase_models:LoadBoom.load() raised EOFError: truncated weights")
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("where", ["before", "after"])
def test_debug_prints_the_traceback_then_the_line(models, data: Path, tmp_path: Path, capsys, where: str) -> None:
    argv = ["evaluate", "--task", TASK, "--data", str(data), "--model", "errcase_models:FitBoom",
            "--results", str(tmp_path / "r"), "--no-progress"]
    code, _, err = run(capsys, *(["--debug", *argv] if where == "before" else [*argv, "--debug"]))
    assert code == 2
    assert "Traceback (most recent call last)" in err and 'raise RuntimeError("fit failed' in err
    assert "The above exception was the direct cause" in err  # the model's own exception is chained
    assert err.splitlines()[-1] == "oostraj: error: errcase_models:FitBoom.fit() raised RuntimeError: fit failed"


def test_call_model_lets_keyboard_interrupt_through() -> None:
    def interrupted():
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        call_model("m:M", "fit", interrupted)
    with pytest.raises(ModelError, match=r"^m:M.fit\(\) raised SystemExit: 3$"):
        call_model("m:M", "fit", sys.exit, 3)


# --- 2. numbers out of range ----------------------------------------------------------------


def _plan(tmp_path: Path, seeds: str = "[0]") -> Path:
    plan = tmp_path / "plan.toml"
    plan.write_text(f'tasks = ["{TASK}"]\nseeds = {seeds}\n\n[[model]]\nname = "Boom"\n'
                    'model = "errcase_models:FitBoom"\n')
    return plan


def _argv(cmd: str, data: Path, tmp_path: Path) -> list[str]:
    """A command line of ``cmd`` that would write under ``tmp_path/out`` (models fail in fit)."""
    res = ["--results", str(tmp_path / "out")]
    return {
        "evaluate": ["evaluate", "--task", TASK, "--data", str(data), "--model", "errcase_models:FitBoom", *res],
        "train": ["train", "errcase_models:FitBoom", "--task", TASK, "--data", str(data), "--out", str(tmp_path / "out")],
        "score": ["score", "--task", TASK, "--data", str(data), "--predictions", str(tmp_path / "none.npz"), *res],
        "oracle": ["oracle", "--task", TASK, "--data", str(data), *res],
        "export": ["export", "oostraj-pkl", str(data), "--out", str(tmp_path / "out.pkl")],
        "run-plan": ["run-plan", str(_plan(tmp_path)), "--data", f"{TASK}={data}", *res],
    }[cmd]


@pytest.mark.parametrize("cmd", ["evaluate", "train", "score", "oracle", "export"])
def test_a_negative_seed_is_refused_before_any_work(models, data: Path, tmp_path: Path, capsys, cmd: str) -> None:
    for seed in ("-1", str(2**32), str(2**63)):   # issue 22: 2**63 was accepted, then failed in a fit
        code, _, err = run(capsys, *_argv(cmd, data, tmp_path), "--seed", seed)
        one_line_error(code, err, f"--seed {seed}: expected an integer in [0, 4294967295]")
    assert [f for f in files_under(tmp_path) if f != "plan.toml"] == []


def test_negative_seeds_in_seeds_and_in_a_plan_are_refused(models, data: Path, tmp_path: Path, capsys) -> None:
    code, _, err = run(capsys, *_argv("evaluate", data, tmp_path), "--seeds", "0,-2")
    one_line_error(code, err, "--seeds '0,-2': seeds must be integers in [0, 4294967295]")
    code, _, err = run(capsys, "run-plan", str(_plan(tmp_path, "[0, -1]")), "--data", f"{TASK}={data}",
                       "--results", str(tmp_path / "out"))
    one_line_error(code, err, "plan.toml: seeds: expected a list of distinct integers in [0, 4294967295]")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("n_boot", ["0", "-5"])
@pytest.mark.parametrize("cmd", ["evaluate", "score", "oracle", "run-plan"])
def test_n_boot_below_one_is_refused(models, data: Path, tmp_path: Path, capsys, cmd: str, n_boot: str) -> None:
    code, _, err = run(capsys, *_argv(cmd, data, tmp_path), "--n-boot", n_boot)
    one_line_error(code, err, f"--n-boot {n_boot}: expected an integer >= 1")
    assert not (tmp_path / "out").exists()


def test_cluster_bootstrap_refuses_no_resample() -> None:
    with pytest.raises(ConfigError, match="--n-boot 0: expected an integer >= 1"):
        cluster_bootstrap(np.ones(4), np.array(["a", "a", "b", "b"]), n_boot=0)


@pytest.mark.parametrize("cmd", ["evaluate", "train", "run-plan", "generate"])
def test_no_workers_is_refused(models, data: Path, tmp_path: Path, capsys, cmd: str) -> None:
    argv = ["generate", "synth-urban-static-mini", "--out", str(tmp_path / "out")] if cmd == "generate" \
        else _argv(cmd, data, tmp_path)
    code, _, err = run(capsys, *argv, "--workers", "0")
    one_line_error(code, err, "--workers 0: expected an integer >= 1")
    assert not (tmp_path / "out").exists()


def _modes(task, k: int, prob=None) -> Prediction:
    t = task.test
    fut = np.repeat(t.truth.box_future[:, None], k, axis=1)
    return Prediction(t.truth.box_obs, fut, prob)


def test_zero_modes_and_bad_mode_probabilities_are_refused(task) -> None:
    B, inputs = len(task.test), task.test.inputs
    with pytest.raises(ModelError, match=r"prediction.future_box: expected K >= 1 modes .* got K = 0"):
        validate_prediction(_modes(task, 0), inputs, "m")
    with pytest.raises(ModelError, match=r"future_prob: each window's probabilities must sum to 1 .*window 0 sums to 0.6"):
        validate_prediction(_modes(task, 2, np.full((B, 2), 0.3)), inputs, "m")
    nan = np.full((B, 2), 0.5)
    nan[1, 0] = np.nan
    with pytest.raises(ModelError, match=r"future_prob: 1 non-finite values \(first in window 1\)"):
        validate_prediction(_modes(task, 2, nan), inputs, "m")
    neg = np.tile([1.5, -0.5], (B, 1))
    with pytest.raises(ModelError, match=r"future_prob: expected probabilities >= 0"):
        validate_prediction(_modes(task, 2, neg), inputs, "m")
    ok = validate_prediction(_modes(task, 2, np.tile(np.float32([0.3, 0.7]), (B, 1))), inputs, "m")
    assert ok.future_box.shape[1] == 2
    # A K the board cannot show: minADE-6 is the column, and more modes would lower it for free.
    with pytest.raises(ModelError, match=r"^m: prediction.future_box: K = 7 modes, but the board scores "
                                         r"minADE-6/minFDE-6: return at most 6"):
        validate_prediction(_modes(task, 7, np.full((B, 7), 1 / 7)), inputs, "m")
    assert validate_prediction(_modes(task, 6, np.full((B, 6), 1 / 6)), inputs, "m").future_box.shape[1] == 6


# --- 3. prediction files ---------------------------------------------------------------------


def _arrays(task, k: int = 0) -> dict[str, np.ndarray]:
    """A valid prediction of ``task``'s test windows as named arrays (``k`` > 0: that many modes)."""
    t = task.test
    arrays = {"task_hash": np.array(task.dataset.meta.content_hash), "window_id": t.inputs.window_id.astype(str),
              "denoised_box": t.truth.box_obs.astype(np.float64), "future_box": t.truth.box_future.astype(np.float64)}
    if k:
        arrays["future_box"] = np.repeat(arrays["future_box"][:, None], k, axis=1)
        arrays["future_prob"] = np.full((len(t), k), 1.0 / k)
    return arrays


def _write(path: Path, arrays: dict[str, np.ndarray]) -> Path:
    """``arrays`` as an .npz, or as Parquet (one row per window, flattened list columns)."""
    if path.suffix == ".npz":
        np.savez(path, **arrays)
        return path
    cols = {"window_id": pa.array(arrays["window_id"].tolist())}
    for k, v in arrays.items():
        if k not in ("task_hash", "window_id"):
            cols[k] = pa.array(list(v.reshape(len(v), -1)))
    table = pa.table(cols).replace_schema_metadata({"task_hash": str(arrays["task_hash"])})
    pq.write_table(table, path)
    return path


def _refusals(task) -> dict[str, tuple]:
    """name -> (edit of the valid arrays, message expected); each a refusal of read_predictions."""
    B, ids = len(task.test), task.test.inputs.window_id.astype(str)
    rows = np.r_[np.arange(B), 0]

    def take(a, idx):
        return {k: (v if k == "task_hash" else v[idx]) for k, v in a.items()}

    def nonfinite(a):
        a["future_box"] = a["future_box"].copy()
        a["future_box"][2, 1, 0] = np.nan
        return a

    return {
        "hash": (lambda a: {**a, "task_hash": np.array("0" * 64)}, "predictions are for data '000000000000'"),
        "duplicate": (lambda a: take(a, rows), f"window_id {str(ids[0])!r} appears 2 times"),
        "unknown": (lambda a: {**a, "window_id": np.r_[ids[:-1], ["s9999:0:ghost"]]}, "'s9999:0:ghost' is not a window"),
        "missing": (lambda a: take(a, np.arange(1, B)), "1 windows missing, e.g."),
        "shape": (lambda a: {**a, "denoised_box": a["denoised_box"][:, :-1]}, "denoised_box"),
        "nonfinite": (nonfinite, "prediction.future_box: 1 non-finite values (first in window 2)"),
        "extra": (lambda a: {**a, "secret": np.zeros((B, 2))}, "unexpected"),
        "missing-array": (lambda a: {k: v for k, v in a.items() if k != "future_box"}, "missing"),
        "prob-single-mode": (lambda a: {**a, "future_prob": np.ones((B, 1))}, "future_prob: given for a single-mode"),
    }


@pytest.mark.parametrize("suffix", [".npz", ".parquet"])
@pytest.mark.parametrize("case", ["hash", "duplicate", "unknown", "missing", "shape", "nonfinite", "extra",
                                  "missing-array", "prob-single-mode"])
def test_every_refusal_of_a_predictions_file_fires(task, tmp_path: Path, suffix: str, case: str) -> None:
    edit, match = _refusals(task)[case]
    f = _write(tmp_path / f"{case}{suffix}", edit(_arrays(task)))
    with pytest.raises((DataError, ModelError)) as exc:
        read_predictions(f, task.test.inputs, task.dataset.meta.content_hash)
    assert match in str(exc.value) and "\n" not in str(exc.value)
    if case in ("shape", "extra", "missing-array"):
        assert str(f) in str(exc.value)  # the file is named


@pytest.mark.parametrize("suffix", [".npz", ".parquet"])
def test_mode_probability_problems_in_a_file_are_refused(task, tmp_path: Path, suffix: str) -> None:
    for name, prob, match in [("sum", 0.4, "must sum to 1"), ("negative", -0.5, "expected probabilities >= 0"),
                              ("nan", np.nan, "future_prob: ")]:
        arrays = _arrays(task, k=2)
        arrays["future_prob"] = arrays["future_prob"].copy()
        arrays["future_prob"][0, 0] = prob
        f = _write(tmp_path / f"{name}{suffix}", arrays)
        with pytest.raises(ModelError, match=match):
            read_predictions(f, task.test.inputs, task.dataset.meta.content_hash)
    f = _write(tmp_path / f"ok{suffix}", _arrays(task, k=2))
    assert read_predictions(f, task.test.inputs, task.dataset.meta.content_hash).future_box.shape[1] == 2


@pytest.mark.parametrize("kind", ["nested", "strings"])
def test_parquet_list_columns_must_hold_numbers(task, data: Path, tmp_path: Path, capsys, kind: str) -> None:
    a = _arrays(task)
    B = len(task.test)
    boxes = a["denoised_box"]
    col = pa.array([[list(map(float, r)) for r in b] for b in boxes]) if kind == "nested" \
        else pa.array([[str(v) for v in b.ravel()] for b in boxes])
    table = pa.table({"window_id": pa.array(a["window_id"].tolist()), "denoised_box": col,
                      "future_box": pa.array(list(a["future_box"].reshape(B, -1)))})
    f = tmp_path / f"{kind}.parquet"
    pq.write_table(table.replace_schema_metadata({"task_hash": str(a["task_hash"])}), f)
    code, _, err = run(capsys, "score", "--task", TASK, "--data", str(data), "--predictions", str(f),
                       "--results", str(tmp_path / "r"), "--no-progress")
    one_line_error(code, err, f"{f}: column 'denoised_box': expected a list of numbers (floating or integer) per window")
    assert not (tmp_path / "r").exists()


def test_a_prediction_file_with_more_modes_than_the_board_shows(task, data: Path, tmp_path: Path, capsys) -> None:
    f = _write(tmp_path / "k8.npz", _arrays(task, k=8))
    code, _, err = run(capsys, "score", "--task", TASK, "--data", str(data), "--predictions", str(f),
                       "--results", str(tmp_path / "r"), "--no-progress")
    one_line_error(code, err, "prediction.future_box: K = 8 modes, but the board scores minADE-6/minFDE-6")
    assert not (tmp_path / "r").exists()


# --- 4. output paths, checked before the work ----------------------------------------------


def _writers(data: Path, base: Path, target: Path) -> dict[str, tuple[list[str], str]]:
    """command -> (argv writing to ``target``, the option named in the error)."""
    r = base / "records"
    return {
        "evaluate": (["evaluate", "--task", TASK, "--data", str(data), "--model", "errcase_models:FitBoom",
                      "--results", str(target)], "--results"),
        "score": (["score", "--task", TASK, "--data", str(data), "--predictions", str(base / "p.npz"),
                   "--results", str(target)], "--results"),
        "oracle": (["oracle", "--task", TASK, "--data", str(data), "--results", str(target)], "--results"),
        "run-plan": (["run-plan", str(_plan(base)), "--data", f"{TASK}={data}", "--results", str(target)], "--results"),
        "train": (["train", "errcase_models:FitBoom", "--task", TASK, "--data", str(data), "--out", str(target)], "--out"),
        "generate": (["generate", "synth-urban-static-mini", "--out", str(target)], "--out"),
        "import": (["import", "oostraj-pkl", str(base / "none.pkl"), "--kind", "vifi", "--out", str(target)], "--out"),
        "export": (["export", "oostraj-pkl", str(data), "--out", str(target / "d.pkl")], "--out"),
        "export-inputs": (["export-inputs", "--task", TASK, "--data", str(data), "--out", str(target / "i.npz")],
                          "--out"),
        "leaderboard-out": (["leaderboard", "--results", str(r), "--out", str(target / "b.md")], "--out"),
        "leaderboard-html": (["leaderboard", "--results", str(r), "--html", str(target / "b.html")], "--html"),
        "plot": (["plot", str(data), "--out", str(target / "s.png")], "--out"),
    }


@pytest.mark.parametrize("cmd", ["evaluate", "score", "oracle", "run-plan", "train", "generate", "import", "export",
                                 "export-inputs", "leaderboard-out", "leaderboard-html", "plot"])
def test_an_output_under_a_regular_file_is_refused_first(models, data: Path, tmp_path: Path, capsys, cmd: str) -> None:
    (tmp_path / "records").mkdir()
    blocker = tmp_path / "afile"
    blocker.write_text("not a directory")
    argv, option = _writers(data, tmp_path, blocker / "sub")[cmd]
    before = files_under(tmp_path)
    code, out, err = run(capsys, *argv)
    one_line_error(code, err, f"{option} {blocker / 'sub'}")
    assert f"{blocker} is a regular file" in err and out == ""
    assert files_under(tmp_path) == before and blocker.read_text() == "not a directory"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes through chmod 0o500; only the regular-file case holds")
@pytest.mark.parametrize("cmd", ["evaluate", "train", "export-inputs", "plot"])
def test_an_output_in_an_unwritable_directory_is_refused_first(models, data: Path, tmp_path: Path, capsys,
                                                               cmd: str) -> None:
    (tmp_path / "records").mkdir()
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        argv, option = _writers(data, tmp_path, locked / "sub")[cmd]
        code, _, err = run(capsys, *argv)
        one_line_error(code, err, f"{option} {locked / 'sub'}")
        assert list(locked.iterdir()) == []
    finally:
        locked.chmod(0o700)


def test_results_that_is_a_regular_file_is_refused(models, data: Path, tmp_path: Path, capsys) -> None:
    f = tmp_path / "results"
    f.write_text("")
    code, _, err = evaluate(capsys, data, f, "errcase_models:FitBoom")
    one_line_error(code, err, f"--results {f}: not a writable directory ({f} is a regular file)")


@pytest.mark.parametrize("cmd", ["evaluate", "generate"])
def test_oostraj_home_that_is_a_regular_file_is_refused(models, tmp_path: Path, monkeypatch, capsys, cmd: str) -> None:
    f = tmp_path / "home"
    f.write_text("")
    monkeypatch.setenv("OOSTRAJ_HOME", str(f))
    argv = ["generate", "synth-urban-static-mini"] if cmd == "generate" else \
        ["evaluate", "--task", "synth-urban-static-mini", "--model", "errcase_models:Ok", "--results", str(tmp_path / "r")]
    code, _, err = run(capsys, *argv, "--no-progress")
    one_line_error(code, err, f"$OOSTRAJ_HOME {f}: not a writable directory ({f} is a regular file)")
    assert files_under(tmp_path) == ["home"]


def test_train_refuses_an_existing_checkpoint_before_fitting(models, data: Path, tmp_path: Path, capsys) -> None:
    (tmp_path / "ck").mkdir()
    (tmp_path / "ck" / "notes.txt").write_text("mine")   # an empty directory is free to write into
    code, _, err = run(capsys, "train", "errcase_models:FitBoom", "--task", TASK, "--data", str(data),
                       "--out", str(tmp_path / "ck"), "--no-progress")
    one_line_error(code, err, "ck: already exists (use --overwrite to replace it)")


def test_plot_into_a_directory_and_refusing_other_suffixes(data: Path, tmp_path: Path, capsys) -> None:
    (tmp_path / "figs").mkdir()
    for out, where in [(tmp_path / "figs", tmp_path / "figs"), (f"{tmp_path / 'new'}/", tmp_path / "new")]:
        code, msg, err = run(capsys, "plot", str(data), "--out", str(out))
        assert code == 0, err
        png = where / f"{TASK}-s0002.png"
        assert msg.strip() == f"wrote {png}" and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for suffix in (".jpg", ".pdf", ""):
        code, _, err = run(capsys, "plot", str(data), "--out", str(tmp_path / f"scene{suffix}"))
        one_line_error(code, err, f"--out {tmp_path / f'scene{suffix}'}: expected a .png file")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figs", "new"]


def test_save_figure_atomic_writes_png_only(tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from oostraj_bench.infra.atomic import save_figure_atomic

    with pytest.raises(ConfigError, match=r"x.jpg: expected a .png path"):
        save_figure_atomic(plt.figure(), tmp_path / "x.jpg")
    assert list(tmp_path.iterdir()) == []
    assert save_figure_atomic(plt.figure(), tmp_path / "x.png").read_bytes()[:4] == b"\x89PNG"


def test_generating_a_real_data_task_says_how_to_import_it(home: Path, capsys) -> None:
    code, _, err = run(capsys, "generate", "vifi-paper")
    one_line_error(code, err, "task 'vifi-paper' uses real data that cannot be generated: import it with "
                              "'oostraj import vifi ROOT --out DIR --protocol paper' and pass --data DIR")
    assert not (home / "home").exists()


# --- 5. small things --------------------------------------------------------------------------


def test_load_inputs_round_trips_every_field(task, tmp_path: Path) -> None:
    for split in ("train", "test"):
        inputs = getattr(task, split).inputs
        f = export_inputs(inputs, task.dataset.meta.content_hash, tmp_path / f"{split}.npz")
        back, digest = load_inputs(f)
        assert digest == task.dataset.meta.content_hash
        for field in dataclasses.fields(inputs):
            want, got = getattr(inputs, field.name), getattr(back, field.name)
            assert type(got) is type(want), field.name
            if isinstance(want, np.ndarray):
                assert got.dtype == want.dtype and got.shape == want.shape, field.name
                np.testing.assert_array_equal(got, want, err_msg=field.name)
                if want.dtype == object:
                    assert {type(v) for v in got.ravel()} <= {str}, field.name
            else:
                assert got == want, field.name
        np.testing.assert_array_equal(back.window_id, inputs.window_id)
    np.savez(tmp_path / "bad.npz", task_hash=np.array("x"))
    with pytest.raises(DataError, match="missing array 'window_id'"):
        load_inputs(tmp_path / "bad.npz")


def test_info_uses_singular_and_plural(data: Path, capsys) -> None:
    code, out, err = run(capsys, "info", str(data))
    assert code == 0, err
    assert "1 scene, 4 windows" in out and "18 pedestrians" in out
    assert "1 scenes" not in out


@pytest.fixture()
def records(models, data: Path, tmp_path: Path, capsys) -> Path:
    """``tmp_path/runs/results`` with one record."""
    res = tmp_path / "runs" / "results"
    assert evaluate(capsys, data, res, "errcase_models:Ok")[0] == 0
    capsys.readouterr()
    return res


def test_leaderboard_html_alone_prints_only_what_it_wrote(records: Path, tmp_path: Path, capsys) -> None:
    page = tmp_path / "site" / "index.html"
    code, out, err = run(capsys, "leaderboard", "--results", str(records), "--html", str(page))
    assert code == 0, err
    assert out == f"wrote {page}\n" and page.read_text().startswith("<!doctype html>")


def test_leaderboard_results_default_to_runs_results(records: Path, tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    code, out, err = run(capsys, "leaderboard")
    assert code == 0, err
    assert f"## {TASK}" in out and "Ok" in out
