"""The learned models of the paper, as harness submissions (``fit`` / ``predict``) with checkpoints.

===================================  ==========================================================
``baselines.learned:Vanilla``        one encoder (``backbone`` = lstm, gru, rnn, transformer)
``baselines.learned:TwoStage``       denoise with one encoder, predict with a second
``baselines.learned:ViTag``          ViTag's X-Translator (bi-LSTM encoder, LSTM decoder)
``baselines.learned:OOSTraj``        MDE + CPE + VPP + OPD; ``opd`` = lstm/gru/rnn gives the
                                     "+ VPD" rows, ``use_cpe`` etc. the ablations
===================================  ==========================================================

Every constructor takes the sizes (``d_model``, ``layers``, ``heads``, ``ff``, ``dropout``,
``token_stride``), the training keys of :class:`~baselines.training.TrainConfig`, and ``seed``;
an unknown key (Python's ``TypeError``) or a bad value (``ConfigError``) is reported by the harness
as one line naming it (:func:`oostraj_bench.evaluation.protocol.instantiate`).
``save(dir)`` / ``load(dir)`` write and read ``weights.pt`` (a state dict, read with
``weights_only=True``) and ``model.json`` (sizes, normaliser, training log).
"""

from __future__ import annotations

import io
import json
import pickle
from pathlib import Path
from typing import Any

import torch

from oostraj_bench.baselines.nets import Shape, TwoStageNet, VanillaNet, ViTagNet, Width
from oostraj_bench.baselines.tensors import ORIGINS, Normaliser, denormalise_boxes, fit_normaliser, make_batch
from oostraj_bench.baselines.training import TrainConfig, TrainLog, predict, train
from oostraj_bench.baselines.vpd import VPP_FORMS, OOSTrajNet
from oostraj_bench.infra.atomic import write_bytes_atomic, write_text_atomic
from oostraj_bench.infra.errors import ConfigError, ModelError
from oostraj_bench.evaluation.protocol import Prediction
from oostraj_bench.data.samples import Inputs, WindowSet

BACKBONES = ("lstm", "gru", "rnn", "transformer")


class LearnedModel:
    """Shared fit / predict / save / load; subclasses build their network in :meth:`build`.

    Of the shared keywords, two decide what a network can learn: ``augment`` (default true)
    rotates every training batch's sensor positions about the window origin
    (:func:`baselines.training.rotate_world`), and ``origin`` (default ``window``) takes them
    relative to each window's own origin; together they make the network read the camera from the
    context pairs, as the v2 tasks (a camera per scene, a world frame per scene) require.
    ``origin = "global"`` with ``augment = false`` gives the paper's inputs: positions in one
    frame for the whole task, which a network can map to pixels by heart where the camera never
    moves (the fixed-camera task), and which mean nothing where each scene has its own frame.
    """

    #: whether the network reads the context pairs (a task without any is refused)
    needs_context = True

    def __init__(self, *, d_model: int = 64, layers: int = 2, heads: int = 4, ff: int = 128, dropout: float = 0.1,
                 token_stride: int = 10, epochs: int = 30, batch_size: int = 64, lr: float = 1e-3,
                 lr_decay: float = 0.9, weight_decay: float = 5e-4, patience: int = 4, max_minutes: float = 120.0,
                 device: str = "auto", grad_clip: float = 1.0, augment: bool = True, origin: str = "window",
                 seed: int = 0, progress: bool = True) -> None:
        if d_model % heads:
            raise ConfigError(f"d_model {d_model} must be a multiple of heads {heads}")
        if token_stride < 1:
            raise ConfigError(f"token_stride: expected an integer >= 1, got {token_stride!r}")
        if origin not in ORIGINS:
            raise ConfigError(f"origin: expected one of {ORIGINS}, got {origin!r}")
        self.origin = origin
        self.width = Width(d_model, layers, heads, ff, dropout)
        self.token_stride = token_stride
        self.train_cfg = TrainConfig(epochs, batch_size, lr, lr_decay, weight_decay, patience, max_minutes,
                                     device, grad_clip)
        self.seed, self.progress, self.augment = seed, progress, bool(augment)
        self.net: torch.nn.Module | None = None
        self.norm: Normaliser | None = None
        self.shape: Shape | None = None
        self.log = TrainLog()

    # -- to be provided by subclasses -------------------------------------------------------
    def build(self, shape: Shape) -> torch.nn.Module:
        raise NotImplementedError

    def describe(self) -> dict[str, Any]:
        """The model-specific settings (stored in the checkpoint)."""
        return {}

    def settings(self) -> dict[str, Any]:
        """What a checkpoint must match: :meth:`describe`, and the sensor origin where it is not
        the default per-window one."""
        return {**self.describe(), **({"origin": self.origin} if self.origin != "window" else {})}

    # -- protocol ---------------------------------------------------------------------------
    def fit(self, train_set: WindowSet, val: WindowSet | None = None) -> None:
        """Fit the normaliser and the network on the training split, stopping early on ``val``."""
        name = type(self).__name__
        if self.needs_context and not train_set.inputs.context_mask.any():
            raise ModelError(f"{name}: the training windows have no context agents; the model needs in-view "
                             "(sensor, box) pairs (give the task windows.min_context >= 1)")
        self.norm = fit_normaliser(train_set.inputs, self.origin)
        tr = make_batch(train_set.inputs, self.norm, train_set.truth)
        va = make_batch(val.inputs, self.norm, val.truth) if val is not None and len(val) else None
        T, Tp = train_set.inputs.target_sensor.shape[1], train_set.inputs.horizon
        self.shape = Shape(T, Tp, train_set.inputs.context_mask.shape[1], self.token_stride)
        torch.manual_seed(self.seed)
        self.net = self.build(self.shape)
        self.log = train(self.net, tr, va, self.train_cfg, self.seed, T, Tp, self.progress, desc=f"fit {name}",
                         augment=self.augment)

    def predict(self, inputs: Inputs) -> Prediction:
        """Denoised and future boxes in pixels for every window of ``inputs``."""
        if self.net is None or self.norm is None or self.shape is None:
            raise ModelError(f"{type(self).__name__}: predict() before fit() or load()")
        T, N = inputs.target_sensor.shape[1], inputs.context_mask.shape[1]
        if (T, inputs.horizon, N) != (self.shape.t_obs, self.shape.t_pred, self.shape.n_ctx):
            raise ModelError(f"{type(self).__name__}: trained for windows of {self.shape.t_obs}+{self.shape.t_pred} "
                             f"frames and {self.shape.n_ctx} context slots, got {T}+{inputs.horizon} and {N}")
        den, fut = predict(self.net, make_batch(inputs, self.norm), T, inputs.horizon, self.train_cfg.device)
        return Prediction(denormalise_boxes(den, self.norm), denormalise_boxes(fut, self.norm))

    def fit_report(self) -> dict[str, Any]:
        """How the last fit went (:meth:`baselines.training.TrainLog.report`), for the record."""
        return self.log.report()

    # -- checkpoints ------------------------------------------------------------------------
    def save(self, directory: str | Path) -> None:
        """Write ``weights.pt`` and ``model.json`` into ``directory``."""
        if self.net is None or self.norm is None or self.shape is None:
            raise ModelError(f"{type(self).__name__}: save() before fit()")
        d = Path(directory)
        buf = io.BytesIO()
        torch.save({k: v.detach().cpu() for k, v in self.net.state_dict().items()}, buf)
        write_bytes_atomic(d / "weights.pt", buf.getvalue())
        meta = {"class": type(self).__name__, "shape": vars(self.shape), "normaliser": self.norm.to_json(),
                "settings": self.settings(), "train_log": self.log.to_json()}
        write_text_atomic(d / "model.json", json.dumps(meta, indent=1, sort_keys=True) + "\n")

    def load(self, directory: str | Path) -> None:
        """Read a checkpoint written by :meth:`save` for this class and these settings."""
        d = Path(directory)
        name = type(self).__name__
        try:
            meta = json.loads((d / "model.json").read_text(encoding="utf-8"))
            state = torch.load(d / "weights.pt", map_location="cpu", weights_only=True)
        except FileNotFoundError as exc:
            raise ModelError(f"{d}: not a checkpoint of {name} ({Path(exc.filename).name} missing)") from None
        except (ValueError, RuntimeError, OSError, EOFError, pickle.UnpicklingError) as exc:
            raise ModelError(f"{d}: unreadable checkpoint ({type(exc).__name__}: {str(exc).splitlines()[0]})") from None
        if meta.get("class") != name:
            raise ModelError(f"{d}: checkpoint of model {meta.get('class')!r}, not {name!r}")
        if meta.get("settings") != self.settings():
            raise ModelError(f"{d}: checkpoint settings {meta.get('settings')} differ from this config's {self.settings()}")
        self.shape = Shape(**meta["shape"])
        self.norm = Normaliser.from_json(meta["normaliser"])
        self.net = self.build(self.shape)
        try:
            self.net.load_state_dict(state, strict=True)
        except RuntimeError as exc:
            raise ModelError(f"{d}/weights.pt: does not fit this config's network "
                             f"({str(exc).splitlines()[0]} ...)") from None
        self.net.eval()
        self.log = TrainLog(**meta.get("train_log", {}))


def _choice(value: str, key: str, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise ConfigError(f"{key}: expected one of {allowed}, got {value!r}")
    return value


class Vanilla(LearnedModel):
    """A vanilla sequence model (the paper's Vanilla LSTM / GRU / RNN / Transformer rows)."""

    def __init__(self, backbone: str = "lstm", **kw: Any) -> None:
        self.backbone = _choice(backbone, "backbone", BACKBONES)
        super().__init__(**kw)

    def build(self, shape: Shape) -> torch.nn.Module:
        return VanillaNet(self.backbone, shape, self.width)

    def describe(self) -> dict[str, Any]:
        return {"backbone": self.backbone, "width": vars(self.width), "token_stride": self.token_stride}


class TwoStage(Vanilla):
    """The "+ 2 Stage" rows: a denoising encoder, then a predictor on its boxes."""

    def build(self, shape: Shape) -> torch.nn.Module:
        return TwoStageNet(self.backbone, shape, self.width)


class ViTag(LearnedModel):
    """ViTag (Liu et al. 2021) adapted to the task, as the paper did."""

    def build(self, shape: Shape) -> torch.nn.Module:
        return ViTagNet(shape, self.width)

    def describe(self) -> dict[str, Any]:
        return {"width": vars(self.width), "token_stride": self.token_stride}


class OOSTraj(LearnedModel):
    """The OOSTraj vision-positioning model (:mod:`baselines.vpd`).

    Args:
        vpp: ``linear`` (the paper's form) or ``projective`` (with the perspective division).
        opd: the predictor on the projected boxes: ``transformer`` (the paper's OPD) or
            ``lstm``/``gru``/``rnn`` (the "+ VPD" plug-and-play rows).
        use_mde, use_cpe, use_vpp, use_opd: the ablations of the paper's Table 3.
    """

    def __init__(self, vpp: str = "linear", opd: str = "transformer", use_mde: bool = True, use_cpe: bool = True,
                 use_vpp: bool = True, use_opd: bool = True, **kw: Any) -> None:
        self.vpp = _choice(vpp, "vpp", VPP_FORMS)
        self.opd = _choice(opd, "opd", BACKBONES)
        self.switches = {"use_mde": bool(use_mde), "use_cpe": bool(use_cpe), "use_vpp": bool(use_vpp),
                         "use_opd": bool(use_opd)}
        super().__init__(**kw)
        self.needs_context = self.switches["use_cpe"]

    def build(self, shape: Shape) -> torch.nn.Module:
        return OOSTrajNet(shape, self.width, self.vpp, self.opd, **self.switches)

    def describe(self) -> dict[str, Any]:
        return {"vpp": self.vpp, "opd": self.opd, **self.switches, "width": vars(self.width),
                "token_stride": self.token_stride}

