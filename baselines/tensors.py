"""From windows to the tensors the learned baselines train on, and back.

Coordinates seen by the networks:

- **sensor** positions are taken relative to a per-window origin (the mean observed sensor
  position of the context agents, or of the target where a window has none; known at prediction
  time), or with ``origin = "global"`` to one origin fitted on the training split (the mean
  target sensor position: the paper's inputs, which keep where an agent is, what a fixed camera
  lets a network memorise), and divided by ``sensor_scale`` (metres), fitted on the training split;
- **boxes** ``[x_min, y_min, w, h]`` are mapped to ``(box - c) / s`` with ``c`` the image centre
  (zero for w, h) and ``s`` half the larger image side, so the image spans [-1, 1] on its long
  axis. The same affine map is used for the loss, so the loss is a mean squared pixel error up
  to the constant ``s**2``.

All conversions are vectorised over windows, slots and frames.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch

from oostraj_bench.data.samples import Inputs, Truth
from oostraj_bench.data.schema import LEARNED_TYPE_GROUPS

#: The type groups the networks know, by id: :data:`oostraj_bench.data.schema.LEARNED_TYPE_GROUPS`
#: maps each agent type to one (a cyclist to the pedestrians; an unknown or empty type to 0).
TYPE_GROUPS = ("pedestrian", "vehicle")


@dataclass(frozen=True)
class Normaliser:
    """The fitted constants of the coordinate maps above.

    Attributes:
        sensor_scale: metres per network unit of the sensor offsets.
        image_size: (width, height) pixels.
    """

    sensor_scale: float
    image_size: tuple[int, int]
    origin: tuple[float, float] | None = None

    def origins(self, inputs: Inputs) -> np.ndarray:
        """(B, 2) metres: each window's origin (:func:`window_origin`, or the one fitted ``origin``)."""
        if self.origin is None:
            return window_origin(inputs)
        return np.broadcast_to(np.asarray(self.origin, np.float64), (len(inputs.target_sensor), 2))

    @property
    def box_centre(self) -> np.ndarray:
        """(4,) pixels subtracted from a box."""
        W, H = self.image_size
        return np.array([W / 2.0, H / 2.0, 0.0, 0.0])

    @property
    def box_scale(self) -> float:
        """Pixels per network unit of a box."""
        return max(self.image_size) / 2.0

    def to_json(self) -> dict:
        """The constants as JSON (``origin`` only where one is fitted)."""
        out = {"sensor_scale": self.sensor_scale, "image_size": list(self.image_size)}
        if self.origin is not None:
            out["origin"] = list(self.origin)
        return out

    @classmethod
    def from_json(cls, d: dict) -> "Normaliser":
        """Inverse of :meth:`to_json`."""
        origin = d.get("origin")
        return cls(float(d["sensor_scale"]), (int(d["image_size"][0]), int(d["image_size"][1])),
                   None if origin is None else (float(origin[0]), float(origin[1])))


def window_origin(inputs: Inputs) -> np.ndarray:
    """(B, 2) metres: the mean observed sensor position of each window's context agents.

    Windows without context fall back to the target's own mean sensor position.
    """
    m = inputs.context_mask.astype(np.float64)[:, :, None, None]  # (B, N, 1, 1)
    n = m.sum(axis=(1, 2, 3)) * inputs.context_sensor.shape[2]
    ctx = (inputs.context_sensor * m).sum(axis=(1, 2)) / np.maximum(n, 1)[:, None]
    own = inputs.target_sensor.mean(axis=1)
    return np.where((n > 0)[:, None], ctx, own)


#: Where the sensor offsets are taken from: each window's own origin, or one for the task.
ORIGINS = ("window", "global")


def fit_normaliser(inputs: Inputs, origin: str = "window") -> Normaliser:
    """Fit the sensor scale on training inputs: the RMS target offset from the origin (``origin``:
    ``window``, each window's; ``global``, the mean training target position, fitted here)."""
    glob = None
    if origin == "global":
        glob = tuple(float(v) for v in np.nanmean(inputs.target_sensor.astype(np.float64).reshape(-1, 2), axis=0))
    base = window_origin(inputs) if glob is None else np.asarray(glob)[None, :]
    off = inputs.target_sensor - base[:, None, :]
    scale = float(np.sqrt(np.mean(off.astype(np.float64) ** 2)))
    return Normaliser(sensor_scale=max(scale, 1e-3), image_size=tuple(int(v) for v in inputs.image_size), origin=glob)


def type_index(types: np.ndarray) -> np.ndarray:
    """(...,) integer type-group ids of agent types (...,) (:data:`TYPE_GROUPS`; unknown and empty map to 0)."""
    out = np.zeros(types.shape, dtype=np.int64)
    for name, group in LEARNED_TYPE_GROUPS.items():
        out[types == name] = group
    return out


@dataclass
class Batch:
    """Network tensors for B windows (N context slots, T_obs frames).

    Attributes:
        target: (B, T, 2) normalised target sensor offsets.
        target_type: (B,) type ids.
        ctx_sensor: (B, N, T, 2) normalised context sensor offsets (zero in empty slots).
        ctx_box: (B, N, T, 4) normalised context boxes (zero in empty slots).
        ctx_mask: (B, N) bool.
        box_obs: (B, T, 4) normalised true boxes, or None at prediction time.
        box_future: (B, T_pred, 4) likewise.
    """

    target: torch.Tensor
    target_type: torch.Tensor
    ctx_sensor: torch.Tensor
    ctx_box: torch.Tensor
    ctx_mask: torch.Tensor
    box_obs: torch.Tensor | None = None
    box_future: torch.Tensor | None = None

    def __len__(self) -> int:
        return int(self.target.shape[0])

    def take(self, idx: torch.Tensor) -> "Batch":
        """The windows at ``idx``."""
        kw = {k: (None if v is None else v[idx]) for k, v in asdict_shallow(self).items()}
        return Batch(**kw)

    def to(self, device: torch.device) -> "Batch":
        """The same batch on ``device``."""
        kw = {k: (None if v is None else v.to(device)) for k, v in asdict_shallow(self).items()}
        return Batch(**kw)


def asdict_shallow(b: Batch) -> dict:
    """The fields of ``b`` without copying tensors (``dataclasses.asdict`` deep-copies)."""
    return {f.name: getattr(b, f.name) for f in fields(b)}


def normalise_boxes(box: np.ndarray, norm: Normaliser) -> np.ndarray:
    """(..., 4) pixels to network units."""
    return (box - norm.box_centre) / norm.box_scale


def denormalise_boxes(box: np.ndarray, norm: Normaliser) -> np.ndarray:
    """(..., 4) network units to pixels."""
    return box * norm.box_scale + norm.box_centre


def make_batch(inputs: Inputs, norm: Normaliser, truth: Truth | None = None) -> Batch:
    """Convert windows into a :class:`Batch` (float32, on the CPU)."""
    origin = norm.origins(inputs)[:, None, :]
    tgt = (inputs.target_sensor - origin) / norm.sensor_scale
    mask = inputs.context_mask.astype(bool)
    m = mask[:, :, None, None]
    cs = np.where(m, (inputs.context_sensor - origin[:, None]) / norm.sensor_scale, 0.0)
    cb = np.where(m, normalise_boxes(inputs.context_box.astype(np.float64), norm), 0.0)

    def t(a: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))

    b = Batch(t(tgt), torch.from_numpy(type_index(np.asarray(inputs.target_type))), t(cs), t(cb),
              torch.from_numpy(mask.copy()))
    if truth is not None:
        b.box_obs = t(normalise_boxes(truth.box_obs.astype(np.float64), norm))
        b.box_future = t(normalise_boxes(truth.box_future.astype(np.float64), norm))
    return b
