"""Sequence building blocks shared by the learned baselines: encoders over time, token pooling,
and the future head.

Every encoder maps ``(B, L, d_in)`` to ``(B, L, d_model)`` and attends or recurs **over time**
(the token axis), never over the batch: Transformers are built ``batch_first=True``.

Sequences of ``T`` frames are pooled into ``L = ceil(T / token_stride)`` tokens (mean over each
bin of frames) before the encoders, and token outputs are interpolated back to frames.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

ENCODERS = ("transformer", "lstm", "gru", "rnn", "bilstm")


def n_tokens(frames: int, stride: int) -> int:
    """Tokens for ``frames`` frames pooled ``stride`` at a time."""
    return max(1, math.ceil(frames / stride))


def to_tokens(x: torch.Tensor, n: int) -> torch.Tensor:
    """(..., T, C) frames to (..., n, C) tokens by mean pooling over equal bins of time."""
    if x.shape[-2] == n:
        return x
    lead = x.shape[:-2]
    y = F.adaptive_avg_pool1d(x.reshape(-1, x.shape[-2], x.shape[-1]).transpose(1, 2), n)
    return y.transpose(1, 2).reshape(*lead, n, x.shape[-1])


def to_frames(y: torch.Tensor, frames: int) -> torch.Tensor:
    """(B, L, C) tokens to (B, frames, C) frames by linear interpolation between bin centres."""
    if y.shape[1] == frames:
        return y
    return F.interpolate(y.transpose(1, 2), size=frames, mode="linear", align_corners=False).transpose(1, 2)


class SequenceEncoder(nn.Module):
    """A linear input layer, then a Transformer encoder or a recurrent network over time.

    Args:
        kind: one of :data:`ENCODERS`.
        d_in: input features per token.
        d_model: width.
        layers: encoder layers.
        heads: attention heads (Transformer).
        ff: feed-forward width (Transformer).
        dropout: dropout rate.
        max_len: the most tokens a sequence has (learned positional embeddings).
    """

    def __init__(self, kind: str, d_in: int, d_model: int, layers: int, heads: int, ff: int,
                 dropout: float, max_len: int) -> None:
        super().__init__()
        if kind not in ENCODERS:
            raise ValueError(f"encoder {kind!r}: expected one of {ENCODERS}")
        self.kind = kind
        self.inp = nn.Linear(d_in, d_model)
        if kind == "transformer":
            self.pos = nn.Parameter(torch.zeros(1, max_len, d_model))
            nn.init.normal_(self.pos, std=0.02)
            layer = nn.TransformerEncoderLayer(d_model, heads, ff, dropout, activation="gelu",
                                               batch_first=True, norm_first=True)
            self.net = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
            self.out = nn.LayerNorm(d_model)
        else:
            rnn = {"lstm": nn.LSTM, "gru": nn.GRU, "rnn": nn.RNN, "bilstm": nn.LSTM}[kind]
            bi = kind == "bilstm"
            self.net = rnn(d_model, d_model, num_layers=layers, batch_first=True,
                           dropout=dropout if layers > 1 else 0.0, bidirectional=bi)
            self.out = nn.Linear(2 * d_model, d_model) if bi else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, L, d_in) -> (B, L, d_model)."""
        h = self.inp(x)
        if self.kind == "transformer":
            return self.out(self.net(h + self.pos[:, : h.shape[1]]))
        y, _ = self.net(h)
        return self.out(y)


class FutureHead(nn.Module):
    """Future tokens as offsets from an anchor, from all encoded tokens (flattened)."""

    def __init__(self, d_model: int, l_in: int, l_out: int, d_out: int) -> None:
        super().__init__()
        self.l_out, self.d_out = l_out, d_out
        self.lin = nn.Linear(d_model * l_in, l_out * d_out)
        nn.init.zeros_(self.lin.weight)
        nn.init.zeros_(self.lin.bias)

    def forward(self, h: torch.Tensor, anchor: torch.Tensor) -> torch.Tensor:
        """h (B, l_in, d_model), anchor (B, d_out) -> (B, l_out, d_out)."""
        off = self.lin(h.flatten(1)).view(-1, self.l_out, self.d_out)
        return anchor[:, None, :] + off
