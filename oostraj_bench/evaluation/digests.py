"""Digests a record keeps of what it scored: its predictions and, where there is one, its checkpoint.

``prediction_digest`` is the sha256 of a canonical encoding of a prediction: the windows in
``window_id`` order (not in the order a run happened to score them), every array as float32
little-endian, one quiet NaN for every NaN, each array preceded by its name and shape. Two runs
that predict the same boxes give the same digest; a box moved by one float32 ulp, a window
dropped or two windows swapped give another. ``checkpoint_digest`` is the sha256 of a checkpoint
directory's files (paths and bytes) except ``checkpoint.json``, which the harness writes (its
date and timing say when, not what was learned).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from oostraj_bench.evaluation.checkpoint import META_FILE
from oostraj_bench.evaluation.protocol import Prediction

#: The canonical encoding's version, the first bytes hashed.
ENCODING = b"oostraj-predictions/1\n"


def _canonical(a: np.ndarray) -> np.ndarray:
    """``a`` as float32 little-endian with every NaN the one quiet NaN (NaN payloads and signs vary)."""
    out = np.ascontiguousarray(a, dtype="<f4").copy()
    out[np.isnan(out)] = np.float32("nan")
    return out


def prediction_arrays(pred: Prediction) -> dict[str, np.ndarray]:
    """The arrays a prediction digest covers, windows first: ``denoised_box`` (B, T_obs, 4) px,
    ``future_box`` (B, K, T_pred, 4) px (K = 1 for a single mode), and, where given,
    ``future_prob`` (B, K) and ``denoised_world`` (B, T_obs, 2) m."""
    future = np.asarray(pred.future_box)
    out = {"denoised_box": np.asarray(pred.denoised_box), "future_box": future if future.ndim == 4 else future[:, None]}
    if pred.future_prob is not None:
        out["future_prob"] = np.asarray(pred.future_prob)
    if pred.denoised_world is not None:
        out["denoised_world"] = np.asarray(pred.denoised_world)
    return out


def prediction_digest(pred: Prediction, window_id: np.ndarray) -> str:
    """``sha256:<64 hex>`` of ``pred`` for the windows ``window_id`` (B,) (its rows' ids, as
    ``Inputs.window_id``), over the canonical encoding of the module docstring."""
    ids = np.asarray(window_id).astype(str)
    order = np.argsort(ids, kind="stable")
    h = hashlib.sha256(ENCODING)
    h.update(("\n".join(ids[order].tolist()) + "\n").encode())
    for name, a in prediction_arrays(pred).items():
        if len(a) != len(ids):
            raise ValueError(f"prediction_digest: {name} has {len(a)} windows, the ids {len(ids)}")
        h.update(f"{name} {'x'.join(str(n) for n in a.shape)}\n".encode())
        h.update(_canonical(a[order]).tobytes())
    return "sha256:" + h.hexdigest()


def checkpoint_digest(directory: str | Path) -> str:
    """``sha256:<64 hex>`` of the files of the checkpoint ``directory`` (relative paths, sizes and
    bytes, in path order), ``checkpoint.json`` left out."""
    root = Path(directory)
    h = hashlib.sha256(b"oostraj-checkpoint-files/1\n")
    for p in sorted(q for q in root.rglob("*") if q.is_file() and q.relative_to(root).as_posix() != META_FILE):
        rel = p.relative_to(root).as_posix()
        h.update(f"{rel}\0{p.stat().st_size}\0".encode())
        with p.open("rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    return "sha256:" + h.hexdigest()
