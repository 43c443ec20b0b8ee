"""``oostraj verify``: a published record scored again, from its checkpoint, a refit, the reference
or its predictions file, and compared figure by figure; the verification manifest."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from conftest import meanbox_predictions_file
from oostraj_bench.cli import main
from oostraj_bench.evaluation.harness import evaluate_and_write, evaluate_reference
from oostraj_bench.evaluation.results import read_record, write_record
from oostraj_bench.evaluation.verified import read_manifest, verified_files

TASK = "tiny-test"


@pytest.fixture(scope="module")
def published(tiny_task, tiny_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A board of the tiny task as run-plan leaves it: MeanBox, SensorConstant, RigPose (its model
    kept in ``checkpoints/tiny-test/RigPose``), a control, the reference and a predictions file."""
    root = tmp_path_factory.mktemp("board")
    res = root / "results"
    evaluate_and_write(tiny_task, "baselines.constant:MeanBox", res, n_boot=40)
    evaluate_and_write(tiny_task, "baselines.constant:SensorConstant", res, n_boot=40, control="shuffled-target")
    evaluate_and_write(tiny_task, "baselines.rig_pose:RigPose", res, n_boot=40,
                       keep=root / "checkpoints" / TASK / "RigPose")
    write_record(res, evaluate_reference(tiny_task, n_boot=40))
    meanbox_predictions_file(tiny_task, res / "mine.npz")
    code = main(["score", "--task", TASK, "--data", str(tiny_dataset), "--predictions",
                 str(res / "mine.npz"), "--results", str(res), "--n-boot", "40", "--no-progress"])
    assert code == 0
    return root


def _verify(capsys, root: Path, data: Path, *extra: str, records: str | None = None) -> tuple[int, str, str]:
    code = main(["verify", records or str(root / "results"), "--data", f"{TASK}={data}", "--no-progress", *extra])
    out, err = capsys.readouterr()
    return code, out, err


def _copy(published: Path, tmp_path: Path) -> Path:
    shutil.copytree(published, tmp_path / "board")
    return tmp_path / "board"


def _row(out: str, part: str) -> str:
    return next(line for line in out.splitlines() if part in line and ".json" in line)


def test_every_kind_of_record_verifies_and_the_manifest_marks_its_bytes(published: Path, tiny_dataset: Path,
                                                                         tmp_path: Path, capsys) -> None:
    root = _copy(published, tmp_path)
    manifest = tmp_path / "verified.json"
    code, out, err = _verify(capsys, root, tiny_dataset, "--checkpoints", str(root / "checkpoints"),
                             "--write", str(manifest))
    assert code == 0, out + err
    assert "5 of 5 records verified" in out
    code, out, err = _verify(capsys, root, tiny_dataset, "--checkpoints", str(root / "checkpoints"), "--exact")
    assert code == 0 and "the predictions' digests the same" in out, out + err   # this machine: exact
    assert " checkpoint " in _row(out, "__RigPose__") and " refit " in _row(out, "__MeanBox__")
    assert " reference " in _row(out, "True-camera") and " predictions " in _row(out, "__mine__")
    assert " refit " in _row(out, "SensorConstant-control")
    assert all(_row(out, k).endswith("ok") and " same " in _row(out, k) for k in ("__RigPose__", "__mine__"))
    marked = verified_files(root / "results", manifest)
    assert len(marked) == 5 and {e["how"] for e in marked.values()} == {"checkpoint", "refit", "reference",
                                                                         "predictions"}
    # a record changed after it was verified (one byte of whitespace) loses its mark
    path = next((root / "results").glob("*__MeanBox__*"))
    path.write_text(path.read_text() + " ")
    assert path.name not in verified_files(root / "results", manifest) and len(read_manifest(manifest)) == 5


def _scaled(path: Path, factor: float) -> None:
    """Every float of the record's score scaled alike: a consistent edit the board's self-check passes."""
    def scale(x):
        if isinstance(x, dict):
            return {k: v if k in ("n_windows", "n_scenes") else scale(v) for k, v in x.items()}
        if isinstance(x, list):
            return [scale(v) for v in x]
        return x * factor if isinstance(x, float) else x
    raw = json.loads(path.read_text())
    raw["score"] = scale(raw["score"])
    path.write_text(json.dumps(raw))


def test_a_record_edited_even_consistently_fails(published: Path, tiny_dataset: Path, tmp_path: Path, capsys) -> None:
    root = _copy(published, tmp_path)
    path = next((root / "results").glob("*__MeanBox__*"))
    _scaled(path, 0.5)
    assert main(["leaderboard", "--results", str(root / "results")]) == 0
    assert "refused" not in capsys.readouterr().err                       # it agrees with itself...
    code, out, _ = _verify(capsys, root, tiny_dataset, records=str(path))
    assert code == 1 and "MISMATCH (score." in _row(out, "__MeanBox__")   # ...but not with its model
    shutil.copy(published / "results" / path.name, path)
    _scaled(path, 1.0 + 1e-5)   # within the cross-machine tolerance (1e-3), not the same machine's
    assert _verify(capsys, root, tiny_dataset, records=str(path))[0] == 0
    code, out, _ = _verify(capsys, root, tiny_dataset, "--exact", records=str(path))
    assert code == 1 and "MISMATCH (score." in _row(out, "__MeanBox__")
    raw = json.loads((published / "results" / path.name).read_text())
    raw["extra"]["examples"][0]["denoised"][0][0] += 3.0                  # the kept boxes alone
    path.write_text(json.dumps(raw))
    code, out, _ = _verify(capsys, root, tiny_dataset, records=str(path))
    assert code == 1 and "MISMATCH (the example boxes)" in _row(out, "__MeanBox__")


def test_a_record_that_cannot_be_rerun_is_one_line_and_exit_2(published: Path, tiny_dataset: Path, tmp_path: Path,
                                                              capsys) -> None:
    root = _copy(published, tmp_path)
    res = root / "results"
    # the model no longer imports
    path = next(res.glob("*__MeanBox__*"))
    raw = json.loads(path.read_text())
    raw["model"] = "baselines.gone:Nothing"
    path.unlink()
    gone = res / read_record_from(raw, res).filename()
    gone.write_text(json.dumps(raw))
    code, out, _ = _verify(capsys, root, tiny_dataset, records=str(gone))
    assert code == 2 and "error:" in _row(out, "__MeanBox__") and "baselines.gone" in _row(out, "__MeanBox__")
    # no data for the task
    code = main(["verify", str(gone), "--no-progress"])
    out = capsys.readouterr().out
    assert code == 2 and f"no data for {TASK} (pass --data {TASK}=DIR)" in out
    # the checkpoint is gone, or is another model's bytes
    rig = next(res.glob("*__RigPose__*"))
    model_json = root / "checkpoints" / TASK / "RigPose" / "model.json"
    model_json.write_text(model_json.read_text().replace('"height_m": ', '"height_m": 1', 1))   # another rig
    code, out, _ = _verify(capsys, root, tiny_dataset, "--checkpoints", str(root / "checkpoints"), records=str(rig))
    assert code == 2 and "is not the one the record scored" in _row(out, "__RigPose__")
    shutil.rmtree(root / "checkpoints" / TASK / "RigPose")
    code, out, _ = _verify(capsys, root, tiny_dataset, "--checkpoints", str(root / "checkpoints"), records=str(rig))
    assert code == 2 and "its checkpoint is gone" in _row(out, "__RigPose__")
    # the predictions file is gone
    (res / "mine.npz").unlink()
    code, out, _ = _verify(capsys, root, tiny_dataset, records=str(next(res.glob("*__mine__*"))))
    assert code == 2 and "its predictions file" in _row(out, "__mine__") and "is gone" in _row(out, "__mine__")


def read_record_from(raw: dict, directory: Path):
    """The record of a JSON object (written to a scratch file and read back)."""
    scratch = directory / "scratch.tmp"
    scratch.write_text(json.dumps(raw))
    try:
        return read_record(scratch)
    finally:
        scratch.unlink()


def test_data_of_other_bytes_is_refused(published: Path, tiny_dataset: Path, tmp_path: Path, capsys) -> None:
    root = _copy(published, tmp_path)
    path = next((root / "results").glob("*__MeanBox__*"))
    raw = json.loads(path.read_text())
    raw["task_hash"] = "f" * 64
    path.unlink()
    other = root / "results" / read_record_from(raw, root / "results").filename()
    other.write_text(json.dumps(raw))
    code, out, _ = _verify(capsys, root, tiny_dataset, records=str(other))
    assert code == 2 and "the record's ffffffffffff" in _row(out, "__MeanBox__")
