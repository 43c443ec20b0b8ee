"""Records that disagree with themselves are refused by the board; the digests a record keeps of
its predictions and checkpoint."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from oostraj_bench.cli import main
from oostraj_bench.evaluation.digests import checkpoint_digest, prediction_digest
from oostraj_bench.evaluation.harness import evaluate_and_write
from oostraj_bench.evaluation.protocol import Prediction
from oostraj_bench.evaluation.record_checks import record_problem
from oostraj_bench.evaluation.results import read_record, read_records


@pytest.fixture(scope="module")
def published(tiny_task, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three honest records of the tiny task (RigPose, kept as a checkpoint, MeanBox and SensorConstant)."""
    res = tmp_path_factory.mktemp("published")
    evaluate_and_write(tiny_task, "baselines.rig_pose:RigPose", res, n_boot=50, keep=res.parent / "rigpose-ckpt")
    evaluate_and_write(tiny_task, "baselines.constant:MeanBox", res, n_boot=50)
    evaluate_and_write(tiny_task, "baselines.constant:SensorConstant", res, n_boot=50)
    return res


def _copy(published: Path, tmp_path: Path) -> tuple[Path, Path]:
    res = tmp_path / "results"
    shutil.copytree(published, res)
    return res, next(p for p in sorted(res.glob("*.json")) if "__MeanBox__" in p.name)


def _board(capsys, res: Path) -> tuple[int, str, str]:
    code = main(["leaderboard", "--results", str(res)])
    out, err = capsys.readouterr()
    return code, out, err


def test_honest_records_agree_with_themselves_and_carry_their_digests(published: Path) -> None:
    records, bad = read_records(published)
    assert len(records) == 3 and bad == []
    for p in published.glob("*.json"):
        rec = read_record(p)
        assert record_problem(rec, p.name) is None
        assert rec.extra["digests"]["predictions"].startswith("sha256:")
    rig = next(r for r in records if r.model.endswith("RigPose"))
    assert rig.extra["digests"]["checkpoint"] == checkpoint_digest(published.parent / "rigpose-ckpt")
    assert "checkpoint" not in next(r for r in records if r.model.endswith("SensorConstant")).extra["digests"]


@pytest.mark.parametrize("edit, says", [
    (lambda r: r["score"]["metrics"]["sum"].update(mean=0.01, lo=0.0, hi=0.02), "disagrees with itself"),
    (lambda r: [r["score"]["metrics"][k].update({f: r["score"]["metrics"][k][f] * 1e-4 for f in ("mean", "lo", "hi")})
                for k in ("sum", "mse_d", "mse_p")], "per-scene figures give"),
    (lambda r: r["score"]["metrics"]["mse_d"].update(mean=r["score"]["metrics"]["mse_d"]["mean"] / 2,
                                                     lo=0.0), "is not MSE-D + MSE-P"),
    (lambda r: r["score"]["per_scene"].popitem(), "scenes of"),
    (lambda r: next(iter(r["score"]["strata"]["agent_type"].values()))["ade_d"].update(mean=1e6, hi=2e6),
     "agent_type strata give"),
    (lambda r: r["extra"]["digests"].update(predictions="sha256:xyz"), "extra.digests.predictions"),
    (lambda r: r["extra"].update(digests={"weights": "sha256:" + "0" * 64}), "unknown digest"),
    (lambda r: r["score"]["metrics"]["ade_p"].update(mean=r["score"]["metrics"]["ade_p"]["hi"] + 5.0),
     "outside its interval"),
])
def test_the_board_refuses_a_record_edited_by_hand(published: Path, tmp_path: Path, capsys, edit, says) -> None:
    """MeanBox's SUM written down to 0.01 once rendered as the best row; now the board lists the
    file, one line, and renders the other record."""
    res, path = _copy(published, tmp_path)
    raw = json.loads(path.read_text())
    edit(raw)
    path.write_text(json.dumps(raw))
    code, out, err = _board(capsys, res)
    refused = [line for line in err.splitlines() if path.name in line]
    assert code == 0 and len(refused) == 1 and says in refused[0], err
    assert "SensorConstant" in out and "| MeanBox" not in out


def test_the_board_refuses_a_renamed_record(published: Path, tmp_path: Path, capsys) -> None:
    res, path = _copy(published, tmp_path)
    renamed = path.with_name(path.name.replace("__MeanBox__", "__RigPose__"))
    path.rename(renamed)
    code, out, err = _board(capsys, res)
    assert code == 0 and f"{renamed.name}: refused" in err and "its content gives" in err
    assert "| MeanBox" not in out and "| SensorConstant" in out


def test_a_consistent_edit_passes_the_self_check(published: Path, tmp_path: Path) -> None:
    """Every figure of SUM scaled alike agrees with itself: only `verify`, which scores the
    predictions again, can catch it (tests/evaluation/test_verify.py)."""
    res, path = _copy(published, tmp_path)
    raw = json.loads(path.read_text())
    scale = lambda e: e.update({k: e[k] * 0.5 for k in ("mean", "lo", "hi")})   # noqa: E731
    for k in ("sum", "mse_d", "mse_p"):
        scale(raw["score"]["metrics"][k])
        for labels in raw["score"]["strata"].values():
            for ests in labels.values():
                scale(ests[k])
    raw["score"]["per_scene"] = {s: [v[0] * 0.5, v[1]] for s, v in raw["score"]["per_scene"].items()}
    path.write_text(json.dumps(raw))
    assert record_problem(read_record(path), path.name) is None


def _pred(rng: np.random.Generator, k: int = 1) -> Prediction:
    fut = rng.normal(size=(5, k, 3, 4)).astype(np.float32) if k > 1 else rng.normal(size=(5, 3, 4)).astype(np.float32)
    prob = np.full((5, k), 1.0 / k, np.float32) if k > 1 else None
    return Prediction(denoised_box=rng.normal(size=(5, 4, 4)).astype(np.float32), future_box=fut, future_prob=prob)


def test_the_prediction_digest_is_of_the_windows_not_of_their_order() -> None:
    rng = np.random.default_rng(0)
    ids = np.array(["e", "a", "c", "b", "d"], dtype=object)
    pred = _pred(rng)
    d = prediction_digest(pred, ids)
    perm = np.array([3, 0, 4, 1, 2])
    shuffled = Prediction(denoised_box=pred.denoised_box[perm], future_box=pred.future_box[perm])
    assert prediction_digest(shuffled, ids[perm]) == d                       # the same windows, another order
    assert prediction_digest(pred, ids[perm]) != d                           # boxes given to other windows
    ulp = pred.denoised_box.copy()
    ulp[2, 1, 3] = np.nextafter(ulp[2, 1, 3], np.float32(np.inf))
    assert prediction_digest(dataclasses.replace(pred, denoised_box=ulp), ids) != d   # one float32 ulp
    wide = dataclasses.replace(pred, denoised_box=pred.denoised_box.astype(np.float64))
    assert prediction_digest(wide, ids) == d                                 # float64 of the same float32 values
    nan = pred.denoised_box.copy()
    nan[0, 0, 0] = np.float32("nan")
    neg = nan.copy()
    neg[0, 0, 0] = -np.float32("nan")
    assert prediction_digest(dataclasses.replace(pred, denoised_box=nan), ids) == prediction_digest(
        dataclasses.replace(pred, denoised_box=neg), ids)                    # one NaN
    modes = _pred(rng, k=3)
    probs = dataclasses.replace(modes, future_prob=modes.future_prob[:, ::-1] * np.float32(1.5))
    assert prediction_digest(probs, ids) != prediction_digest(modes, ids)    # the probabilities count
    with pytest.raises(ValueError, match="future_box has 4 windows"):
        prediction_digest(dataclasses.replace(pred, future_box=pred.future_box[:4]), ids)


def test_the_checkpoint_digest_covers_the_model_files_not_the_harness_note(tmp_path: Path) -> None:
    (tmp_path / "model.json").write_text('{"w": 1}')
    (tmp_path / "checkpoint.json").write_text('{"date": "today"}')
    d = checkpoint_digest(tmp_path)
    (tmp_path / "checkpoint.json").write_text('{"date": "tomorrow"}')
    assert checkpoint_digest(tmp_path) == d
    (tmp_path / "model.json").write_text('{"w": 2}')
    assert checkpoint_digest(tmp_path) != d
