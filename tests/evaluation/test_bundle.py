"""Submission bundles: ``oostraj submit`` writes one, ``oostraj verify BUNDLE`` re-scores it on a
fresh copy of the data, from the bundle's own checkpoint or predictions file."""

from __future__ import annotations

import json
import shutil
import tomllib
from pathlib import Path

import pytest

from conftest import meanbox_predictions_file
from oostraj_bench.cli import main

TASK = "tiny-test"


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def fresh_data(tiny_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Another copy of the task's data, as a maintainer has it."""
    out = tmp_path_factory.mktemp("maintainer") / "data"
    shutil.copytree(tiny_dataset, out)
    return out


def test_a_model_bundle_round_trip(tiny_dataset: Path, fresh_data: Path, tmp_path: Path, capsys) -> None:
    card = tmp_path / "card.toml"
    card.write_text('name = "MyRig"\nauthors = "A. Tester"\ndescription = "the rig, the pose per window"\n'
                    'inputs_used = "target_sensor, context_sensor, context_box"\ncode = "https://example.org"\n'
                    'licence = "MIT"\n')
    bundle = tmp_path / "bundle"
    code, out, err = _run(capsys, "submit", "--task", TASK, "--data", str(tiny_dataset), "--model",
                          "baselines.rig_pose:RigPose", "--seeds", "0,1", "--card", str(card), "--out", str(bundle),
                          "--n-boot", "40", "--no-progress")
    assert code == 0, err
    assert "fill in" not in err
    assert sorted(p.name for p in (bundle / "checkpoints").iterdir()) == ["seed0", "seed1"]
    assert len(list((bundle / "records").glob("*__MyRig__*.json"))) == 2
    sub = tomllib.loads((bundle / "submission.toml").read_text())
    assert sub["authors"] == "A. Tester" and sub["model"] == "baselines.rig_pose:RigPose" and sub["seeds"] == "0,1"
    assert sub["training_compute"]["fit_cpu_s"] > 0 and sub["parameter_count"] == -1 and TASK in sub["training_data"]
    env = json.loads((bundle / "environment.json").read_text())
    assert {"stack", "numpy_dispatch", "python", "git_commit", "oostraj_bench"} <= set(env)
    code, out, err = _run(capsys, "verify", str(bundle), "--data", f"{TASK}={fresh_data}", "--no-progress")
    assert code == 0, out + err
    assert out.count(" checkpoint ") == 2 and "2 of 2 records verified" in out
    # another model's bytes in the bundle's checkpoint: refused; a missing one: gone
    model_json = bundle / "checkpoints" / "seed1" / "model.json"
    model_json.write_text(model_json.read_text().replace('"height_m": ', '"height_m": 1', 1))
    code, out, _ = _run(capsys, "verify", str(bundle), "--data", f"{TASK}={fresh_data}", "--no-progress")
    assert code == 2 and "is not the one the record scored" in out
    shutil.rmtree(bundle / "checkpoints" / "seed1")
    code, out, _ = _run(capsys, "verify", str(bundle), "--data", f"{TASK}={fresh_data}", "--no-progress")
    assert code == 2 and "its checkpoint is gone" in out
    # a bundle is written once
    code, _, err = _run(capsys, "submit", "--task", TASK, "--data", str(tiny_dataset), "--model",
                        "baselines.constant:MeanBox", "--out", str(bundle), "--no-progress")
    assert code == 2 and "already exists" in err


def test_a_predictions_bundle_round_trip(tiny_task, tiny_dataset: Path, fresh_data: Path, tmp_path: Path,
                                         capsys) -> None:
    file = meanbox_predictions_file(tiny_task, tmp_path / "mine.npz")
    bundle = tmp_path / "bundle"
    code, _, err = _run(capsys, "submit", "--task", TASK, "--data", str(tiny_dataset), "--predictions", str(file),
                        "--out", str(bundle), "--n-boot", "40", "--no-progress")
    assert code == 0 and "fill in name, authors, description" in err
    assert (bundle / "predictions" / "mine.npz").read_bytes() == file.read_bytes()
    file.unlink()                                        # the bundle's own copy is scored
    code, out, err = _run(capsys, "verify", str(bundle), "--data", f"{TASK}={fresh_data}", "--no-progress")
    assert code == 0 and " predictions " in out, out + err
    code, _, err = _run(capsys, "submit", "--task", TASK, "--data", str(tiny_dataset), "--predictions",
                        str(tmp_path / "none.npz"), "--out", str(tmp_path / "b2"), "--no-progress")
    assert code == 2 and "none.npz: no such file" in err and not (tmp_path / "b2").exists()
    code, _, err = _run(capsys, "submit", "--task", TASK, "--data", str(tiny_dataset), "--predictions", str(bundle /
                        "predictions" / "mine.npz"), "--seeds", "0,1", "--out", str(tmp_path / "b3"), "--no-progress")
    assert code == 2 and "go with --model only" in err
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nmotto = "fast"\n')
    code, _, err = _run(capsys, "submit", "--task", TASK, "--data", str(tiny_dataset), "--model",
                        "baselines.constant:MeanBox", "--card", str(bad), "--out", str(tmp_path / "b4"), "--no-progress")
    assert code == 2 and "unknown key 'motto'" in err and not (tmp_path / "b4").exists()
