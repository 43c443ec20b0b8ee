"""Fair fits (issue 24): a model receives the training cameras only where it declares it reads
them, and its records and rows say so; a learned model's record carries its epochs, stop reason
and validation curve, and a fit stopped by the wall-clock safety is marked; a row whose seeds
come from different commits is marked; a plan entry can run a control."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from oostraj_bench.board.marks import CAPPED, MIXED_COMMITS, TRAINING_CAMERAS, row_marks
from oostraj_bench.board.rows import group_rows
from oostraj_bench.evaluation.fitting import reads_training_cameras
from oostraj_bench.evaluation.harness import evaluate
from oostraj_bench.evaluation.plan import parse_plan
from oostraj_bench.evaluation.run_plan import plan_jobs
from oostraj_bench.evaluation.task_data import load_task
from oostraj_bench.infra.errors import ConfigError


class CameraPeeker:
    """A floor that records whether its fit saw the training cameras."""

    seen: list = []

    def fit(self, train, val=None) -> None:
        CameraPeeker.seen.append(train.truth.camera_P is not None)
        self.box = np.nanmean(train.truth.box_obs[:, -1], axis=0)

    def predict(self, inputs):
        from oostraj_bench.evaluation.protocol import Prediction

        B, T = inputs.target_sensor.shape[:2]
        return Prediction(np.broadcast_to(self.box, (B, T, 4)).copy(), np.broadcast_to(self.box, (B, inputs.horizon, 4)).copy())


class DeclaredPeeker(CameraPeeker):
    reads_training_cameras = True


@pytest.fixture(scope="module")
def task(tiny_dataset: Path):
    return load_task(None, data=tiny_dataset, progress=False)


def test_only_a_model_that_declares_it_gets_the_training_cameras(task) -> None:
    assert task.train.truth.camera_P is not None
    CameraPeeker.seen.clear()
    plain = evaluate(task, f"{__name__}:CameraPeeker", n_boot=10)
    declared = evaluate(task, f"{__name__}:DeclaredPeeker", n_boot=10)
    assert CameraPeeker.seen == [False, True]
    assert "training_cameras" not in plain.extra and declared.extra["training_cameras"] is True
    assert reads_training_cameras(DeclaredPeeker) and not reads_training_cameras(CameraPeeker())
    from oostraj_bench.baselines.rig_pose import RigPose
    assert reads_training_cameras(RigPose)
    rows = {r.name: r for r in group_rows([plain, declared])[0].rows}
    marks = row_marks([rows["DeclaredPeeker"], rows["CameraPeeker"]])
    assert TRAINING_CAMERAS in marks.symbols[0] and TRAINING_CAMERAS not in marks.symbols[1]
    assert any(n.startswith(f"{TRAINING_CAMERAS} its fit read the training windows' true cameras") for n in marks.notes)


def test_a_learned_record_keeps_its_epochs_stop_reason_and_validation_curve(task) -> None:
    cfg = {"epochs": 3, "patience": 5, "d_model": 16, "layers": 1, "heads": 2, "ff": 32, "progress": False}
    rec = evaluate(task, "baselines.learned:Vanilla", cfg, n_boot=10)
    t = rec.extra["training"]
    assert t["epochs_run"] == 3 == len(t["val_loss"]) == len(t["train_loss"])
    assert t["stopped"] == "all 3 epochs" and t["capped"] is False and 1 <= t["best_epoch"] <= 3
    capped = evaluate(task, "baselines.learned:Vanilla", {**cfg, "max_minutes": 1e-6}, n_boot=10)
    assert capped.extra["training"]["capped"] is True and capped.extra["training"]["epochs_run"] == 1
    rows = {r.config_hash: r for r in group_rows([rec, capped])[0].rows}
    marks = row_marks(list(rows.values()))
    flagged = [CAPPED in s for s in marks.symbols]
    assert sorted(flagged) == [False, True]


def test_a_row_whose_seeds_come_from_two_commits_is_marked(task) -> None:
    a = evaluate(task, "baselines.constant:SensorConstant", n_boot=10, seed=0)
    b = dataclasses.replace(evaluate(task, "baselines.constant:SensorConstant", n_boot=10, seed=1), git_commit="0" * 40)
    row = group_rows([a, b])[0].rows[0]
    assert len(row.commits) == 2 and MIXED_COMMITS in row_marks([row]).symbols[0]
    same = group_rows([a, dataclasses.replace(b, git_commit=a.git_commit)])[0].rows[0]
    assert MIXED_COMMITS not in row_marks([same]).symbols[0]


def test_a_plan_entry_runs_under_a_control_named_like_its_records(tmp_path: Path) -> None:
    raw = {"tasks": ["t"], "model": [
        {"name": "RigPose", "model": "baselines.rig_pose:RigPose"},
        {"name": "RigPose (control: shuffled target)", "model": "baselines.rig_pose:RigPose",
         "control": "shuffled-target"}]}
    plan = parse_plan(raw)
    jobs = plan_jobs(plan, tmp_path, {"t": "ab" * 32}, {})
    assert [j.control for j in jobs] == ["", "shuffled-target"]
    assert jobs[0].path != jobs[1].path
    with pytest.raises(ConfigError, match=r"model\[1\]: name: a control's entry is named like its records"):
        parse_plan({**raw, "model": [raw["model"][0], {**raw["model"][1], "name": "RigPose shuffled"}]})
    with pytest.raises(ConfigError, match=r"model\[1\]: control: expected one of"):
        parse_plan({**raw, "model": [raw["model"][0], {**raw["model"][1], "control": "nope"}]})


def test_a_submission_below_the_reference_is_marked(task) -> None:
    from oostraj_bench.board.marks import BEATS_REFERENCE
    from oostraj_bench.evaluation.harness import evaluate_reference

    ref = evaluate_reference(task, n_boot=10)
    floor = evaluate(task, "baselines.constant:MeanBox", n_boot=10)
    sub = dataclasses.replace(floor, name="Copy", model="tests.copy:Copy")          # the floor, as a submission
    boards = group_rows([ref, sub])
    rows = boards[0].rows
    assert BEATS_REFERENCE not in [s for syms in row_marks(rows).symbols for s in syms]
    scaled = dataclasses.replace(sub, score=dataclasses.replace(sub.score, per_scene={
        k: [v[0] * 1e-6, v[1]] for k, v in sub.score.per_scene.items()}))
    marks = row_marks(group_rows([ref, scaled])[0].rows)
    assert any(BEATS_REFERENCE in syms for syms in marks.symbols)
    assert any(n.startswith(f"{BEATS_REFERENCE} below the true-camera reference") for n in marks.notes)
