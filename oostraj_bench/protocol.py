"""The model protocol: what a submission implements, and the checks on what it returns.

A model follows the scikit-learn habit::

    class MyModel:
        def __init__(self, **config): ...          # config from a TOML/JSON file
        def fit(self, train: WindowSet, val: WindowSet | None = None) -> None: ...
        def predict(self, inputs: Inputs) -> Prediction: ...

It is named on the command line as ``module:Class``. ``fit`` sees windows with their truth;
``predict`` sees only :class:`~oostraj_bench.windows.Inputs`. ``val`` is None where the task's
validation split has no eligible window. If ``__init__`` accepts a ``seed``
keyword (by name, or through ``**kwargs``) the harness passes the run's seed.
"""

from __future__ import annotations

import importlib
import inspect
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from oostraj_bench.errors import ModelError
from oostraj_bench.windows import Inputs, WindowSet


@dataclass
class Prediction:
    """A model's output for B windows.

    Attributes:
        denoised_box: (B, T_obs, 4) boxes over the observation window, pixels.
        future_box: (B, T_pred, 4), or (B, K, T_pred, 4) for K modes, pixels.
        future_prob: (B, K) mode probabilities, optional (K > 1 only).
        denoised_world: (B, T_obs, 2) denoised world track, metres, optional.
    """

    denoised_box: np.ndarray
    future_box: np.ndarray
    future_prob: np.ndarray | None = None
    denoised_world: np.ndarray | None = None


@runtime_checkable
class Model(Protocol):
    """The structural type of a submission."""

    def fit(self, train: WindowSet, val: WindowSet | None = None) -> None: ...

    def predict(self, inputs: Inputs) -> Prediction: ...


def load_model_class(spec: str) -> type:
    """Import ``module:Class``; every failure is a one-line :class:`ModelError`."""
    if spec.count(":") != 1 or not all(spec.split(":")):
        raise ModelError(f"--model {spec!r}: expected 'module:Class', e.g. 'baselines.geometric:HomographyCV'")
    mod_name, cls_name = spec.split(":")
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as exc:
        raise ModelError(f"--model {spec!r}: cannot import module {mod_name!r} ({exc})") from None
    cls = getattr(mod, cls_name, None)
    if cls is None or not inspect.isclass(cls):
        raise ModelError(f"--model {spec!r}: module {mod_name!r} has no class {cls_name!r}")
    for meth in ("fit", "predict"):
        if not callable(getattr(cls, meth, None)):
            raise ModelError(f"--model {spec!r}: class {cls_name!r} has no {meth}() method")
    return cls


def instantiate(cls: type, config: dict[str, Any], seed: int, spec: str) -> Any:
    """``cls(**config)``, adding ``seed`` where the constructor takes it; bad keys name the model."""
    kwargs = dict(config)
    try:
        params = inspect.signature(cls).parameters
    except (TypeError, ValueError):
        params = {}
    takes_seed = "seed" in params or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    if takes_seed and "seed" not in kwargs:
        kwargs["seed"] = seed
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ModelError(f"{spec}: bad config: {exc}") from None


def _check(arr: Any, name: str, shape: tuple[int | None, ...], spec: str) -> np.ndarray:
    if not isinstance(arr, np.ndarray):
        try:
            arr = np.asarray(arr)
        except Exception:  # noqa: BLE001 - anything unconvertible is a protocol violation
            raise ModelError(f"{spec}: prediction.{name}: expected an array, got {type(arr).__name__}") from None
    if arr.dtype.kind not in "fiu":
        raise ModelError(f"{spec}: prediction.{name}: expected a numeric array, got dtype {arr.dtype}")
    if arr.ndim != len(shape) or any(s is not None and a != s for a, s in zip(arr.shape, shape)):
        want = "(" + ", ".join("K" if s is None else str(s) for s in shape) + ")"
        raise ModelError(f"{spec}: prediction.{name}: expected shape {want}, got {tuple(arr.shape)}")
    bad = ~np.isfinite(arr)
    if bad.any():
        i = int(np.argwhere(bad)[0][0])
        raise ModelError(f"{spec}: prediction.{name}: {int(bad.sum())} non-finite values (first in window {i})")
    return arr.astype(np.float64, copy=False)


def validate_prediction(pred: Any, inputs: Inputs, spec: str) -> Prediction:
    """Check ``pred`` against the protocol for ``inputs``; return it with float64 arrays.

    Raises :class:`ModelError` naming the field and what was expected.
    """
    if not isinstance(pred, Prediction):
        raise ModelError(f"{spec}: predict() returned {type(pred).__name__}, expected oostraj_bench.protocol.Prediction")
    B, T = len(inputs), inputs.target_sensor.shape[1]
    Tp = inputs.horizon
    den = _check(pred.denoised_box, "denoised_box", (B, T, 4), spec)
    fb = pred.future_box
    ndim = getattr(fb, "ndim", np.ndim(fb))
    fut = _check(fb, "future_box", (B, Tp, 4) if ndim != 4 else (B, None, Tp, 4), spec)
    prob = None
    if pred.future_prob is not None:
        if fut.ndim != 4:
            raise ModelError(f"{spec}: prediction.future_prob: given for a single-mode future_box")
        prob = _check(pred.future_prob, "future_prob", (B, fut.shape[1]), spec)
        if (prob < 0).any():
            raise ModelError(f"{spec}: prediction.future_prob: expected probabilities >= 0")
    world = None
    if pred.denoised_world is not None:
        world = _check(pred.denoised_world, "denoised_world", (B, T, 2), spec)
    return Prediction(den, fut, prob, world)
