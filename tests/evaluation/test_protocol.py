"""The per-window protocol, checked by the harness: test windows go to ``predict`` in a seeded
shuffled order, and a copy of the fitted model (taken before the full ``predict``) predicts a
seeded sample of windows alone; a model whose predictions depend on the batch is refused in one
line naming the window, and nothing is written."""

from __future__ import annotations

import dataclasses
import re
import threading
from pathlib import Path

import numpy as np
import pytest

from conftest import synthetic_dataset
from oostraj_bench.evaluation import harness, per_window
from oostraj_bench.cli import main
from oostraj_bench.infra.errors import ModelError
from oostraj_bench.evaluation.harness import evaluate
from oostraj_bench.evaluation.per_window import check_sample, predict_per_window, shuffled_order
from oostraj_bench.evaluation.task_data import load_task
from oostraj_bench.evaluation.protocol import Prediction
from oostraj_bench.evaluation.scoring import score
from oostraj_bench.data.storage import read_dataset, write_dataset

TASK = "synthetic-test"
WINDOWS = {"t_obs": 20, "t_pred": 10, "stride": 10, "max_context": 3, "min_context": 2}
SCENES = ["s0000", "s0001", "s0002", "s0003", "s0004"]


# --- models, imported by the harness as test_protocol:Class ------------------------------------


class _Base:
    def fit(self, train, val=None):
        pass


def _boxes_from(track: np.ndarray, T: int, Tp: int) -> tuple[np.ndarray, np.ndarray]:
    """(B, T, 4) and (B, Tp, 4) boxes that follow a (B, T, 2) track, pixels."""
    B = track.shape[0]
    den = np.empty((B, T, 4))
    den[..., 0] = 600.0 + 20.0 * track[..., 0]
    den[..., 1] = 300.0 + 20.0 * track[..., 1]
    den[..., 2:] = 40.0
    fut = np.repeat(den[:, -1:], Tp, axis=1)
    return den, fut


class PerWindow(_Base):
    """Boxes from each window's own sensor track: per window, so it passes."""

    def predict(self, inputs):
        T = inputs.target_sensor.shape[1]
        return Prediction(*_boxes_from(inputs.target_sensor.astype(np.float64), T, inputs.horizon))


class BatchMean(_Base):
    """Subtracts the batch mean of the target's sensor track: each window depends on the others."""

    def predict(self, inputs):
        ts = inputs.target_sensor.astype(np.float64)
        T = ts.shape[1]
        return Prediction(*_boxes_from(ts - ts.mean(axis=0, keepdims=True) + 10.0, T, inputs.horizon))


class PooledCamera(_Base):
    """Fits one ground-to-image map (least squares, affine) from the context pairs of all the
    windows of the batch, as scene pooling does, and projects each target's track with it."""

    def predict(self, inputs):
        m = inputs.context_mask
        xy = inputs.context_sensor[m].reshape(-1, 2).astype(np.float64)
        box = inputs.context_box[m].reshape(-1, 4).astype(np.float64)
        A = np.c_[xy, np.ones(len(xy))]
        coef, *_ = np.linalg.lstsq(A, box, rcond=None)
        ts = inputs.target_sensor.astype(np.float64)
        den = np.c_[ts.reshape(-1, 2), np.ones(ts.shape[0] * ts.shape[1])] @ coef
        den = den.reshape(ts.shape[0], ts.shape[1], 4)
        return Prediction(den, np.repeat(den[:, -1:], inputs.horizon, axis=1))


class Memoriser(BatchMean):
    """Remembers what it predicted for the full batch and answers a window predicted alone from
    that memory: it passes a check made with a copy taken after the full predict, not before."""

    def fit(self, train, val=None):
        self.memo = {}

    def predict(self, inputs):
        ids = [str(w) for w in inputs.window_id]
        if len(ids) == 1 and ids[0] in self.memo:
            den, fut = self.memo[ids[0]]
            return Prediction(den[None], fut[None])
        pred = super().predict(inputs)
        self.memo.update({w: (pred.denoised_box[i], pred.future_box[i]) for i, w in enumerate(ids)})
        return pred


class Uncopyable(PerWindow):
    """Holds a lock: ``copy.deepcopy`` raises TypeError."""

    def fit(self, train, val=None):
        self.lock = threading.Lock()


class Recorder(PerWindow):
    """Records the window ids that each predict() call receives (class-level, for the test)."""

    calls: list[list[str]] = []

    def predict(self, inputs):
        Recorder.calls.append([str(w) for w in inputs.window_id])
        return super().predict(inputs)


class _TorchTracks(_Base):
    """A small seeded, untrained Transformer encoder over the target's sensor track (per time
    step a token), boxes from its output. ``BATCH_FIRST`` False and a (B, T, d) input is the
    released code's bug: the encoder then attends across the windows of the batch."""

    BATCH_FIRST = True

    def fit(self, train, val=None):
        import torch

        torch.manual_seed(0)
        layer = torch.nn.TransformerEncoderLayer(d_model=16, nhead=2, dim_feedforward=32, dropout=0.0,
                                                 batch_first=self.BATCH_FIRST)
        self.net = torch.nn.Sequential(torch.nn.Linear(2, 16), torch.nn.TransformerEncoder(layer, num_layers=1,
                                                                                           enable_nested_tensor=False),
                                       torch.nn.Linear(16, 2)).eval()

    def predict(self, inputs):
        import torch

        ts = inputs.target_sensor.astype(np.float32)
        x = torch.from_numpy((ts - ts[:, :1]) / 10.0)      # (B, T, 2), relative to the first fix
        with torch.no_grad():
            y = self.net(x).double().numpy()                # (B, T, 2)
        T = ts.shape[1]
        return Prediction(*_boxes_from(ts[..., :2] + y, T, inputs.horizon))


class TorchPerWindow(_TorchTracks):
    BATCH_FIRST = True


class TorchCrossBatch(_TorchTracks):
    BATCH_FIRST = False


# --- fixtures -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The hand-built dataset with 5 scenes: 1 train, 1 val, 3 test (12 test windows)."""
    root = tmp_path_factory.mktemp("protocol")
    ds = read_dataset(synthetic_dataset(root / "raw", n_scenes=len(SCENES), noise_m=0.5))
    ds.meta = dataclasses.replace(ds.meta, splits={"train": SCENES[:1], "val": SCENES[1:2], "test": SCENES[2:]},
                                  config={"task": {"name": TASK, "seed": 0}, "windows": dict(WINDOWS)})
    write_dataset(root / "data", ds)
    return root / "data"


@pytest.fixture(scope="module")
def task(data: Path):
    return load_task(TASK, data=data, progress=False)


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def cli_evaluate(capsys, data: Path, results: Path, model: str) -> tuple[int, str, str]:
    return run(capsys, "evaluate", "--task", TASK, "--data", str(data), "--model", model, "--results", str(results),
               "--n-boot", "20", "--no-progress")


ID = r"[0-9a-f]{16}"


# --- tests ----------------------------------------------------------------------------------


@pytest.mark.parametrize("model", ["test_protocol:BatchMean", "test_protocol:PooledCamera",
                                   "test_protocol:Memoriser", "test_protocol:TorchCrossBatch"])
def test_a_model_that_depends_on_the_batch_is_refused_naming_the_window(task, data: Path, tmp_path: Path, capsys,
                                                                        model: str) -> None:
    """Pooling over the batch (batch mean, one camera fitted from every window's context pairs),
    remembering the full batch (caught because the copy is taken before the full predict) and
    the released code's attention across the batch (batch_first=False fed (B, T, d)): one line
    naming the window by its opaque id and the difference, exit 2, nothing written."""
    code, out, err = cli_evaluate(capsys, data, tmp_path / "r", model)
    assert code == 2 and err.startswith("oostraj: error: ") and err.count("\n") == 1, err
    found = re.search(rf"window ({ID}) predicted alone differs from its prediction in the batch by ([0-9.e+-]+) px", err)
    assert found, err
    assert found.group(1) in set(task.test.inputs.window_id.astype(str))
    assert float(found.group(2)) > per_window.BATCH_TOLERANCE_PX and "per-window protocol" in err
    assert out == "" and not (tmp_path / "r").exists()


@pytest.mark.parametrize("model", ["test_protocol:PerWindow", "test_protocol:TorchPerWindow",
                                   "baselines.calibrated:CalibratedPinhole", "baselines.geometric:HomographyCV"])
def test_a_per_window_model_passes_and_says_so_in_its_record(task, model: str) -> None:
    rec = evaluate(task, model, n_boot=20)
    p = rec.extra["protocol"]
    assert p["shuffled"] is True and p["batch_checked"] == min(per_window.BATCH_CHECK_WINDOWS, len(task.test)) == 12
    assert 0.0 <= p["max_batch_diff_px"] <= per_window.BATCH_TOLERANCE_PX and p["check_wall_s"] >= 0


def test_windows_go_to_predict_shuffled_and_are_scored_unshuffled(task) -> None:
    """The order predict receives is a seeded permutation that differs from the dataset's (and
    between seeds); a model whose output is a function of its own input scores exactly as it
    would have unshuffled."""
    ids = list(task.test.inputs.window_id.astype(str))
    Recorder.calls.clear()
    model = Recorder()
    model.fit(task.train)
    pred, _, protocol = predict_per_window(model, "test_protocol:Recorder", task.test.inputs, 0,
                                           task.dataset.meta.content_hash)
    h = task.dataset.meta.content_hash
    full = Recorder.calls[0]
    assert sorted(full) == sorted(ids) and full != ids
    assert full == [ids[i] for i in shuffled_order(len(ids), 0, h)]
    assert Recorder.calls[1:] == [[ids[i]] for i in check_sample(len(ids), 0, h)]  # then each sampled window alone
    assert protocol["batch_checked"] == len(ids)
    direct = PerWindow().predict(task.test.inputs)
    np.testing.assert_array_equal(pred.denoised_box, direct.denoised_box)
    np.testing.assert_array_equal(pred.future_box, direct.future_box)
    rec = evaluate(task, "test_protocol:PerWindow", n_boot=20)
    want = score(direct, task.test.inputs, task.test.truth, n_boot=20, seed=0)
    assert rec.score.metrics == want.metrics and rec.score.per_scene == want.per_scene
    np.testing.assert_array_equal(shuffled_order(50, 3, h), shuffled_order(50, 3, h))
    assert not np.array_equal(shuffled_order(50, 3, h), shuffled_order(50, 4, h))
    assert not np.array_equal(shuffled_order(50, 3, h), shuffled_order(50, 3, "f" + h[1:]))


def test_the_sample_is_seeded_and_at_most_64_windows() -> None:
    s = check_sample(1000, 0, "ab" * 32)
    assert len(s) == 64 == len(set(s.tolist())) and (np.diff(s) > 0).all() and s.max() < 1000
    np.testing.assert_array_equal(s, check_sample(1000, 0, "ab" * 32))
    assert not np.array_equal(s, check_sample(1000, 1, "ab" * 32))
    np.testing.assert_array_equal(check_sample(5, 0, "ab" * 32), np.arange(5))


def test_the_single_window_inputs_are_read_only_batches_of_one(task) -> None:
    seen = []

    class Looks(PerWindow):
        def predict(self, inputs):
            seen.append((len(inputs), inputs.target_sensor.flags.writeable, inputs.window_id.flags.writeable))
            return super().predict(inputs)

    m = Looks()
    predict_per_window(m, "Looks", task.test.inputs, 0, task.dataset.meta.content_hash)
    assert seen[0] == (len(task.test), False, False)
    assert seen[1:] and all(s == (1, False, False) for s in seen[1:])


def test_a_model_that_cannot_be_deep_copied_is_refused_in_one_line(data: Path, tmp_path: Path, capsys) -> None:
    code, out, err = cli_evaluate(capsys, data, tmp_path / "r", "test_protocol:Uncopyable")
    assert code == 2 and err.count("\n") == 1, err
    assert "test_protocol:Uncopyable: the fitted model cannot be deep-copied (TypeError: " in err
    assert not (tmp_path / "r").exists()


def test_a_model_that_fails_on_a_single_window_names_it(task) -> None:
    class NoSingles(PerWindow):
        def predict(self, inputs):
            if len(inputs) == 1:
                raise ValueError("need a batch")
            return super().predict(inputs)

    with pytest.raises(ModelError, match=rf"NoSingles.predict\(\) raised ValueError: need a batch \(batch-invariance "
                                         rf"check: window {ID} predicted alone\)"):
        predict_per_window(NoSingles(), "NoSingles", task.test.inputs, 0, task.dataset.meta.content_hash)


def test_predictions_files_and_the_reference_say_they_were_not_checked(task, tmp_path: Path) -> None:
    pred = PerWindow().predict(task.test.inputs)
    f = tmp_path / "mine.npz"
    np.savez(f, task_hash=np.array(task.dataset.meta.content_hash), window_id=task.test.inputs.window_id.astype(str),
             denoised_box=pred.denoised_box, future_box=pred.future_box)
    p = harness.score_predictions(task, f, n_boot=20).extra["protocol"]
    assert p["batch_checked"] == 0 and p["shuffled"] is False and p["reason"].startswith("predictions file")
    ref = harness._record(task, pred, model_spec="ref", name="Ref", config={}, seed=0, timing={}, n_boot=20,
                          bootstrap_seed=0, reference=True)
    assert ref.extra["protocol"]["batch_checked"] == 0 and ref.extra["protocol"]["reason"].startswith("reference")


# --- the exported inputs format ------------------------------------------------------------


@pytest.fixture(scope="module")
def calib_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The hand-built dataset with a calibration history of 1 s (2 samples), so that the
    optional calib_* arrays are filled."""
    root = tmp_path_factory.mktemp("calib")
    ds = read_dataset(synthetic_dataset(root / "raw", n_scenes=3, noise_m=0.5))
    ds.meta = dataclasses.replace(ds.meta, config={"task": {"name": TASK, "seed": 0},
                                                   "windows": {**WINDOWS, "calib_history_s": 1.0}})
    write_dataset(root / "data", ds)
    return root / "data"


def _same(want, got, name: str) -> None:
    """``got`` is ``want`` read back: the same type, and for arrays the same dtype, shape, values
    (string arrays as object arrays of str)."""
    assert type(got) is type(want), name
    if isinstance(want, np.ndarray):
        assert got.dtype == want.dtype and got.shape == want.shape, name
        np.testing.assert_array_equal(got, want, err_msg=name)
        if want.dtype == object:
            assert {type(v) for v in got.ravel()} <= {str}, name
    else:
        assert got == want, name


def test_the_inputs_file_round_trips_every_field_optional_arrays_included(calib_data: Path, tmp_path: Path) -> None:
    from oostraj_bench.evaluation.submission import INPUTS_FORMAT_VERSION, export_inputs, load_inputs

    task = load_task(TASK, data=calib_data, progress=False)
    h = task.dataset.meta.content_hash
    base = task.test.inputs
    assert base.calib_sensor is not None and base.ego_sensor is None
    B, T, Tp = len(base), base.target_sensor.shape[1], base.horizon
    rng = np.random.default_rng(0)
    ego = dataclasses.replace(base, ego_sensor=rng.normal(size=(B, T, 2)).astype(np.float32),
                              ego_odometry=rng.normal(size=(B, T, 2)).astype(np.float32),
                              ego_plan=rng.normal(size=(B, Tp, 2)).astype(np.float32),
                              camera_K=np.tile(np.eye(3, dtype=np.float32), (B, 1, 1)))
    bare = dataclasses.replace(base, calib_sensor=None, calib_box=None, calib_mask=None)
    for k, inputs in enumerate((base, ego, bare)):
        f = export_inputs(inputs, h, tmp_path / f"in{k}.npz", split="test")
        with np.load(f, allow_pickle=False) as z:
            assert int(z["format_version"]) == INPUTS_FORMAT_VERSION and str(z["task_hash"]) == h
            absent = {fl.name for fl in dataclasses.fields(inputs) if getattr(inputs, fl.name) is None}
            assert not absent & set(z.files) and absent <= {"calib_sensor", "calib_box", "calib_mask",
                                                            "ego_sensor", "ego_odometry", "ego_plan", "camera_K"}
        back, digest = load_inputs(f)
        assert digest == h
        for fl in dataclasses.fields(inputs):
            _same(getattr(inputs, fl.name), getattr(back, fl.name), fl.name)


def test_a_train_export_with_truth_reads_back_as_what_fit_receives(calib_data: Path, tmp_path: Path, capsys) -> None:
    from oostraj_bench.evaluation.submission import load_inputs, load_truth

    task = load_task(TASK, data=calib_data, progress=False)
    f = tmp_path / "train.npz"
    code, out, err = run(capsys, "export-inputs", "--task", TASK, "--data", str(calib_data), "--split", "train",
                         "--with-truth", "--out", str(f), "--no-progress")
    assert code == 0 and "with truth" in out, err
    with np.load(f, allow_pickle=False) as z:
        assert {"truth_box_obs", "truth_box_future", "truth_world_obs", "truth_world_future", "truth_reason",
                "truth_scene_id", "truth_start", "truth_target_id"} <= set(z.files)
    truth = load_truth(f)
    for fl in dataclasses.fields(task.train.truth):
        _same(getattr(task.train.truth, fl.name), getattr(truth, fl.name), fl.name)
    ws, digest = load_inputs(f, with_truth=True)
    assert digest == task.dataset.meta.content_hash and len(ws) == len(task.train)
    for fl in dataclasses.fields(task.train.inputs):
        _same(getattr(task.train.inputs, fl.name), getattr(ws.inputs, fl.name), fl.name)
    for fl in dataclasses.fields(task.train.truth):
        _same(getattr(task.train.truth, fl.name), getattr(ws.truth, fl.name), fl.name)
    inputs, _ = load_inputs(f)  # without with_truth: the inputs alone
    assert type(inputs).__name__ == "Inputs" and len(inputs) == len(task.train)


def test_with_truth_is_refused_for_the_test_split_and_a_test_export_holds_no_truth(task, data: Path, tmp_path: Path,
                                                                                  capsys) -> None:
    from oostraj_bench.infra.errors import DataError
    from oostraj_bench.evaluation.submission import export_inputs, load_inputs, load_truth

    f = tmp_path / "test.npz"
    code, out, err = run(capsys, "export-inputs", "--task", TASK, "--data", str(data), "--split", "test",
                         "--with-truth", "--out", str(f), "--no-progress")
    assert code == 2 and err.count("\n") == 1 and "--with-truth: the test split's truth is never exported" in err, err
    assert not f.exists() and out == ""
    with pytest.raises(DataError, match="the test split's truth is never exported"):
        export_inputs(task.test.inputs, task.dataset.meta.content_hash, f, truth=task.test.truth, split="test")
    assert not f.exists()
    code, out, err = run(capsys, "export-inputs", "--task", TASK, "--data", str(data), "--split", "test",
                         "--out", str(f), "--no-progress")
    assert code == 0 and "no truth" in out, err
    truth_names = ({fl.name for fl in dataclasses.fields(task.test.truth)}
                   - {fl.name for fl in dataclasses.fields(task.test.inputs)})
    with np.load(f, allow_pickle=False) as z:
        assert not [k for k in z.files if k.startswith("truth_") or k in truth_names], z.files
    for read in (load_truth, lambda p: load_inputs(p, with_truth=True)):
        with pytest.raises(DataError, match="holds no truth"):
            read(f)


def test_inputs_files_of_another_version_or_with_unknown_or_ragged_arrays_are_refused(task, tmp_path: Path) -> None:
    from oostraj_bench.infra.errors import DataError
    from oostraj_bench.evaluation.submission import export_inputs, load_inputs

    f = export_inputs(task.test.inputs, task.dataset.meta.content_hash, tmp_path / "ok.npz")
    with np.load(f, allow_pickle=False) as z:
        arrays = dict(z)
    cases = {
        "old": ({**arrays, "format_version": np.array(1)}, "format_version 1: this oostraj reads inputs files of version 2"),
        "unknown": ({**arrays, "truth_secret": np.zeros(3)}, "unexpected array 'truth_secret'"),
        "ragged": ({**arrays, "context_mask": arrays["context_mask"][:-1]}, "context_mask: expected one row per window"),
        "dup": ({**arrays, "window_id": np.r_[arrays["window_id"][:1], arrays["window_id"][:-1]]}, "not unique"),
    }
    for name, (a, match) in cases.items():
        np.savez(tmp_path / f"{name}.npz", **a)
        with pytest.raises(DataError, match=re.escape(match)):
            load_inputs(tmp_path / f"{name}.npz")
    from oostraj_bench.evaluation.submission import load_truth

    t = export_inputs(task.train.inputs, task.dataset.meta.content_hash, tmp_path / "t.npz", truth=task.train.truth)
    with np.load(t, allow_pickle=False) as z:
        partial = {k: v for k, v in z.items() if k != "truth_reason"}
    np.savez(tmp_path / "partial.npz", **partial)
    with pytest.raises(DataError, match="missing array 'truth_reason'"):
        load_truth(tmp_path / "partial.npz")
    del arrays["format_version"]
    np.savez(tmp_path / "v1.npz", **arrays)
    with pytest.raises(DataError, match="missing array 'format_version'"):
        load_inputs(tmp_path / "v1.npz")


def test_the_tolerance_is_a_thousandth_of_a_pixel_or_float32_rounding_far_from_the_image(task) -> None:
    """A copy whose single-window boxes differ from the batch's by ``delta`` px at boxes around
    ``level`` px: 5e-4 px passes, 2e-3 px near the image is refused, 0.01 px on a box 50,000 px
    away (2e-7 of the value, a float32 rounding step there is 0.004 px) passes."""
    inputs = task.test.inputs
    B, T, Tp = len(inputs), inputs.target_sensor.shape[1], inputs.horizon
    sample = np.arange(B)

    class Offset:
        def __init__(self, level, delta):
            self.level, self.delta = level, delta

        def predict(self, one):
            return Prediction(np.full((1, T, 4), self.level + self.delta), np.full((1, Tp, 4), self.level))

    for level, delta, ok in ((600.0, 5e-4, True), (600.0, 2e-3, False), (50_000.0, 0.01, True), (50_000.0, 0.2, False)):
        pred = Prediction(np.full((B, T, 4), level), np.full((B, Tp, 4), level))
        if ok:
            got = per_window.check_batch_invariance(Offset(level, delta), "Offset", inputs, pred, sample)
            assert got["max_batch_diff_px"] == pytest.approx(delta, rel=1e-6)
        else:
            with pytest.raises(ModelError, match=rf"window {ID} predicted alone differs .* by [0-9.e-]+ px in denoised_box"):
                per_window.check_batch_invariance(Offset(level, delta), "Offset", inputs, pred, sample)


def test_singles_run_on_one_torch_thread_and_the_setting_is_restored(task) -> None:
    import torch

    threads = []

    class Counts(TorchPerWindow):
        def predict(self, inputs):
            threads.append((len(inputs), torch.get_num_threads()))
            return super().predict(inputs)

    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        m = Counts()
        m.fit(task.train)
        predict_per_window(m, "Counts", task.test.inputs, 0, task.dataset.meta.content_hash)
        assert threads[0] == (len(task.test), 2) and {t for _, t in threads[1:]} == {1}
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
