"""Submitting predictions as a file: export a split's inputs, read a predictions file back,
validate it strictly against the task's windows.

The exported inputs format (``inputs.npz``, :data:`INPUTS_FORMAT_VERSION`), defined here once:
``format_version`` (0-d int), ``task_hash`` (0-d str, the task's content hash), ``split`` (0-d
str) and one array per :class:`~oostraj_bench.data.samples.Inputs` field under its own name
(``window_id`` (B,) the opaque window ids; string arrays as unicode, ``dt``/``horizon`` 0-d,
``image_size`` (2,)). Optional fields (``calib_*``, ``ego_*``) are written where not None; an
absent array means None. A train or val export with truth (``oostraj export-inputs
--with-truth``) adds one array per :class:`~oostraj_bench.data.samples.Truth` field under the prefix
``truth_`` (``truth_box_obs``, ``truth_box_future``, ``truth_world_obs``, ``truth_world_future``,
``truth_reason``, ``truth_noise_rms``, the ids ``truth_scene_id``, ``truth_start``,
``truth_target_id``, and ``truth_camera_P`` where the camera is known), row by row the same
windows; a test split's export never holds any. :func:`load_inputs` reads a file back as
``(Inputs, task_hash)`` (or ``(WindowSet, task_hash)`` with ``with_truth=True``), and
:func:`load_truth` its truth alone. A predictions file is an ``.npz``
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

from oostraj_bench.infra.atomic import write_bytes_atomic
from oostraj_bench.infra.errors import DataError
from oostraj_bench.evaluation.protocol import Prediction, validate_prediction
from oostraj_bench.data.samples import Inputs, Truth, WindowSet

ARRAYS = ("denoised_box", "future_box", "future_prob", "denoised_world")

#: The version of the exported inputs format. Version 1 (no ``format_version`` array) carried
#: ``scene_id``, ``start`` and ``target_id`` in the inputs; version 2 carries the opaque
#: ``window_id``, the optional ``calib_*`` and ``ego_*`` arrays and, for train/val, ``truth_*``.
INPUTS_FORMAT_VERSION = 2
#: The prefix of the truth arrays in an inputs file exported with truth.
TRUTH_PREFIX = "truth_"
#: The arrays of an inputs file that are not fields of :class:`Inputs` or :class:`Truth`.
_HEADER = ("format_version", "task_hash", "split")


def _optional(f: dataclasses.Field) -> bool:
    """Whether a dataclass field may be None (its default, or its annotation, says so)."""
    return f.default is None or "None" in str(f.type)


def _as_array(v) -> np.ndarray:
    return v.astype(str) if isinstance(v, np.ndarray) and v.dtype == object else np.asarray(v)


def export_inputs(inputs: Inputs, task_hash: str, path: str | Path, truth: Truth | None = None,
                  split: str | None = None) -> Path:
    """Write ``inputs`` in the exported inputs format (see the module) to ``path`` (.npz),
    atomically; with ``truth`` (train or val windows only), their truth too under ``truth_``.

    Raises:
        DataError: ``path`` is not a ``.npz``, ``truth`` is given for the test split, or
            ``truth`` does not hold one row per window of ``inputs``.
    """
    out = Path(path)
    if out.suffix != ".npz":
        raise DataError(f"--out {out}: expected a .npz file")
    if truth is not None and split == "test":
        raise DataError("the test split's truth is never exported (it is what the board scores)")
    arrays: dict[str, np.ndarray] = {"format_version": np.array(INPUTS_FORMAT_VERSION, dtype=np.int64),
                                     "task_hash": np.array(task_hash), "split": np.array(split or "")}
    for f in dataclasses.fields(inputs):
        v = getattr(inputs, f.name)
        if v is not None:
            arrays[f.name] = _as_array(v)
    if truth is not None:
        for f in dataclasses.fields(truth):
            v = getattr(truth, f.name)
            if v is None:
                continue
            if np.shape(v)[:1] != (len(inputs),):
                raise DataError(f"truth.{f.name}: expected one row per window ({len(inputs)}), got shape {np.shape(v)}")
            arrays[TRUTH_PREFIX + f.name] = _as_array(v)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    write_bytes_atomic(out, buf.getvalue())
    return out


#: The scalar fields of :class:`Inputs` and how :func:`load_inputs` restores each from its 0-d or
#: 1-d array.
_SCALARS = {"dt": lambda a: float(a), "horizon": lambda a: int(a), "image_size": lambda a: tuple(int(v) for v in a)}
_SCALAR_SHAPES = {"dt": (), "horizon": (), "image_size": (2,)}


def load_npz(path: Path) -> dict[str, np.ndarray]:
    """Every array of the ``.npz`` file ``path``, read without pickle; a file that is not a zip
    archive of ``.npy`` arrays (text, a lone ``.npy``, a truncated download), or one whose arrays
    need pickle, is a one-line :class:`DataError` saying which."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(4)
    except OSError as exc:
        raise DataError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if head[:2] != b"PK":
        what = "empty" if not head else "a .npy array, not an archive of them" if head[:4] == b"\x93NUM" else \
            f"it begins with {head!r}"
        raise DataError(f"{path}: not a .npz file (a zip archive of .npy arrays, as numpy.savez writes): {what}")
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except ValueError as exc:
        if "pickle" in str(exc):
            raise DataError(f"{path}: an array holds Python objects (pickled), which are never loaded: "
                            "store numbers and strings only") from None
        raise DataError(f"{path}: not a readable .npz file ({exc})") from None
    except (OSError, zipfile.BadZipFile, EOFError) as exc:
        raise DataError(f"{path}: not a readable .npz file ({exc})") from None


def _read_inputs_npz(p: Path) -> dict[str, np.ndarray]:
    """Every array of an exported inputs file, checked for its version and for unknown names."""
    data = load_npz(p)
    required = [f.name for f in dataclasses.fields(Inputs) if not _optional(f)]
    for key in ("task_hash", "window_id", "format_version", *required):
        if key not in data:
            raise DataError(f"{p}: missing array {key!r} (not an inputs file written by this version of "
                            "'oostraj export-inputs')")
    version = data["format_version"]
    if version.shape != () or version.dtype.kind not in "iu" or int(version) != INPUTS_FORMAT_VERSION:
        raise DataError(f"{p}: format_version {version.tolist()!r}: this oostraj reads inputs files of version "
                        f"{INPUTS_FORMAT_VERSION}; export the inputs again")
    known = {*_HEADER, *(f.name for f in dataclasses.fields(Inputs)),
             *(TRUTH_PREFIX + f.name for f in dataclasses.fields(Truth))}
    extra = sorted(set(data) - known)
    if extra:
        raise DataError(f"{p}: unexpected array {extra[0]!r} (not an inputs file written by 'oostraj export-inputs')")
    return data


def _restore(cls, data: dict[str, np.ndarray], prefix: str, p: Path, n: int | None):
    """An instance of dataclass ``cls`` from the arrays ``prefix + field`` of ``data``: string
    arrays back to object arrays of ``str``, the scalars of :data:`_SCALARS` to their types,
    absent optional fields None; every array field must have ``n`` rows (where ``n`` is known)."""
    kw: dict[str, object] = {}
    for f in dataclasses.fields(cls):
        key = prefix + f.name
        if key not in data:
            if not _optional(f):
                raise DataError(f"{p}: missing array {key!r}")
            kw[f.name] = None
            continue
        arr = data[key]
        if f.name in _SCALARS and cls is Inputs:
            if arr.shape != _SCALAR_SHAPES[f.name]:
                raise DataError(f"{p}: {key}: expected shape {_SCALAR_SHAPES[f.name]}, got {arr.shape}")
            kw[f.name] = _SCALARS[f.name](arr)
            continue
        if arr.ndim == 0 or (n is not None and arr.shape[0] != n):
            raise DataError(f"{p}: {key}: expected one row per window ({n}), got shape {arr.shape}")
        kw[f.name] = arr.astype(object) if arr.dtype.kind == "U" else arr
    return cls(**kw)


def _inputs_from(data: dict[str, np.ndarray], p: Path) -> Inputs:
    ids = data["window_id"]
    if ids.ndim != 1 or ids.dtype.kind != "U":
        raise DataError(f"{p}: window_id: expected a 1-D array of strings, got {ids.dtype} of shape {ids.shape}")
    if len(np.unique(ids)) != len(ids):
        raise DataError(f"{p}: window_id: the ids are not unique")
    return _restore(Inputs, data, "", p, len(ids))


def load_inputs(path: str | Path, with_truth: bool = False) -> tuple[Inputs, str] | tuple[WindowSet, str]:
    """Read an inputs file written by :func:`export_inputs` (``oostraj export-inputs``) back.

    Args:
        path: the ``.npz`` file.
        with_truth: also read the truth (a train or val export made with ``--with-truth``) and
            return the windows as a :class:`WindowSet`, as ``fit`` receives them.

    Returns:
        ``(inputs, task_hash)``: the :class:`Inputs` with their original types (string arrays
        as object arrays of ``str``, ``dt`` a float, ``horizon`` an int, ``image_size`` a tuple
        of two ints, absent optional arrays None), and the content hash of the task's data, to
        put in the predictions file; with ``with_truth``, ``(WindowSet, task_hash)``.

    Raises:
        DataError: the file is unreadable without pickle, of another format version, lacks a
            field, has an unknown one, an array without one row per window, duplicate window
            ids; or, with ``with_truth``, holds no truth.
    """
    p = Path(path)
    data = _read_inputs_npz(p)
    inputs = _inputs_from(data, p)
    if with_truth:
        return WindowSet(inputs, _truth_from(data, p, len(inputs))), str(data["task_hash"])
    return inputs, str(data["task_hash"])


def _truth_from(data: dict[str, np.ndarray], p: Path, n: int | None) -> Truth:
    if not any(k.startswith(TRUTH_PREFIX) for k in data):
        raise DataError(f"{p}: holds no truth (exported without --with-truth; a test split's truth is never exported)")
    return _restore(Truth, data, TRUTH_PREFIX, p, n)


def load_truth(path: str | Path) -> Truth:
    """The :class:`Truth` of an inputs file exported with ``--with-truth`` (train or val), row
    by row the windows of :func:`load_inputs`; a one-line :class:`DataError` where it holds none."""
    p = Path(path)
    data = _read_inputs_npz(p)
    return _truth_from(data, p, len(data["window_id"]) if data["window_id"].ndim == 1 else None)


def _read_npz(path: Path) -> tuple[str, np.ndarray, dict[str, np.ndarray]]:
    data = load_npz(path)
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
