"""The shuffled-target control: every test window gets another window's target track; a model that
reads the target scores worse under it, a floor that ignores it the same; the record is a control
row on the board, never a submission."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from oostraj_bench.board.rows import group_rows, row_label
from oostraj_bench.evaluation.controls import apply_control, shuffled_source
from oostraj_bench.evaluation.harness import evaluate
from oostraj_bench.evaluation.task_data import load_task
from oostraj_bench.infra.errors import ConfigError


@pytest.mark.parametrize("n", [2, 3, 17, 200])
def test_the_shuffle_is_a_seeded_derangement(n: int) -> None:
    src = shuffled_source(n, 0, "ab12")
    assert sorted(src) == list(range(n)) and not (src == np.arange(n)).any()
    assert np.array_equal(src, shuffled_source(n, 0, "ab12"))
    assert n < 10 or not np.array_equal(src, shuffled_source(n, 1, "ab12"))
    with pytest.raises(ConfigError, match="needs at least 2"):
        shuffled_source(1, 0, "ab12")


@pytest.fixture(scope="module")
def task(tiny_dataset: Path):
    return load_task(None, data=tiny_dataset, progress=False)


def test_only_the_target_track_moves(task) -> None:
    inputs = task.test.inputs
    altered, kept = apply_control("shuffled-target", inputs, 0, task.dataset.meta.content_hash)
    src = shuffled_source(len(inputs), 0, task.dataset.meta.content_hash)
    np.testing.assert_array_equal(altered.target_sensor, inputs.target_sensor[src])
    np.testing.assert_array_equal(altered.target_sensor_nearest, inputs.target_sensor_nearest[src])
    np.testing.assert_array_equal(altered.context_sensor, inputs.context_sensor)
    np.testing.assert_array_equal(altered.context_box, inputs.context_box)
    np.testing.assert_array_equal(altered.window_id, inputs.window_id)
    assert kept["name"] == "shuffled-target"
    with pytest.raises(ConfigError, match="--control 'nope'"):
        apply_control("nope", inputs, 0, task.dataset.meta.content_hash)


def test_a_model_that_reads_the_target_scores_worse_and_a_floor_the_same(task) -> None:
    plain = evaluate(task, "baselines.calibrated:CalibratedPinhole", n_boot=20)
    control = evaluate(task, "baselines.calibrated:CalibratedPinhole", n_boot=20, control="shuffled-target")
    assert control.score.metrics["sum"].mean > 2 * plain.score.metrics["sum"].mean
    assert control.name == "CalibratedPinhole (control: shuffled target)" and control.extra["control"]["name"]
    floor = evaluate(task, "baselines.constant:MeanBox", n_boot=20)
    floor_control = evaluate(task, "baselines.constant:MeanBox", n_boot=20, control="shuffled-target")
    assert floor_control.score.metrics["sum"].mean == floor.score.metrics["sum"].mean
    rows = {r.name: r for r in group_rows([plain, control, floor])[0].rows}
    assert rows[control.name].control and not rows[control.name].submission
    assert rows["CalibratedPinhole"].submission
    assert row_label(rows[control.name]).endswith("(not a submission)")


def test_the_board_shows_a_control_as_a_control(task) -> None:
    from oostraj_bench.board.markdown import render_markdown
    from oostraj_bench.board.overview import overview

    recs = [evaluate(task, "baselines.constant:MeanBox", n_boot=20),
            evaluate(task, "baselines.calibrated:CalibratedPinhole", n_boot=20),
            evaluate(task, "baselines.calibrated:CalibratedPinhole", n_boot=20, control="shuffled-target")]
    boards = group_rows(recs)
    kinds = {r.label: r.kind for r in overview(boards).rows}
    assert kinds["CalibratedPinhole (control: shuffled target)"] == "control"
    assert kinds["CalibratedPinhole"] == "submission"
    md = render_markdown(recs)
    assert "CalibratedPinhole (control: shuffled target) (not a submission)" in md
