"""The network of :class:`~baselines.rig_refine.RigRefine` and its differentiable projection.

:class:`RefineNet` reads a window as a set of context agents (each a flattened track of its GPS
and of its box's foot cast to the ground, both in the estimated camera's ground frame, and its
box) pooled by a masked mean and max, beside the target's track and the estimated camera's rig,
and returns a correction of the geometric estimate: a turn of the camera's heading, offsets of
the target's denoised track and of each of the K futures at a few knots (linearly interpolated
to frames), and the modes' log-probabilities. Every head starts at zero, so an untrained network
returns the geometric estimate. :func:`render_boxes` draws the typical-size 3D box of an agent at
a ground point through a camera in torch, as the reference draws it in numpy, so the paper's
losses reach the corrections through the projection.
"""

from __future__ import annotations

import torch
from torch import nn

#: The 8 corners of a unit box on the ground: along the heading, across it, up.
_SL = (0.5, 0.5, -0.5, -0.5, 0.5, 0.5, -0.5, -0.5)
_SW = (0.5, -0.5, -0.5, 0.5, 0.5, -0.5, -0.5, 0.5)
_SH = (0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0)


def hat_basis(n_frames: int, n_knots: int, first: float = 0.0) -> torch.Tensor:
    """(n_frames, n_knots) linear interpolation weights from ``n_knots`` evenly spaced knots over
    frames ``first .. first + n_frames - 1`` (each row sums to 1)."""
    t = torch.arange(n_frames, dtype=torch.float64) + first
    knots = torch.linspace(first, first + n_frames - 1, n_knots, dtype=torch.float64)
    if n_knots == 1:
        return torch.ones(n_frames, 1, dtype=torch.float64)
    step = knots[1] - knots[0]
    return torch.clamp(1.0 - torch.abs(t[:, None] - knots[None, :]) / step, min=0.0)


def render_boxes(xy: torch.Tensor, heading: torch.Tensor, size: torch.Tensor, P: torch.Tensor,
                 image_size: tuple[int, int]) -> torch.Tensor:
    """Boxes ``[x_min, y_min, w, h]`` (B, ..., 4) px of agents of ``size`` (B, 3) (length, width,
    height, m) standing at ``xy`` (B, ..., 2) m heading ``heading`` (B, ...) rad, through cameras
    ``P`` (B, 3, 4); a box with a corner within 0.1 m of the camera plane or behind it is 0 and
    every box is clipped near the image, as the reference's (``evaluation.reference._boxes`` and
    ``_kept_finite``) are."""
    B = xy.shape[0]
    extra = xy.shape[1:-1]
    shape = (B,) + (1,) * len(extra)
    dev, dt = xy.device, xy.dtype
    sl, sw, sh = (torch.tensor(v, device=dev, dtype=dt) for v in (_SL, _SW, _SH))
    length, width, height = (size[:, i].reshape(shape + (1,)) for i in range(3))
    c, s = torch.cos(heading)[..., None], torch.sin(heading)[..., None]
    dl, dw = length * sl, width * sw
    cx = xy[..., 0:1] + c * dl - s * dw
    cy = xy[..., 1:2] + s * dl + c * dw
    corners = torch.stack([cx, cy, (height * sh).expand_as(cx)], dim=-1)              # (B, ..., 8, 3)
    M = P[:, :, :3].reshape((B,) + (1,) * (len(extra) + 1) + (3, 3))
    p4 = P[:, :, 3].reshape((B,) + (1,) * (len(extra) + 1) + (3,))
    cam = (M @ corners[..., None])[..., 0] + p4                                        # (B, ..., 8, 3)
    z = cam[..., 2]
    behind = (z <= 0.1).any(dim=-1)
    zs = torch.where(z > 0.1, z, torch.ones_like(z))
    u, v = cam[..., 0] / zs, cam[..., 1] / zs
    umin, umax, vmin, vmax = u.amin(-1), u.amax(-1), v.amin(-1), v.amax(-1)
    box = torch.stack([umin, vmin, umax - umin, vmax - vmin], dim=-1)
    box = torch.where(behind[..., None], torch.zeros_like(box), box)
    W, H = image_size
    lo = torch.tensor([-W, -H, 0.0, 0.0], device=dev, dtype=dt)
    hi = torch.tensor([2.0 * W, 2.0 * H, 3.0 * W, 3.0 * H], device=dev, dtype=dt)
    return torch.maximum(torch.minimum(box, hi), lo)


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        layers += [nn.Linear(a, b), nn.GELU()]
    return nn.Sequential(*layers)


class RefineNet(nn.Module):
    """The correction of a window's geometric estimate (module docstring).

    Args:
        ctx_features: features per context agent (its flattened track).
        target_features: features of the target (its track, the geometric futures, its type).
        camera_features: features of the estimated camera (rig, misfit, context count).
        modes: K futures.
        den_knots, fut_knots: knots of the denoised and of each future's offsets.
        width: hidden width.
        yaw_scale: rad per unit of the heading head; offset_scale: m per unit of the offsets.
    """

    def __init__(self, ctx_features: int, target_features: int, camera_features: int, modes: int,
                 den_knots: int, fut_knots: int, width: int = 192, yaw_scale: float = 0.1,
                 offset_scale: float = 2.0) -> None:
        super().__init__()
        self.modes, self.den_knots, self.fut_knots = modes, den_knots, fut_knots
        self.yaw_scale, self.offset_scale = yaw_scale, offset_scale
        self.ctx = _mlp([ctx_features, width // 2, width // 2])
        self.target = _mlp([target_features, width])
        self.trunk = _mlp([width + width + camera_features, width, width])
        self.head = nn.Linear(width, 1 + 2 * den_knots + 2 * modes * fut_knots + modes)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)

    def forward(self, ctx: torch.Tensor, ctx_mask: torch.Tensor, target: torch.Tensor,
                camera: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """``ctx`` (B, N, Fc), ``ctx_mask`` (B, N) bool, ``target`` (B, Ft), ``camera`` (B, Fk) ->
        the heading turn (B,) rad, denoised offsets at the knots (B, Kd, 2) m, future offsets
        (B, K, Kf, 2) m, mode logits (B, K) (added to the geometric modes' log-probabilities)."""
        h = self.ctx(ctx)                                                              # (B, N, w/2)
        m = ctx_mask[..., None].to(h.dtype)
        count = m.sum(1).clamp(min=1.0)
        mean = (h * m).sum(1) / count
        mx = torch.where(m > 0, h, torch.full_like(h, -1e4)).amax(1)
        mx = torch.where(m.sum(1) > 0, mx, torch.zeros_like(mx))
        z = self.trunk(torch.cat([mean, mx, self.target(target), camera], dim=-1))
        out = self.head(z)
        B, K, Kd, Kf = len(out), self.modes, self.den_knots, self.fut_knots
        yaw = out[:, 0] * self.yaw_scale
        den = out[:, 1:1 + 2 * Kd].reshape(B, Kd, 2) * self.offset_scale
        fut = out[:, 1 + 2 * Kd:1 + 2 * Kd + 2 * K * Kf].reshape(B, K, Kf, 2) * self.offset_scale
        logits = out[:, 1 + 2 * Kd + 2 * K * Kf:]
        return yaw, den, fut, logits
