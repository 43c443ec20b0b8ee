"""The model protocol: what a submission implements, and the checks on what it returns.

A model follows the scikit-learn habit::

    class MyModel:
        def __init__(self, **config): ...          # config from a TOML/JSON file
        def fit(self, train: WindowSet, val: WindowSet | None = None) -> None: ...
        def predict(self, inputs: Inputs) -> Prediction: ...

It is named on the command line as ``module:Class``. ``fit`` sees windows with their truth;
``predict`` sees only :class:`~oostraj_bench.data.samples.Inputs`. ``val`` is None where the task's
validation split has no eligible window. If ``__init__`` accepts a ``seed``
keyword (by name, or through ``**kwargs``) the harness passes the run's seed.
"""

from __future__ import annotations

import importlib
import inspect
from dataclasses import dataclass
from typing import Any, Callable, Protocol, TypeVar, runtime_checkable

import numpy as np

from oostraj_bench.infra.errors import ConfigError, ModelError, OostrajError
from oostraj_bench.infra.names import import_name
from oostraj_bench.data.samples import Inputs, WindowSet
from oostraj_bench.infra.arrays import NDArrayFloat32

_R = TypeVar("_R")


@dataclass
class Prediction:
    """A model's output for B windows.

    Attributes:
        denoised_box: (B, T_obs, 4) boxes over the observation window, pixels.
        future_box: (B, T_pred, 4), or (B, K, T_pred, 4) for K modes, pixels.
        future_prob: (B, K) mode probabilities, optional (K > 1 only).
        denoised_world: (B, T_obs, 2) denoised world track, metres, optional.
    """

    denoised_box: NDArrayFloat32
    future_box: NDArrayFloat32
    future_prob: NDArrayFloat32 | None = None
    denoised_world: NDArrayFloat32 | None = None


@runtime_checkable
class Model(Protocol):
    """The structural type of a submission: a class named ``module:Class``, constructed with its
    config's keys as keyword arguments (and ``seed`` where it takes one)."""

    def fit(self, train: WindowSet, val: WindowSet | None = None) -> None:
        """Learn from the training windows.

        Args:
            train: the train split's windows, inputs and truth (boxes, world tracks, cameras).
            val: the val split's windows for early stopping, or None where the task has none.
        """

    def predict(self, inputs: Inputs) -> Prediction:
        """Predict B test windows; each window's output may depend only on its own inputs and
        the training data (the harness checks it: :mod:`~oostraj_bench.evaluation.per_window`).

        Args:
            inputs: the B windows' model inputs (read-only arrays; no truth).

        Returns:
            A :class:`Prediction` of the B windows, in the order of ``inputs``.
        """


def load_model_class(spec: str, where: str | None = None) -> type:
    """Import ``module:Class``; every failure is a one-line :class:`ModelError` that begins with
    ``where`` (default ``--model 'SPEC'``, the option that named it; a plan names its entry)."""
    where = where or f"--model {spec!r}"
    if spec.count(":") != 1 or not all(spec.split(":")):
        raise ModelError(f"{where}: expected 'module:Class', e.g. 'baselines.geometric:HomographyCV'")
    mod_name, cls_name = spec.split(":")
    try:
        mod = importlib.import_module(import_name(mod_name))
    except ImportError as exc:
        raise ModelError(f"{where}: cannot import module {mod_name!r} ({exc})") from exc
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - a model module's own failure at import
        raise ModelError(f"{where}: importing module {mod_name!r} raised {describe_exception(exc)}") from exc
    cls = getattr(mod, cls_name, None)
    if cls is None or not inspect.isclass(cls):
        raise ModelError(f"{where}: module {mod_name!r} has no class {cls_name!r}")
    for meth in ("fit", "predict"):
        if not callable(getattr(cls, meth, None)):
            raise ModelError(f"{where}: class {cls_name!r} has no {meth}() method")
    return cls


def instantiate(cls: type, config: dict[str, Any], seed: int, spec: str) -> Any:
    """``cls(**config)``, adding ``seed`` where the constructor takes it.

    The contract for a model's config: an unknown or missing key is Python's ``TypeError``, a bad
    value the model's :class:`~oostraj_bench.infra.errors.ConfigError` (one line naming the key);
    both become one ``ModelError`` "SPEC: bad config: ...". Anything else the constructor raises is
    reported as the model's own failure."""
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
    except (TypeError, ConfigError) as exc:
        raise ModelError(f"{spec}: bad config: {exc}") from exc
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - the constructor is the model's own code
        raise ModelError(f"{spec}.__init__() raised {describe_exception(exc)}") from exc


def describe_exception(exc: BaseException) -> str:
    """``Type: message`` of ``exc`` on one line (the message's first line only)."""
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def call_model(spec: str, method: str, fn: Callable[..., _R], *args: Any) -> _R:
    """``fn(*args)``, where ``fn`` is the model's ``method``; any failure of the model's own code
    becomes a one-line :class:`ModelError` naming the model, the method and the exception.

    ``Exception`` and ``SystemExit`` (a model calling ``sys.exit``) are converted, chained with
    ``from``; ``KeyboardInterrupt`` passes through, and so does an :class:`OostrajError` the
    model's code raised itself (already one line). Used by the harness for ``fit``, ``predict``,
    ``save`` and ``load``.
    """
    try:
        return fn(*args)
    except OostrajError:
        raise
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - anything the submitted code raises
        raise ModelError(f"{spec}.{method}() raised {describe_exception(exc)}") from exc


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


#: How far a window's mode probabilities may sum from 1 (float32 softmax outputs pass).
PROB_SUM_TOLERANCE = 1e-3


def _check_probabilities(prob: np.ndarray, spec: str) -> None:
    """Refuse (B, K) mode probabilities that are negative or whose windows do not sum to about 1
    (finiteness is checked by :func:`_check` already)."""
    if (prob < 0).any():
        i = int(np.argwhere(prob < 0)[0][0])
        raise ModelError(f"{spec}: prediction.future_prob: expected probabilities >= 0 (first negative in window {i})")
    total = prob.sum(axis=1)
    off = np.abs(total - 1.0) > PROB_SUM_TOLERANCE
    if off.any():
        i = int(np.flatnonzero(off)[0])
        raise ModelError(f"{spec}: prediction.future_prob: each window's probabilities must sum to 1 "
                         f"(within {PROB_SUM_TOLERANCE:g}); window {i} sums to {total[i]:.6g} "
                         f"({int(off.sum())} windows)")


#: The K of the board's minADE-K, minFDE-K and miss rate: a prediction has at most this many modes.
#: One with fewer counts as one that repeats a mode (the minimum over modes is the same), so every
#: multi-modal row on a board is a minADE-6; more modes would buy a lower minimum for free.
MAX_MODES = 6


def validate_prediction(pred: Any, inputs: Inputs, spec: str) -> Prediction:
    """Check ``pred`` against the protocol for ``inputs``; return it with float64 arrays.

    Raises :class:`ModelError` naming the field and what was expected.
    """
    if not isinstance(pred, Prediction):
        raise ModelError(f"{spec}: predict() returned {type(pred).__name__}, expected oostraj_bench.evaluation.protocol.Prediction")
    B, T = len(inputs), inputs.target_sensor.shape[1]
    Tp = inputs.horizon
    den = _check(pred.denoised_box, "denoised_box", (B, T, 4), spec)
    fb = pred.future_box
    ndim = getattr(fb, "ndim", np.ndim(fb))
    fut = _check(fb, "future_box", (B, Tp, 4) if ndim != 4 else (B, None, Tp, 4), spec)
    if fut.ndim == 4 and fut.shape[1] < 1:
        raise ModelError(f"{spec}: prediction.future_box: expected K >= 1 modes in (B, K, {Tp}, 4), got K = 0")
    if fut.ndim == 4 and fut.shape[1] > MAX_MODES:
        raise ModelError(f"{spec}: prediction.future_box: K = {fut.shape[1]} modes, but the board scores "
                         f"minADE-{MAX_MODES}/minFDE-{MAX_MODES}: return at most {MAX_MODES} (the most probable)")
    prob = None
    if pred.future_prob is None and fut.ndim == 4 and fut.shape[1] > 1:
        raise ModelError(f"{spec}: prediction.future_prob: K = {fut.shape[1]} modes without their probabilities: "
                         f"give future_prob (B, K) (the single-mode metrics score the most probable mode), "
                         f"or return one mode")
    if pred.future_prob is not None:
        if fut.ndim != 4:
            raise ModelError(f"{spec}: prediction.future_prob: given for a single-mode future_box")
        prob = _check(pred.future_prob, "future_prob", (B, fut.shape[1]), spec)
        _check_probabilities(prob, spec)
    check_box_range(den, inputs, "denoised_box", spec)
    check_box_range(fut, inputs, "future_box", spec)
    world = None
    if pred.denoised_world is not None:
        world = _check(pred.denoised_world, "denoised_world", (B, T, 2), spec)
    return Prediction(den, fut, prob, world)


#: How far outside the image a predicted box value may lie, in image sizes: beyond it a
#: prediction is refused, so that no window's error can overflow or dominate by construction.
MAX_BOX_IMAGE_SIZES = 100.0


def check_box_range(box: np.ndarray, inputs: Inputs, name: str, spec: str) -> None:
    """Refuse boxes (B, ..., 4) with a value beyond :data:`MAX_BOX_IMAGE_SIZES` image sizes from
    the image: ``x`` in ``[-100 W, 101 W]``, ``y`` in ``[-100 H, 101 H]``, ``|w| <= 100 W``,
    ``|h| <= 100 H`` (pixels). The message names the first offending window."""
    W, H = (float(v) for v in inputs.image_size)
    n = MAX_BOX_IMAGE_SIZES
    lo = np.array([-n * W, -n * H, -n * W, -n * H])
    hi = np.array([(n + 1) * W, (n + 1) * H, n * W, n * H])
    bad = (box < lo) | (box > hi)
    if bad.any():
        i = int(np.argwhere(bad)[0][0])
        wid = str(inputs.window_id[i])
        raise ModelError(f"{spec}: prediction.{name}: window {i} ({wid}) has a box value beyond {n:g} image sizes "
                         f"({W:g}x{H:g} px) from the image ({int(bad.any(axis=-1).reshape(len(box), -1).any(axis=1).sum())} "
                         f"windows): not a valid prediction")
