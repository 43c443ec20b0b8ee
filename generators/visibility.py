"""What the camera sees: field of view, range, and occlusion by nearer agents' boxes.

An agent is *in the image* when its true box centre lies inside the image. Its *occlusion* is
the fraction of a grid of sample points over its box (clipped to the image) that falls inside
the box of a nearer agent. It is *visible* when in the image, no farther than ``max_range_m``
and less than ``max_occlusion`` occluded. Vectorised over frames: rows are grouped into a
padded (frames, agents) layout and processed in chunks of frames.
"""

from __future__ import annotations

import numpy as np

from oostraj_bench.geometry.camera import box_centers
from oostraj_bench.data.visibility_rule import VisibilityConfig


def _padded(frame: np.ndarray, sel: np.ndarray, first: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row indices of ``sel`` grouped by frame into a (G, n_max) array (-1 = empty), and the frames.

    Within a frame, rows where ``first`` holds come first.
    """
    rows = np.flatnonzero(sel)
    order = rows[np.lexsort((~first[rows], frame[rows]))]
    f = frame[order]
    uniq, start, count = np.unique(f, return_index=True, return_counts=True)
    n_max = int(count.max()) if count.size else 0
    slot = np.arange(len(order)) - np.repeat(start, count)
    grid = np.full((len(uniq), n_max), -1, dtype=np.int64)
    grid[np.repeat(np.arange(len(uniq)), count), slot] = order
    return grid, uniq


def occlusion_fraction(
    box: np.ndarray, depth: np.ndarray, frame: np.ndarray, width: int, height: int, grid: int = 5,
    chunk: int = 128, targets: np.ndarray | None = None,
) -> np.ndarray:
    """(M,) occluded fraction of each row's box; NaN where the box misses the image or is NaN.

    Only rows where ``targets`` (M,) holds get a value (default: all); every box on the image
    occludes.

    Args:
        box: (M, 4) boxes ``[x_min, y_min, w, h]`` px (NaN behind the camera).
        depth: (M,) camera depth of each box, metres (smaller = nearer).
        frame: (M,) frame index of each row; only rows of the same frame occlude each other.
        width, height: image size, px.
        grid: sample points per box side.
    """
    M = len(box)
    out = np.full(M, np.nan, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        x0 = np.clip(box[:, 0], 0, width)
        y0 = np.clip(box[:, 1], 0, height)
        x1 = np.clip(box[:, 0] + box[:, 2], 0, width)
        y1 = np.clip(box[:, 1] + box[:, 3], 0, height)
        onimg = np.isfinite(box).all(axis=1) & (x1 > x0) & (y1 > y0)
    if not onimg.any():
        return out
    want = onimg if targets is None else onimg & targets
    if not want.any():
        return out
    g, _ = _padded(frame, onimg, want)
    n_max = g.shape[1]
    n_t = int(np.max(np.sum(np.where(g >= 0, want[np.maximum(g, 0)], False), axis=1)))
    u = ((np.arange(grid) + 0.5) / grid).astype(np.float32)
    chunk = max(1, min(chunk, int(2e7 // max(1, n_t * n_max * grid * grid))))
    x0, y0, x1, y1 = (a.astype(np.float32) for a in (x0, y0, x1, y1))
    for c0 in range(0, len(g), chunk):
        idx = g[c0:c0 + chunk]                       # (C, n): all boxes on the image (occluders)
        valid = idx >= 0
        j = np.where(valid, idx, 0)
        bx0, by0, bx1, by1, d = x0[j], y0[j], x1[j], y1[j], np.where(valid, depth[j], np.inf)
        ti = idx[:, :n_t]                            # (C, i): the targets come first in a frame
        tv = (ti >= 0) & want[np.maximum(ti, 0)]
        # The samples form a grid: test their x and y coordinates against each box separately.
        px = bx0[:, :n_t, None] + (bx1 - bx0)[:, :n_t, None] * u                          # (C, i, g)
        py = by0[:, :n_t, None] + (by1 - by0)[:, :n_t, None] * u                          # (C, i, g)
        in_x = (px[..., None] >= bx0[:, None, None, :]) & (px[..., None] <= bx1[:, None, None, :])  # (C, i, g, k)
        in_y = (py[..., None] >= by0[:, None, None, :]) & (py[..., None] <= by1[:, None, None, :])  # (C, i, g, k)
        nearer = (d[:, None, :] < d[:, :n_t, None]) & valid[:, None, :]                     # (C, i, k)
        in_x &= nearer[:, :, None, :]
        # covered[c, i, a, b]: sample (a, b) of target i lies in the box of a nearer agent.
        covered = (in_x[:, :, :, None, :] & in_y[:, :, None, :, :]).any(axis=-1).mean(axis=(-2, -1))
        out[ti[tv]] = covered[tv]
    return out


def visibility(
    box: np.ndarray, depth: np.ndarray, frame: np.ndarray, width: int, height: int, cfg: VisibilityConfig,
    blocked: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(in_image, visible, occlusion)`` for rows (M,) of boxes (M, 4) px and depths (M,) m.

    ``blocked`` (M,) is the fraction hidden by static occluders (buildings), combined with the
    agents' occlusion as independent: ``1 - (1 - agents) * (1 - blocked)``.
    """
    c = box_centers(box)
    with np.errstate(invalid="ignore"):
        in_image = np.isfinite(box).all(axis=1) & (c[:, 0] >= 0) & (c[:, 0] < width) & (c[:, 1] >= 0) & (c[:, 1] < height)
    occ = occlusion_fraction(box, depth, frame, width, height, cfg.grid, targets=in_image)
    if blocked is not None:
        occ = 1.0 - (1.0 - occ) * (1.0 - blocked)
    with np.errstate(invalid="ignore"):
        visible = in_image & (depth <= cfg.max_range_m) & (np.nan_to_num(occ, nan=1.0) < cfg.max_occlusion)
    occ = np.where(in_image, occ, np.nan)
    return in_image, visible, occ.astype(np.float32)
