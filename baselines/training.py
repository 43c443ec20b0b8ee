"""The training loop shared by the learned baselines.

Adam with exponential learning-rate decay per epoch and weight decay (the paper's optimiser),
gradient clipping, early stopping on the validation loss (the best epoch's weights are kept), a
wall-clock budget, fixed seeds, CPU by default and CUDA when present. The loss is the paper's:
``MSE(denoised obs boxes) + MSE(all T_obs + T_pred boxes [denoised, future])``, in normalised box
units.
"""

from __future__ import annotations

import copy
import time
from dataclasses import asdict, dataclass, field

import numpy as np
import torch
from torch import nn

from oostraj_bench.baselines.sequence import to_frames
from oostraj_bench.baselines.tensors import Batch
from oostraj_bench.infra.config import require
from oostraj_bench.infra.errors import ConfigError
from oostraj_bench.infra.progress import progress_bar


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings (the model config's training keys).

    Attributes:
        epochs: the most epochs.
        batch_size: windows per step.
        lr: Adam learning rate.
        lr_decay: multiplied into the learning rate after every epoch.
        weight_decay: Adam's L2 penalty.
        patience: epochs without a better validation loss before stopping.
        max_minutes: a safety on the wall clock of the whole fit (checked after every step; the
            epoch it ends is still validated): training is bounded by ``epochs`` and stopped by
            ``patience``; a fit that reaches this cap says so (``TrainLog.stopped`` begins
            ``time budget``, and its record and row are marked: :func:`capped`).
        device: ``auto`` (CUDA when present, else CPU), ``cpu`` or ``cuda``.
        grad_clip: gradient-norm clip.
    """

    epochs: int = 30
    batch_size: int = 64
    lr: float = 1e-3
    lr_decay: float = 0.9
    weight_decay: float = 5e-4
    patience: int = 4
    max_minutes: float = 120.0
    device: str = "auto"
    grad_clip: float = 1.0

    def __post_init__(self) -> None:
        require(self.epochs >= 1, "epochs", "an integer >= 1", self.epochs)
        require(self.batch_size >= 1, "batch_size", "an integer >= 1", self.batch_size)
        require(self.lr > 0, "lr", "a number > 0", self.lr)
        require(0 < self.lr_decay <= 1, "lr_decay", "a number in (0, 1]", self.lr_decay)
        require(self.weight_decay >= 0, "weight_decay", "a number >= 0", self.weight_decay)
        require(self.patience >= 1, "patience", "an integer >= 1", self.patience)
        require(self.max_minutes > 0, "max_minutes", "a number > 0", self.max_minutes)
        require(self.device in ("auto", "cpu", "cuda"), "device", "'auto', 'cpu' or 'cuda'", self.device)
        if self.device == "cuda" and not torch.cuda.is_available():
            raise ConfigError("device: 'cuda' was asked for, but torch sees no CUDA device on this machine "
                              "(use 'auto', which takes CUDA where there is one, or 'cpu')")


@dataclass
class TrainLog:
    """What a fit did: per-epoch losses, the epoch kept, time and throughput."""

    train_loss: list[float] = field(default_factory=list)
    val_loss: list[float] = field(default_factory=list)
    best_epoch: int = -1
    seconds: float = 0.0
    windows_per_s: float = 0.0
    device: str = "cpu"
    stopped: str = ""

    def to_json(self) -> dict:
        return asdict(self)

    def report(self) -> dict:
        """What a record keeps of the fit (``extra.training``): the epochs run, the epoch kept, why
        training stopped, whether the wall-clock safety stopped it, the validation curve (the
        training loss where there is no val split), rounded to 6 significant digits."""
        return {"epochs_run": len(self.train_loss), "best_epoch": self.best_epoch + 1, "stopped": self.stopped,
                "capped": capped(self.stopped), "val_loss": [float(f"{v:.6g}") for v in self.val_loss],
                "train_loss": [float(f"{v:.6g}") for v in self.train_loss]}


def capped(stopped: str) -> bool:
    """Whether a fit's stop reason (``TrainLog.stopped``) is the wall-clock safety, not the epochs
    or early stopping."""
    return stopped.startswith("time budget")


def select_device(name: str) -> torch.device:
    """``auto`` -> CUDA when present, else CPU."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def seed_everything(seed: int) -> torch.Generator:
    """Seed torch (CPU and CUDA); return a generator for the batch order."""
    torch.manual_seed(seed)
    g = torch.Generator()
    g.manual_seed(seed)
    return g


def frames(net: nn.Module, b: Batch, t_obs: int, t_pred: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Run ``net`` and interpolate its tokens to frames: (B, T_obs, 4), (B, T_pred, 4)."""
    den, fut = net(b)
    return to_frames(den, t_obs), to_frames(fut, t_pred)


def paper_loss(den: torch.Tensor, fut: torch.Tensor, b: Batch) -> torch.Tensor:
    """``MSE(den, obs) + MSE([den, fut], [obs, future])`` (the paper's L_Denoise + L_Pred)."""
    mse_d = torch.mean((den - b.box_obs) ** 2)
    mse_all = torch.mean((torch.cat([den, fut], 1) - torch.cat([b.box_obs, b.box_future], 1)) ** 2)
    return mse_d + mse_all


def _no_grad_batches(net: nn.Module, b: Batch, t_obs: int, t_pred: int, batch_size: int, device: torch.device):
    """Yield ``(part, den, fut)`` over ``b`` in batches, with the net in eval mode and no gradients."""
    net.eval()
    with torch.no_grad():
        for i in range(0, len(b), batch_size):
            part = b.take(torch.arange(i, min(i + batch_size, len(b)))).to(device)
            yield (part, *frames(net, part, t_obs, t_pred))


def evaluate_loss(net: nn.Module, b: Batch, t_obs: int, t_pred: int, batch_size: int, device: torch.device) -> float:
    """The mean loss over ``b``, without gradients (dropout off)."""
    total = sum(float(paper_loss(den, fut, part)) * len(part)
                for part, den, fut in _no_grad_batches(net, b, t_obs, t_pred, batch_size, device))
    return total / max(len(b), 1)


def rotate_world(b: Batch, gen: torch.Generator) -> Batch:
    """The batch with each window's sensor positions (target and context) rotated about the
    window origin by a random angle: the same scene seen by a camera turned about the vertical,
    so the network must read the camera from the context pairs instead of recognising a scene."""
    theta = torch.rand(len(b), generator=gen) * (2 * torch.pi)
    c, s = torch.cos(theta), torch.sin(theta)
    R = torch.stack([torch.stack([c, -s], -1), torch.stack([s, c], -1)], -2).to(b.target.device)  # (B, 2, 2)
    out = b.take(torch.arange(len(b)))
    out.target = torch.einsum("bij,btj->bti", R, b.target)
    out.ctx_sensor = torch.einsum("bij,bntj->bnti", R, b.ctx_sensor)
    return out


def train(net: nn.Module, train_b: Batch, val_b: Batch | None, cfg: TrainConfig, seed: int,
          t_obs: int, t_pred: int, progress: bool = True, desc: str = "train", augment: bool = True) -> TrainLog:
    """Fit ``net`` in place; keep the weights of the best validation epoch (the last without val).

    With ``augment``, every training batch is rotated by :func:`rotate_world`."""
    gen = seed_everything(seed)
    device = select_device(cfg.device)
    net.to(device)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma=cfg.lr_decay)
    log = TrainLog(device=str(device))
    best, best_state, stale = np.inf, None, 0
    t0 = time.perf_counter()
    steps = -(-len(train_b) // cfg.batch_size)
    bar = progress_bar(cfg.epochs * steps, desc, unit="step", enabled=progress)
    seen = 0
    try:
        for epoch in range(cfg.epochs):
            net.train()
            order = torch.randperm(len(train_b), generator=gen)
            run, n = 0.0, 0
            for i in range(0, len(train_b), cfg.batch_size):
                part = train_b.take(order[i:i + cfg.batch_size])
                if augment:
                    part = rotate_world(part, gen)
                part = part.to(device)
                den, fut = frames(net, part, t_obs, t_pred)
                loss = paper_loss(den, fut, part)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_(net.parameters(), cfg.grad_clip)
                opt.step()
                run += float(loss.detach()) * len(part)
                n += len(part)
                seen += len(part)
                bar.update(1)
                bar.set_postfix(epoch=epoch + 1, loss=f"{run / n:.4f}",
                                val=f"{log.val_loss[-1]:.4f}" if log.val_loss else "-", refresh=False)
                if time.perf_counter() - t0 > cfg.max_minutes * 60:
                    break  # the budget ends this epoch early; it is still validated below
            sched.step()
            log.train_loss.append(run / n)
            val = evaluate_loss(net, val_b, t_obs, t_pred, 256, device) if val_b is not None and len(val_b) else run / n
            log.val_loss.append(val)
            if val < best:
                best, stale, log.best_epoch = val, 0, epoch
                best_state = copy.deepcopy(net.state_dict())
            else:
                stale += 1
            if stale >= cfg.patience:
                log.stopped = f"early stop after epoch {epoch + 1} (best {log.best_epoch + 1})"
                break
            if time.perf_counter() - t0 > cfg.max_minutes * 60:
                log.stopped = f"time budget of {cfg.max_minutes} min reached in epoch {epoch + 1}"
                break
        else:
            log.stopped = f"all {cfg.epochs} epochs"
    finally:
        bar.close()
    if best_state is not None:
        net.load_state_dict(best_state)
    log.seconds = time.perf_counter() - t0
    log.windows_per_s = seen / max(log.seconds, 1e-9)
    net.eval()
    return log


def predict(net: nn.Module, b: Batch, t_obs: int, t_pred: int, device_name: str = "auto",
            batch_size: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """Normalised (B, T_obs, 4) denoised and (B, T_pred, 4) future boxes, float64."""
    device = select_device(device_name)
    net.to(device)
    dens, futs = [], []
    for _, den, fut in _no_grad_batches(net, b, t_obs, t_pred, batch_size, device):
        dens.append(den.double().cpu().numpy())
        futs.append(fut.double().cpu().numpy())
    return np.concatenate(dens), np.concatenate(futs)
