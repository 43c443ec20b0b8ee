"""RigRefine's differentiable projection and network (baselines/refine_net.py)."""

from __future__ import annotations

import numpy as np
import torch

from oostraj_bench.baselines.refine_net import RefineNet, hat_basis, render_boxes
from oostraj_bench.baselines.rig_geometry import projections
from oostraj_bench.evaluation.reference import TYPICAL_SIZE, _boxes, _kept_finite


def _cameras(B: int, rng: np.random.Generator) -> np.ndarray:
    K = np.array([[600.0, 0, 640], [0, 600.0, 360], [0, 0, 1]])
    pose = np.column_stack([rng.uniform(-20, 20, B), rng.uniform(-20, 20, B), rng.uniform(-np.pi, np.pi, B)])
    return projections(pose, K, rng.uniform(4, 10, B), rng.uniform(0.1, 0.35, B), rng.uniform(-0.05, 0.05, B))


def test_render_boxes_draws_what_the_reference_draws_behind_and_off_the_image_included() -> None:
    """The torch boxes equal the reference's numpy boxes (with its clipping) for agents around the
    cameras, in front, aside and behind (planted: the width and length swapped, or no clipping,
    fail it)."""
    rng = np.random.default_rng(3)
    B, T = 64, 7
    P = _cameras(B, rng)
    xy = rng.uniform(-60, 60, (B, T, 2))
    heading = rng.uniform(-np.pi, np.pi, (B, T))
    types = rng.choice(["pedestrian", "vehicle"], B)
    vel = np.stack([np.cos(heading), np.sin(heading)], -1)
    want = _kept_finite(_boxes(xy, vel, types, np.broadcast_to(P[:, None], (B, T, 3, 4))), (1280, 720))
    size = np.array([TYPICAL_SIZE[t] for t in types])
    got = render_boxes(torch.as_tensor(xy), torch.as_tensor(heading), torch.as_tensor(size), torch.as_tensor(P),
                       (1280, 720)).numpy()
    assert (want == 0).all(-1).any() and (np.abs(want[..., 0]) >= 1280).any(), "the draw covers behind and off the image"
    np.testing.assert_allclose(got, want, atol=1e-6)
    # one more axis (modes) broadcasts the same cameras and sizes
    got2 = render_boxes(torch.as_tensor(xy[:, None].repeat(2, 1)), torch.as_tensor(heading[:, None].repeat(2, 1)),
                        torch.as_tensor(size), torch.as_tensor(P), (1280, 720)).numpy()
    np.testing.assert_allclose(got2[:, 1], want, atol=1e-6)


def test_hat_basis_interpolates_its_knots_and_the_untrained_network_corrects_nothing() -> None:
    """The knots' basis is a partition of unity that passes through the knots, and every head of a
    new network is zero whatever its input (the geometric estimate is where training starts)."""
    basis = hat_basis(100, 6, 1.0)
    np.testing.assert_allclose(basis.sum(1).numpy(), 1.0)
    knots = torch.linspace(0, 99, 6).round().long()
    np.testing.assert_allclose(basis[knots].numpy(), np.eye(6), atol=0.03)
    line = basis @ torch.arange(6, dtype=torch.float64)
    assert (torch.diff(line) > 0).all()
    torch.manual_seed(0)
    net = RefineNet(10, 7, 3, modes=6, den_knots=4, fut_knots=5, width=32)
    yaw, den, fut, logits = net(torch.randn(2, 3, 10), torch.tensor([[1, 1, 0], [0, 0, 0]], dtype=torch.bool),
                                torch.randn(2, 7), torch.randn(2, 3))
    assert yaw.shape == (2,) and den.shape == (2, 4, 2) and fut.shape == (2, 6, 5, 2) and logits.shape == (2, 6)
    for v in (yaw, den, fut, logits):
        assert torch.count_nonzero(v) == 0
