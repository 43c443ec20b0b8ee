"""Cluster (scene-level) bootstrap confidence intervals for means of per-window values.

Windows of one scene are correlated (they share agents, noise draws and overlap in time), so
resampling windows would understate the uncertainty. Scenes are resampled with replacement and
the mean over all windows of the drawn scenes is recomputed; the interval is the percentile
interval of those means. Vectorised: per-scene sums and counts, resampling counts as a matrix.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oostraj_bench.errors import ConfigError


@dataclass(frozen=True)
class Estimate:
    """A mean with its percentile bootstrap interval and the sample sizes behind it."""

    mean: float
    lo: float
    hi: float
    n_windows: int
    n_scenes: int

    def as_dict(self) -> dict[str, float | int]:
        return {"mean": self.mean, "lo": self.lo, "hi": self.hi, "n_windows": self.n_windows, "n_scenes": self.n_scenes}


def cluster_bootstrap(
    values: np.ndarray,
    clusters: np.ndarray,
    n_boot: int = 1000,
    seed: int = 0,
    level: float = 0.95,
) -> list[Estimate]:
    """Means and cluster-bootstrap intervals of per-window values.

    Args:
        values: (B,) or (B, M) per-window values of M metrics; NaN rows of a metric are left out
            of that metric.
        clusters: (B,) cluster labels (scene ids) of the windows.
        n_boot: number of bootstrap resamples.
        seed: seed of the resampling (the same seed gives the same interval).
        level: coverage of the interval.

    Returns:
        One :class:`Estimate` per metric.
    """
    if n_boot < 1:
        raise ConfigError(f"--n-boot {n_boot}: expected an integer >= 1 (bootstrap resamples)")
    v = np.asarray(values, dtype=np.float64)
    if v.ndim == 1:
        v = v[:, None]
    B, M = v.shape
    if B == 0:
        return [Estimate(float("nan"), float("nan"), float("nan"), 0, 0) for _ in range(M)]
    _, inv = np.unique(np.asarray(clusters).astype(str), return_inverse=True)
    S = int(inv.max()) + 1
    ok = np.isfinite(v)
    onehot = np.zeros((S, B))
    onehot[inv, np.arange(B)] = 1.0
    sums = onehot @ np.where(ok, v, 0.0)
    counts = onehot @ ok.astype(np.float64)
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, S, size=(n_boot, S))
    flat = (np.arange(n_boot)[:, None] * S + draws).ravel()
    weights = np.bincount(flat, minlength=n_boot * S).reshape(n_boot, S).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        boot = (weights @ sums) / (weights @ counts)
        mean = sums.sum(axis=0) / counts.sum(axis=0)
    a = (1.0 - level) / 2.0
    out = []
    for m in range(M):
        col = boot[:, m][np.isfinite(boot[:, m])]
        lo, hi = (np.quantile(col, [a, 1 - a]) if col.size else (np.nan, np.nan))
        out.append(Estimate(float(mean[m]), float(lo), float(hi), int(ok[:, m].sum()),
                            int((counts[:, m] > 0).sum())))
    return out
