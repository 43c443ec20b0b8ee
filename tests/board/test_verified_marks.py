"""The board marks the rows whose records the verification manifest lists, by the records' bytes."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from oostraj_bench.cli import main
from oostraj_bench.evaluation.harness import evaluate_and_write
from oostraj_bench.evaluation.verified import MANIFEST_FORMAT, file_digest


@pytest.fixture(scope="module")
def board(tiny_task, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("marks")
    for model in ("baselines.constant:MeanBox", "baselines.constant:SensorConstant"):
        evaluate_and_write(tiny_task, model, root / "results", n_boot=30)
    evaluate_and_write(tiny_task, "baselines.constant:SensorConstant", root / "results", n_boot=30, seed=1)
    return root


def _render(capsys, root: Path, *extra: str) -> tuple[int, str, str]:
    code = main(["leaderboard", "--results", str(root / "results"), *extra])
    out, err = capsys.readouterr()
    return code, out, err


def _line(out: str, name: str) -> str:
    return next(line for line in out.splitlines() if line.startswith(f"| {name} <code>"))


def test_rows_are_marked_by_the_bytes_the_manifest_lists(board: Path, tmp_path: Path, capsys) -> None:
    root = tmp_path / "b"
    shutil.copytree(board, root)
    code, out, _ = _render(capsys, root)
    assert code == 0 and "✓" not in _line(out, "SensorConstant")               # no manifest: self-reported
    files = sorted((root / "results").glob("*.json"))
    sensor = [p for p in files if "SensorConstant" in p.name]
    entries = {file_digest(p): {"file": p.name, "how": "refit"} for p in files if p not in sensor[1:]}
    (root / "verified.json").write_text(json.dumps({"format": MANIFEST_FORMAT, "records": entries}))
    code, out, _ = _render(capsys, root)                                       # found beside the results
    assert "✓1/2" in _line(out, "SensorConstant") and "✓ verified" in out
    assert "✓" in _line(out, "MeanBox (floor, not a submission)")
    # a record changed after its verification loses the mark; one that claims the mark is refused
    meanbox = next(p for p in files if "MeanBox" in p.name)
    raw = json.loads(meanbox.read_text())
    raw["extra"]["verified"] = {"how": "refit"}
    meanbox.write_text(json.dumps(raw))
    code, out, err = _render(capsys, root)
    assert "extra.verified: the board marks a verified record" in err and "| MeanBox" not in out
    code, _, err = _render(capsys, root, "--verified", str(tmp_path / "none.json"))
    assert code == 2 and "no such verification manifest" in err
    (root / "verified.json").write_text("{}")
    code, _, err = _render(capsys, root)
    assert code == 2 and "not a verification manifest" in err
