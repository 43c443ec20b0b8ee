"""The floors of every board: MeanBox and ContextMean ignore the target's sensor track entirely;
NearestContext reads it once, to choose the context agent nearest the target."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from oostraj_bench.baselines.constant import ContextMean, MeanBox, NearestContext
from conftest import synthetic_dataset
from oostraj_bench.evaluation.protocol import validate_prediction
from oostraj_bench.data.storage import read_dataset
from oostraj_bench.data.samples import WindowSet, WindowSpec
from oostraj_bench.data.windows import build_windows
from oostraj_bench.infra.errors import ModelError

SPEC = WindowSpec(t_obs=20, t_pred=10, stride=10, max_context=6, min_context=2)  # 2 slots stay empty

# The mean boxes of :func:`_hand_train`, worked by hand: each window has 20 observed and 10
# future frames; 90 pedestrian frames in 3 windows, 30 vehicle frames in 1, 120 in all.
PED = np.array([(20 * 0 + 10 * 30 + 20 * 60 + 10 * 90 + 20 * 70 + 10 * 0) / 90,
                (20 * 0 + 10 * 3 + 20 * 6 + 10 * 9 + 20 * 70 + 10 * 0) / 90,
                (20 * 10 + 10 * 10 + 20 * 10 + 10 * 10 + 20 * 70 + 10 * 0) / 90,
                (20 * 20 + 10 * 20 + 20 * 20 + 10 * 20 + 20 * 70 + 10 * 0) / 90])
VEH = np.array([(20 * 100 + 10 * 400) / 30, (20 * 200 + 10 * 500) / 30, 40.0, (20 * 30 + 10 * 60) / 30])
OVERALL = (3 * PED + VEH) / 4


@pytest.fixture(scope="module")
def windows(tmp_path_factory: pytest.TempPathFactory) -> tuple[WindowSet, WindowSet]:
    """(train, test): 4 + 4 windows of the hand-built dataset (20 observed + 10 future frames)."""
    ds = read_dataset(synthetic_dataset(tmp_path_factory.mktemp("floors") / "synth", n_frames=60))
    return build_windows(ds, "train", SPEC, seed=0), build_windows(ds, "test", SPEC, seed=0)


def _hand_train(train: WindowSet) -> WindowSet:
    """The 4 training windows with hand-set types and boxes: one box over the 20 observed
    frames, another over the 10 future frames."""
    assert len(train) == 4
    obs = [[0, 0, 10, 20], [60, 6, 10, 20], [100, 200, 40, 30], [70, 70, 70, 70]]
    fut = [[30, 3, 10, 20], [90, 9, 10, 20], [400, 500, 40, 60], [0, 0, 0, 0]]
    truth = replace(train.truth,
                    box_obs=np.repeat(np.array(obs, np.float32)[:, None], 20, axis=1),
                    box_future=np.repeat(np.array(fut, np.float32)[:, None], 10, axis=1))
    types = np.array(["pedestrian", "pedestrian", "vehicle", "pedestrian"], dtype=object)
    return WindowSet(replace(train.inputs, target_type=types), truth)


def test_mean_box_is_the_training_mean_per_type(windows) -> None:
    train, test = windows
    model = MeanBox()
    with pytest.raises(ModelError, match="before fit"):
        model.predict(test.inputs)
    model.fit(_hand_train(train))
    types = np.array(["pedestrian", "vehicle", "cyclist", "pedestrian"], dtype=object)
    inputs = replace(test.inputs, target_type=types)
    pred = validate_prediction(model.predict(inputs), inputs, "MeanBox")
    expected = np.stack([PED, VEH, OVERALL, PED])       # a cyclist is unseen: the overall mean
    for got in (pred.denoised_box, pred.future_box):
        np.testing.assert_allclose(got, np.repeat(expected[:, None], got.shape[1], axis=1), rtol=1e-9)


def test_context_mean_is_the_mean_of_the_masked_last_boxes(windows) -> None:
    train, test = windows
    model = ContextMean()
    model.fit(train)
    inputs = test.inputs
    assert inputs.context_mask.sum(axis=1).min() >= 2 and not inputs.context_mask.all(), "some slots empty"
    pred = validate_prediction(model.predict(inputs), inputs, "ContextMean")
    for b in range(len(inputs)):
        slots = np.flatnonzero(inputs.context_mask[b])
        want = np.mean([inputs.context_box[b, n, -1] for n in slots], axis=0)
        np.testing.assert_allclose(pred.denoised_box[b], np.tile(want, (SPEC.t_obs, 1)), rtol=1e-6)
        np.testing.assert_allclose(pred.future_box[b], np.tile(want, (SPEC.t_pred, 1)), rtol=1e-6)
    # Garbage in the empty slots (NaN, huge values) and in the slots' types changes nothing.
    box = inputs.context_box.copy()
    empty = ~inputs.context_mask
    box[empty] = np.nan
    box[empty, :, 0] = 1e9
    sensor = inputs.context_sensor.copy()
    sensor[empty] = np.inf
    garbage = replace(inputs, context_box=box, context_sensor=sensor)
    again = model.predict(garbage)
    np.testing.assert_array_equal(again.denoised_box, pred.denoised_box)
    np.testing.assert_array_equal(again.future_box, pred.future_box)


@pytest.mark.parametrize("cls", [ContextMean, NearestContext])
def test_context_floors_without_context_fall_back_to_the_training_mean(windows, cls) -> None:
    train, test = windows
    model = cls()
    model.fit(_hand_train(train))
    mask = test.inputs.context_mask.copy()
    mask[1] = False
    pred = model.predict(replace(test.inputs, context_mask=mask))
    np.testing.assert_allclose(pred.denoised_box[1], np.tile(OVERALL, (SPEC.t_obs, 1)), rtol=1e-9)
    np.testing.assert_allclose(pred.future_box[1], np.tile(OVERALL, (SPEC.t_pred, 1)), rtol=1e-9)
    assert np.isfinite(pred.denoised_box).all()
    with pytest.raises(ModelError, match=rf"^{cls.__name__}: predict\(\) before fit\(\)$"):
        cls().predict(test.inputs)


@pytest.mark.parametrize("cls", [MeanBox, ContextMean])
def test_floors_ignore_the_target_sensor_and_predict_each_window_alone(windows, cls) -> None:
    train, test = windows
    model = cls()
    model.fit(train)
    pred = model.predict(test.inputs)
    rng = np.random.default_rng(0)
    moved = replace(test.inputs, target_sensor=rng.normal(0, 1e3, test.inputs.target_sensor.shape).astype(np.float32),
                    target_sensor_nearest=np.zeros_like(test.inputs.target_sensor_nearest))
    other = model.predict(moved)
    np.testing.assert_array_equal(other.denoised_box, pred.denoised_box)
    np.testing.assert_array_equal(other.future_box, pred.future_box)
    assert other.denoised_world is None
    # Per window: a window predicted alone gets what it got in the batch.
    for b in range(len(test)):
        alone = model.predict(test.subset(np.array([b])).inputs)
        np.testing.assert_array_equal(alone.future_box[0], pred.future_box[b])


def test_floors_run_through_the_harness(tmp_path: Path, tiny_dataset: Path) -> None:
    from oostraj_bench.evaluation.harness import evaluate
    from oostraj_bench.evaluation.task_data import load_task

    task = load_task("tiny-test", data=tiny_dataset, progress=False)
    for spec in ("baselines.constant:MeanBox", "baselines.constant:ContextMean", "baselines.constant:NearestContext"):
        rec = evaluate(task, spec, n_boot=20)
        assert not rec.reference and rec.score.metrics["sum"].n_windows == len(task.test)
        assert np.isfinite(rec.score.metrics["sum"].mean)


def _placed(inputs, where: np.ndarray):
    """``inputs`` with every context slot's last sensor position moved to ``where`` (B, N, 2) m
    and the target's last one to the origin."""
    ctx = inputs.context_sensor.copy()
    ctx[:, :, -1] = where
    tgt = inputs.target_sensor.copy()
    tgt[:, -1] = 0.0
    return replace(inputs, context_sensor=ctx, target_sensor=tgt)


def test_nearest_context_is_the_last_box_of_the_context_agent_nearest_the_target(windows) -> None:
    train, test = windows
    model = NearestContext()
    model.fit(train)
    inputs = test.inputs
    B, N = inputs.context_mask.shape
    rng = np.random.default_rng(3)
    want = np.zeros((B, 4))
    where = rng.uniform(20.0, 60.0, (B, N, 2)).astype(np.float32)
    for b in range(B):
        slots = np.flatnonzero(inputs.context_mask[b])
        k = slots[-1]                                   # the last filled slot is made the nearest
        where[b, k] = (1.0, -1.0)
        empty = np.flatnonzero(~inputs.context_mask[b])
        where[b, empty] = 0.0                           # an empty slot at the target never counts
        want[b] = inputs.context_box[b, k, -1]
    pred = validate_prediction(model.predict(_placed(inputs, where)), inputs, "NearestContext")
    for b in range(B):
        np.testing.assert_allclose(pred.denoised_box[b], np.tile(want[b], (SPEC.t_obs, 1)), rtol=1e-6)
        np.testing.assert_allclose(pred.future_box[b], np.tile(want[b], (SPEC.t_pred, 1)), rtol=1e-6)
    # It reads the target's position: moving the target next to another agent changes the box.
    far = where.copy()
    for b in range(B):
        j = np.flatnonzero(inputs.context_mask[b])[0]
        far[b, j] = (0.5, 0.5)
    other = model.predict(_placed(inputs, far))
    assert not np.allclose(other.future_box, pred.future_box)
    # Per window: a window predicted alone gets what it got in the batch.
    moved = _placed(inputs, where)
    for b in range(B):
        alone = model.predict(take_one(moved, b))
        np.testing.assert_array_equal(alone.future_box[0], pred.future_box[b])


def take_one(inputs, b: int):
    from oostraj_bench.data.samples import take_windows

    return take_windows(inputs, np.array([b]))
