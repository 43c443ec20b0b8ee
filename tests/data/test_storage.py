"""Dataset storage: round trip, content hash, corruption and schema violations, atomicity."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from conftest import synthetic_dataset
from oostraj_bench.infra.errors import DataError
from oostraj_bench.data.storage import Dataset, read_dataset, write_dataset


def test_round_trip_and_hash(tmp_path: Path) -> None:
    p = synthetic_dataset(tmp_path / "a")
    ds = read_dataset(p)
    assert ds.meta.content_hash and len(ds.meta.content_hash) == 64
    assert ds.tracks.num_rows == 3 * 6 * 60 and ds.agents.num_rows == 18 and ds.cameras.num_rows == 3
    q = synthetic_dataset(tmp_path / "b")
    for f in ("agents.parquet", "tracks.parquet", "cameras.parquet", "dataset.json"):
        assert (p / f).read_bytes() == (q / f).read_bytes(), f


def test_corrupted_parquet_is_one_clear_error(tmp_path: Path) -> None:
    p = synthetic_dataset(tmp_path / "a")
    blob = bytearray((p / "tracks.parquet").read_bytes())
    (p / "tracks.parquet").write_bytes(bytes(blob[: len(blob) // 2]))
    with pytest.raises(DataError, match="tracks.parquet: its bytes differ from those dataset.json records"):
        read_dataset(p)  # the hash is checked before anything is parsed
    with pytest.raises(DataError, match="tracks.parquet: not a readable Parquet file"):
        read_dataset(p, verify_hash=False)


def test_one_flipped_byte_is_refused_naming_the_file(tmp_path: Path) -> None:
    """Issue 22: one flipped byte in a table file: refused in one line naming the file, before use;
    a dataset written before the per-file digests still fails on the whole data hash."""
    p = synthetic_dataset(tmp_path / "a")
    f = p / "cameras.parquet"
    blob = bytearray(f.read_bytes())
    blob[len(blob) // 2] ^= 0x01
    f.write_bytes(bytes(blob))
    with pytest.raises(DataError) as err:
        read_dataset(p)
    assert str(err.value).startswith(f"{f}: its bytes differ") and "\n" not in str(err.value)
    meta = json.loads((p / "dataset.json").read_text())
    del meta["file_digests"]
    (p / "dataset.json").write_text(json.dumps(meta))
    with pytest.raises(DataError, match="data_hash does not match the Parquet files"):
        read_dataset(p)


def test_edited_parquet_fails_the_hash(tmp_path: Path) -> None:
    p = synthetic_dataset(tmp_path / "a")
    ds = read_dataset(p)
    other = synthetic_dataset(tmp_path / "b", noise_m=1.0)
    (p / "tracks.parquet").write_bytes((other / "tracks.parquet").read_bytes())
    with pytest.raises(DataError, match="tracks.parquet: its bytes differ"):
        read_dataset(p)
    assert ds.meta.content_hash != read_dataset(other).meta.content_hash


def test_missing_files_and_bad_meta(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="dataset.json: not found"):
        read_dataset(tmp_path)
    p = synthetic_dataset(tmp_path / "a")
    meta = json.loads((p / "dataset.json").read_text())
    meta["source"] = "Carla 0.9"
    (p / "dataset.json").write_text(json.dumps(meta))
    with pytest.raises(DataError, match="source: expected a source name"):
        read_dataset(p)
    (p / "dataset.json").write_text("{not json")
    with pytest.raises(DataError, match="dataset.json: not valid JSON"):
        read_dataset(p)
    # issue 22: a deleted cameras.parquet was "a hash mismatch"; it is named
    q = synthetic_dataset(tmp_path / "b")
    (q / "cameras.parquet").unlink()
    with pytest.raises(DataError, match=r"cameras.parquet: not found \(dataset.json's camera mode is 'static'"):
        read_dataset(q)


def test_schema_violation_writes_nothing(tmp_path: Path) -> None:
    ds = read_dataset(synthetic_dataset(tmp_path / "a"))
    bad = Dataset(ds.meta, ds.agents, ds.tracks.drop_columns(["visible"]), ds.cameras)
    with pytest.raises(DataError, match="missing column 'visible'"):
        write_dataset(tmp_path / "out", bad)
    assert not (tmp_path / "out").exists()
    assert not [q for q in tmp_path.iterdir() if q.name.startswith(".out")], "no temporary left behind"
    wrong = ds.tracks.set_column(ds.tracks.schema.get_field_index("frame"), "frame",
                                 pa.array(np.zeros(ds.tracks.num_rows), pa.float64()))
    with pytest.raises(DataError, match="column 'frame': expected type int32"):
        write_dataset(tmp_path / "out", Dataset(ds.meta, ds.agents, wrong, ds.cameras))


def test_split_overlap_is_refused(tmp_path: Path) -> None:
    ds = read_dataset(synthetic_dataset(tmp_path / "a"))
    ds.meta.splits["test"] = ds.meta.splits["test"] + ds.meta.splits["train"]
    with pytest.raises(DataError, match="is in both"):
        write_dataset(tmp_path / "out", ds)


def test_existing_target_is_kept_unless_overwrite(tmp_path: Path) -> None:
    p = synthetic_dataset(tmp_path / "a")
    ds = read_dataset(p)
    with pytest.raises(FileExistsError):
        write_dataset(p, ds)
    write_dataset(p, ds, overwrite=True)
    assert read_dataset(p).meta.content_hash == ds.meta.content_hash


def test_the_stored_settings_are_typed_and_checked_at_read_time(tmp_path: Path) -> None:
    """Issue 14: dataset.json's settings are parsed once, typed; a bad one fails when the dataset is
    read, naming its key; the image size, stored twice, must agree."""
    import dataclasses

    ds = read_dataset(synthetic_dataset(tmp_path / "a"))
    m = ds.meta
    assert m.image_size == (1280, 720) and m.task_seed == 0 and m.gps_noise is None
    assert m.window_spec.t_obs == 100 and m.visibility.max_occlusion == 0.5  # the defaults of an empty config
    # a camera of another size than extra.image_size: refused
    bad = dataclasses.replace(ds, meta=dataclasses.replace(m, extra={**m.extra, "image_size": [1920, 1080]}))
    write_dataset(tmp_path / "b", bad)
    with pytest.raises(DataError, match=r"cameras.parquet: a camera of 1280x720 px, but dataset.json extra.image_size "
                                        r"is 1920x1080"):
        read_dataset(tmp_path / "b")
    # bad stored settings, each named at read time
    for key, value, match in (("config", {"windows": {"t_obs": 0}}, "windows.t_obs"),
                              ("config", {"task": {"seed": -1}}, "config.task.seed"),
                              ("config", {"visibility": {"max_occlusion": 2.0}}, "visibility.max_occlusion"),
                              ("noise", {"gps": {"sigma_white_m": -1.0}}, "noise.gps.sigma_white_m"),
                              ("extra", {"image_size": [0, 720]}, "extra.image_size")):
        d = tmp_path / f"bad-{key}-{match}"
        write_dataset(d, dataclasses.replace(ds, meta=dataclasses.replace(m, **{key: value})))
        with pytest.raises(DataError, match=match) as exc:
            read_dataset(d, verify_hash=False)
        assert "dataset.json" in str(exc.value) and "\n" not in str(exc.value)


def test_overwrite_replaces_only_a_dataset(tmp_path: Path) -> None:
    """Issue 22: a directory of other files, or a file, at the target is refused, never deleted;
    an empty directory is written into without ``overwrite``."""
    from oostraj_bench.infra.errors import ConfigError

    ds = read_dataset(synthetic_dataset(tmp_path / "a"))
    other = tmp_path / "other"
    other.mkdir()
    (other / "thesis.tex").write_text("x")
    (other / "dataset.json").write_text("{}")   # a dataset.json beside foreign files is not a dataset
    with pytest.raises(ConfigError, match="not a dataset oostraj wrote"):
        write_dataset(other, ds, overwrite=True)
    assert (other / "thesis.tex").read_text() == "x"
    empty = tmp_path / "empty"
    empty.mkdir()
    write_dataset(empty, ds)
    assert read_dataset(empty).meta.content_hash == ds.meta.content_hash


def test_a_full_disk_is_one_line_and_keeps_the_old_dataset(tmp_path: Path) -> None:
    """Issue 22: a write the disk refuses (here a file-size limit, ``ulimit -f``: the same EFBIG/
    ENOSPC path as a full disk) is one line, leaves nothing half-written, and the old dataset at
    the target stays intact."""
    import resource
    import subprocess
    import sys

    src = synthetic_dataset(tmp_path / "src")
    old = synthetic_dataset(tmp_path / "old", noise_m=1.0)
    before = read_dataset(old).meta.content_hash
    script = ("import sys\nfrom oostraj_bench.data.storage import read_dataset, write_dataset\n"
              "from oostraj_bench.infra.errors import OostrajError\n"
              "try:\n    write_dataset(sys.argv[2], read_dataset(sys.argv[1]), overwrite=True)\n"
              "except OostrajError as e:\n    print(e, file=sys.stderr); sys.exit(2)\n")
    limit = 16 * 1024   # bytes: less than the tracks table

    def cap() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    proc = subprocess.run([sys.executable, "-c", script, str(src), str(old)], preexec_fn=cap,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "not written" in proc.stderr and "Traceback" not in proc.stderr
    assert read_dataset(old).meta.content_hash == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old", "src"], "a temporary was left"
