"""Property-based fuzzing of what reads files from outside (issue 22): the Vi-Fi, JRDB and pickle
importers and the predictions-file reader, each started from a valid fixture in its real format
and mutated by hypothesis (bytes flipped, files cut short, JSON values replaced, CSV lines
garbled). Every case either reads, or fails with one line (an :class:`OostrajError`, the CLI's
exit 2) and writes nothing: never a traceback of another kind, never a partial dataset.

Cases per test: ``FUZZ_EXAMPLES`` (README states the total a suite run makes).
"""

from __future__ import annotations

import datetime as dt
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from oostraj_bench.data.storage import read_dataset
from oostraj_bench.datasets.registry import run_import
from oostraj_bench.datasets.oostraj_pkl import export_oostraj_pkl
from oostraj_bench.evaluation.submission import read_predictions
from oostraj_bench.infra.errors import OostrajError
from real_fixtures import NY, import_config, write_jrdb, write_vifi_sequence

FUZZ_EXAMPLES = int(os.environ.get("OOSTRAJ_FUZZ_EXAMPLES", "25"))   # a longer run: set it higher
FUZZ = settings(max_examples=FUZZ_EXAMPLES, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

JSON_VALUES = st.recursive(st.none() | st.booleans() | st.integers(-10**12, 10**12) | st.floats(allow_nan=True)
                           | st.text(max_size=8), lambda kids: st.lists(kids, max_size=3)
                           | st.dictionaries(st.text(max_size=5), kids, max_size=3), max_leaves=6)


def _paths(obj: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path (a tuple of keys and indices) to a value inside a JSON document."""
    out = [prefix] if prefix else []
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj[:4]):   # the first few items of long lists
            out += _paths(v, prefix + (i,))
    return out


def _replace(obj: Any, path: tuple, value: Any) -> Any:
    if not path:
        return value
    head, rest = path[0], path[1:]
    if isinstance(obj, dict):
        return {**obj, head: _replace(obj[head], rest, value)}
    return [_replace(v, rest, value) if i == head else v for i, v in enumerate(obj)]


@st.composite
def byte_mutation(draw, n: int) -> Callable[[bytes], bytes]:
    """Flip a byte, cut the file short, or splice random bytes in (positions drawn over ``n`` bytes)."""
    kind = draw(st.sampled_from(["flip", "cut", "splice"]))
    at = draw(st.integers(0, max(n - 1, 0)))
    if kind == "flip":
        bit = draw(st.integers(0, 7))
        return lambda b: b[:at] + bytes([b[at] ^ (1 << bit)]) + b[at + 1:] if at < len(b) else b
    if kind == "cut":
        return lambda b: b[:at]
    junk = draw(st.binary(min_size=1, max_size=16))
    return lambda b: b[:at] + junk + b[at:]


@st.composite
def json_mutation(draw, doc: Any) -> Any:
    """``doc`` with one value (at a drawn path) replaced by drawn JSON, or a key removed."""
    paths = _paths(doc)
    path = draw(st.sampled_from(paths))
    if draw(st.booleans()) and path and isinstance(path[-1], str):
        parent = path[:-1]
        def drop(obj: Any, p: tuple) -> Any:
            if not p:
                return {k: v for k, v in obj.items() if k != path[-1]}
            if isinstance(obj, dict):
                return {**obj, p[0]: drop(obj[p[0]], p[1:])}
            return [drop(v, p[1:]) if i == p[0] else v for i, v in enumerate(obj)]
        return drop(doc, parent)
    return _replace(doc, path, draw(JSON_VALUES))


def _mutate_bytes(path: Path, data: st.DataObject) -> None:
    """Rewrite ``path`` with one drawn :func:`byte_mutation` of its bytes."""
    path.write_bytes(data.draw(byte_mutation(path.stat().st_size))(path.read_bytes()))


def _mutate_json(path: Path, data: st.DataObject) -> None:
    """Rewrite the JSON file ``path`` with one drawn :func:`json_mutation` of its document."""
    path.write_text(json.dumps(data.draw(json_mutation(json.loads(path.read_text())))))


def _expect_clean(run: Callable[[Path], Any], work: Path) -> None:
    """``run(out)`` either writes a readable dataset at ``out`` or raises one line; nothing else is left."""
    out = work / "ds"
    try:
        run(out)
    except OostrajError as exc:
        assert "\n" not in str(exc) and str(exc), repr(exc)
        assert not out.exists(), "a failed import left its output"
    else:
        read_dataset(out)
    assert not [p.name for p in work.iterdir() if p.name.startswith(".ds")], "temporaries left"


@pytest.fixture(scope="module")
def vifi_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("vifi") / "vifi"
    write_vifi_sequence(root, "20211004_142803", dt.datetime(2021, 10, 4, 14, 28, 3, tzinfo=NY), 60)
    return root


@pytest.fixture(scope="module")
def jrdb_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_jrdb(tmp_path_factory.mktemp("jrdb") / "jrdb", seqs=("a",))


@pytest.fixture(scope="module")
def pkl_file(tmp_path_factory: pytest.TempPathFactory, tiny_dataset: Path) -> Path:
    path = tmp_path_factory.mktemp("pkl") / "vifi_data.pkl"
    export_oostraj_pkl(tiny_dataset, path, length=40, stride=20)
    return path


def _copy(root: Path) -> tuple[tempfile.TemporaryDirectory, Path]:
    tmp = tempfile.TemporaryDirectory()
    dst = Path(tmp.name) / root.name
    shutil.copytree(root, dst) if root.is_dir() else shutil.copy(root, dst)
    return tmp, dst


@FUZZ
@given(data=st.data())
def test_vifi_import_survives_mutated_files(vifi_root: Path, data: st.DataObject) -> None:
    tmp, root = _copy(vifi_root)
    with tmp:
        seq = next(root.iterdir())
        export = next((seq / "GND" / "vott-json-export").glob("*.json"))
        csv = next((seq / "IMU").glob("*.csv"))
        target = data.draw(st.sampled_from(["export-json", "export-bytes", "imu-bytes", "imu-line"]))
        if target == "export-json":
            _mutate_json(export, data)
        elif target == "export-bytes":
            _mutate_bytes(export, data)
        elif target == "imu-bytes":
            _mutate_bytes(csv, data)
        else:
            lines = csv.read_text().splitlines()
            k = data.draw(st.integers(0, len(lines) - 1))
            lines[k] = data.draw(st.text(alphabet=st.characters(codec="utf-8"), max_size=40))
            csv.write_text("\n".join(lines) + "\n")
        _expect_clean(lambda out: run_import("vifi", root, out, import_config("vifi"), progress=False), Path(tmp.name))


@FUZZ
@given(data=st.data())
def test_jrdb_import_survives_mutated_files(jrdb_root: Path, data: st.DataObject) -> None:
    tmp, root = _copy(jrdb_root)
    with tmp:
        files = sorted((root / "labels").rglob("*.json"))
        f = data.draw(st.sampled_from(files))
        (_mutate_json if data.draw(st.booleans()) else _mutate_bytes)(f, data)
        _expect_clean(lambda out: run_import("jrdb", root, out, import_config("jrdb"), progress=False), Path(tmp.name))


@FUZZ
@given(data=st.data())
def test_pickle_import_survives_mutated_bytes(pkl_file: Path, data: st.DataObject) -> None:
    tmp, path = _copy(pkl_file)
    with tmp:
        _mutate_bytes(path, data)
        cfg = import_config("vifi")
        cfg["windows"] = {**cfg["windows"], "t_obs": 20, "t_pred": 20}
        _expect_clean(lambda out: run_import("oostraj-pkl", path, out, cfg, kind="vifi", progress=False), Path(tmp.name))


@pytest.fixture(scope="module")
def predictions(tiny_task, tmp_path_factory: pytest.TempPathFactory) -> Path:
    inputs = tiny_task.test.inputs
    B, T = inputs.target_sensor.shape[:2]
    path = tmp_path_factory.mktemp("pred") / "mine.npz"
    np.savez(path, task_hash=np.array(tiny_task.dataset.meta.content_hash), window_id=inputs.window_id.astype(str),
             denoised_box=np.full((B, T, 4), 10.0), future_box=np.full((B, inputs.horizon, 4), 10.0))
    return path


@FUZZ
@given(data=st.data())
def test_predictions_reader_survives_mutated_bytes(tiny_task, predictions: Path, data: st.DataObject) -> None:
    tmp, path = _copy(predictions)
    with tmp:
        _mutate_bytes(path, data)
        try:
            read_predictions(path, tiny_task.test.inputs, tiny_task.dataset.meta.content_hash)
        except OostrajError as exc:
            assert "\n" not in str(exc) and str(exc), repr(exc)
