"""Submitting predictions as a file: export a split's inputs, read a predictions file back,
validate it strictly against the task's windows.

``export_inputs`` writes an ``.npz`` with every :class:`~oostraj_bench.windows.Inputs` array,
the windows' ids and the task's content hash (no truth at all); ``load_inputs`` reads it back as
``(Inputs, task_hash)`` for a submitter's own code. A predictions file is an ``.npz``
with ``task_hash``, ``window_id`` (B,) and ``denoised_box`` (B, T_obs, 4), ``future_box``
(B, T_pred, 4) or (B, K, T_pred, 4), optional ``future_prob`` (B, K) and ``denoised_world``
(B, T_obs, 2); or a Parquet file with one row per window (``window_id`` and the same arrays
flattened into list columns) and ``task_hash`` in the schema metadata. Files are read without
pickle.
"""

from __future__ import annotations

import dataclasses
import io
import zipfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from oostraj_bench.atomic import write_bytes_atomic
from oostraj_bench.errors import DataError
from oostraj_bench.protocol import Prediction, validate_prediction
from oostraj_bench.windows import Inputs

ARRAYS = ("denoised_box", "future_box", "future_prob", "denoised_world")


def export_inputs(inputs: Inputs, task_hash: str, path: str | Path) -> Path:
    """Write ``inputs`` (no truth) with their window ids and the task hash to ``path`` (.npz)."""
    out = Path(path)
    if out.suffix != ".npz":
        raise DataError(f"--out {out}: expected a .npz file")
    arrays: dict[str, np.ndarray] = {"task_hash": np.array(task_hash), "window_id": inputs.window_id.astype(str)}
    for f in dataclasses.fields(inputs):
        v = getattr(inputs, f.name)
        arrays[f.name] = v.astype(str) if isinstance(v, np.ndarray) and v.dtype == object else np.asarray(v)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    write_bytes_atomic(out, buf.getvalue())
    return out


#: The scalar fields of :class:`Inputs` and how :func:`load_inputs` restores each from its 0-d or
#: 1-d array.
_SCALARS = {"dt": lambda a: float(a), "horizon": lambda a: int(a), "image_size": lambda a: tuple(int(v) for v in a)}
_SCALAR_SHAPES = {"dt": (), "horizon": (), "image_size": (2,)}


def load_inputs(path: str | Path) -> tuple[Inputs, str]:
    """Read an inputs file written by :func:`export_inputs` (``oostraj export-inputs``) back.

    Returns:
        ``(inputs, task_hash)``: the :class:`Inputs` with their original types (string arrays
        as object arrays of ``str``, ``dt`` a float, ``horizon`` an int, ``image_size`` a tuple
        of two ints), and the content hash of the task's data, to put in the predictions file.

    Raises:
        DataError: the file is unreadable without pickle, lacks a field, has an unknown one, or
            its ``window_id`` does not match its windows.
    """
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise DataError(f"{p}: not a readable .npz file without pickle ({exc})") from None
    names = [f.name for f in dataclasses.fields(Inputs)]
    for key in ("task_hash", "window_id", *names):
        if key not in data:
            raise DataError(f"{p}: missing array {key!r} (not an inputs file written by 'oostraj export-inputs')")
    extra = sorted(set(data) - {"task_hash", "window_id", *names})
    if extra:
        raise DataError(f"{p}: unexpected array {extra[0]!r} (not an inputs file written by 'oostraj export-inputs')")
    kw: dict[str, object] = {}
    for name in names:
        arr = data[name]
        if name in _SCALARS:
            if arr.shape != _SCALAR_SHAPES[name]:
                raise DataError(f"{p}: {name}: expected shape {_SCALAR_SHAPES[name]}, got {arr.shape}")
            kw[name] = _SCALARS[name](arr)
        else:
            kw[name] = arr.astype(object) if arr.dtype.kind == "U" else arr
    inputs = Inputs(**kw)
    if data["window_id"].shape != (len(inputs),) or (data["window_id"] != inputs.window_id.astype(str)).any():
        raise DataError(f"{p}: window_id does not match the windows' scene_id, start and target_id")
    return inputs, str(data["task_hash"])


def _read_npz(path: Path) -> tuple[str, np.ndarray, dict[str, np.ndarray]]:
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise DataError(f"{path}: not a readable .npz file without pickle ({exc})") from None
    for key in ("task_hash", "window_id", "denoised_box", "future_box"):
        if key not in data:
            raise DataError(f"{path}: missing array {key!r}")
    extra = sorted(set(data) - {"task_hash", "window_id", *ARRAYS})
    if extra:
        raise DataError(f"{path}: unexpected array {extra[0]!r}")
    return str(data["task_hash"]), data["window_id"], {k: data[k] for k in ARRAYS if k in data}


def _number_lists(table: pa.Table, key: str, path: Path) -> pa.Array:
    """Column ``key`` of ``table`` as one list array whose values are plain numbers (floating or
    integer); nested lists, strings, booleans or null windows: a one-line :class:`DataError`."""
    col = table.column(key).combine_chunks()
    kinds = (pa.types.is_list, pa.types.is_large_list, pa.types.is_fixed_size_list)
    if not any(is_kind(col.type) for is_kind in kinds):
        raise DataError(f"{path}: column {key!r}: expected a list of numbers per window, got {col.type}")
    value = col.type.value_type
    if not (pa.types.is_floating(value) or pa.types.is_integer(value)):
        raise DataError(f"{path}: column {key!r}: expected a list of numbers (floating or integer) per window, "
                        f"got {col.type}")
    if col.null_count:
        raise DataError(f"{path}: column {key!r}: {col.null_count} windows have no list (null)")
    return col


def _read_parquet(path: Path, shapes: dict[str, tuple[int, ...]]) -> tuple[str, np.ndarray, dict[str, np.ndarray]]:
    try:
        table = pq.read_table(path)
    except (pa.ArrowException, OSError) as exc:
        raise DataError(f"{path}: not a readable Parquet file ({exc})") from None
    meta = table.schema.metadata or {}
    if b"task_hash" not in meta:
        raise DataError(f"{path}: missing schema metadata 'task_hash'")
    for key in ("window_id", "denoised_box", "future_box"):
        if key not in table.column_names:
            raise DataError(f"{path}: missing column {key!r}")
    extra = sorted(set(table.column_names) - {"window_id", *ARRAYS})
    if extra:
        raise DataError(f"{path}: unexpected column {extra[0]!r}")
    arrays = {}
    for key in ARRAYS:
        if key not in table.column_names:
            continue
        col = _number_lists(table, key, path)
        lengths = col.value_lengths().to_numpy(zero_copy_only=False) if len(col) else np.zeros(0, int)
        if len(set(lengths.tolist())) > 1:
            raise DataError(f"{path}: column {key!r}: windows have lists of different lengths")
        flat = col.flatten().to_numpy(zero_copy_only=False).astype(np.float64)
        n = len(col)
        per = int(lengths[0]) if n else 0
        size = int(np.prod(shapes[key]))
        if key == "future_prob":
            tail: tuple[int, ...] = (per,)
        elif key == "future_box" and per != size and per and per % size == 0:
            tail = (per // size,) + shapes[key]   # K modes
        elif per == size:
            tail = shapes[key]
        else:
            raise DataError(f"{path}: column {key!r}: expected {size} values per window, got {per}")
        arrays[key] = flat.reshape((n,) + tail)
    return meta[b"task_hash"].decode(), np.asarray(table.column("window_id").to_pylist(), dtype=str), arrays


def read_predictions(path: str | Path, inputs: Inputs, task_hash: str) -> Prediction:
    """Read and strictly validate a predictions file for the windows of ``inputs``.

    Every violation is a one-line :class:`DataError` or :class:`ModelError` naming it: another
    task's hash, a missing, duplicate or unknown window id, a wrong shape or dtype, a non-finite
    value. Returns the prediction in the order of ``inputs``.
    """
    p = Path(path)
    if not p.is_file():
        raise DataError(f"{p}: predictions file not found")
    T, Tp = inputs.target_sensor.shape[1], inputs.horizon
    if p.suffix == ".npz":
        got_hash, ids, arrays = _read_npz(p)
    elif p.suffix == ".parquet":
        shapes = {"denoised_box": (T, 4), "future_box": (Tp, 4), "future_prob": (), "denoised_world": (T, 2)}
        got_hash, ids, arrays = _read_parquet(p, shapes)
    else:
        raise DataError(f"{p}: expected a .npz or .parquet predictions file")
    if got_hash != task_hash:
        raise DataError(f"{p}: predictions are for data {got_hash[:12]!r}, this task's data is {task_hash[:12]!r}")
    if ids.ndim != 1 or ids.dtype.kind not in "US":
        raise DataError(f"{p}: window_id: expected a 1-D array of strings")
    want = inputs.window_id.astype(str)
    uniq, counts = np.unique(ids, return_counts=True)
    if (counts > 1).any():
        raise DataError(f"{p}: window_id {str(uniq[counts > 1][0])!r} appears {int(counts[counts > 1][0])} times")
    unknown = np.setdiff1d(uniq, want)
    if unknown.size:
        raise DataError(f"{p}: window_id {str(unknown[0])!r} is not a window of this task's split ({unknown.size} unknown)")
    missing = np.setdiff1d(want, uniq)
    if missing.size:
        raise DataError(f"{p}: {missing.size} windows missing, e.g. {str(missing[0])!r}")
    order = {w: i for i, w in enumerate(ids.tolist())}
    idx = np.array([order[w] for w in want.tolist()], dtype=np.int64)
    for key, arr in arrays.items():
        if arr.shape[:1] != ids.shape:
            raise DataError(f"{p}: {key}: expected one entry per window ({len(ids)}), got shape {arr.shape}")
    pred = Prediction(**{k: arrays[k][idx] for k in arrays})
    return validate_prediction(pred, inputs, str(p))
