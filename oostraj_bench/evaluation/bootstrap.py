"""Cluster (scene-level) bootstrap confidence intervals for means of per-window values.

Windows of one scene are correlated (they share agents, noise draws and overlap in time), so
resampling windows would understate the uncertainty. Scenes are resampled with replacement and
the mean over all windows of the drawn scenes is recomputed; the interval is the percentile
interval of those means. Vectorised: per-scene sums and counts, resampling counts as a matrix.
:func:`paired_cluster_bootstrap` compares two rows on the same windows: the difference of their
means over the same resampled scenes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oostraj_bench.infra.errors import ConfigError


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


def resample_weights(n_clusters: int, n_boot: int, seed: int) -> np.ndarray:
    """(n_boot, S) how many times each of S clusters is drawn in each resample (S draws with
    replacement per resample), from ``np.random.default_rng(seed)``."""
    S = int(n_clusters)
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, S, size=(n_boot, S))
    flat = (np.arange(n_boot)[:, None] * S + draws).ravel()
    return np.bincount(flat, minlength=n_boot * S).reshape(n_boot, S).astype(np.float64)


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
    weights = resample_weights(S, n_boot, seed)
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


def paired_cluster_bootstrap(
    sums_a: np.ndarray,
    counts_a: np.ndarray,
    sums_b: np.ndarray,
    counts_b: np.ndarray,
    n_boot: int = 1000,
    seed: int = 0,
    level: float = 0.95,
) -> Estimate:
    """The difference of two rows' means, ``mean(a) - mean(b)``, with a paired cluster-bootstrap
    interval: the same resampled clusters (scenes) for both rows in every resample.

    Each row is given by its per-cluster sums and counts of a per-window value (e.g. SUM); cluster
    ``s`` of ``a`` is cluster ``s`` of ``b`` (the same scene). A row's mean over a resample is
    the sum over the drawn clusters' sums divided by the sum of their counts, as in
    :func:`cluster_bootstrap`, so the point estimate is the difference of the two rows' window
    means. Pairing removes the between-scene variation the two rows share: two identical rows
    give ``[0, 0]``, and a row lower in every scene gives an interval entirely below 0.

    Args:
        sums_a, counts_a: (S,) per-cluster sums and window counts of row ``a``.
        sums_b, counts_b: (S,) the same of row ``b``, cluster by cluster.
        n_boot: number of bootstrap resamples.
        seed: seed of the resampling.
        level: coverage of the interval.

    Returns:
        An :class:`Estimate` of the difference (``n_windows`` and ``n_scenes`` those of ``a``).
    """
    if n_boot < 1:
        raise ConfigError(f"n_boot {n_boot}: expected an integer >= 1 (bootstrap resamples)")
    arrs = [np.asarray(x, dtype=np.float64) for x in (sums_a, counts_a, sums_b, counts_b)]
    S = arrs[0].shape[0]
    if any(x.shape != (S,) for x in arrs):
        raise ValueError(f"paired_cluster_bootstrap: expected four (S,) arrays, got shapes {[x.shape for x in arrs]}")
    sa, ca, sb, cb = arrs
    if S == 0 or ca.sum() <= 0 or cb.sum() <= 0:
        return Estimate(float("nan"), float("nan"), float("nan"), int(ca.sum()), 0)
    w = resample_weights(S, n_boot, seed)
    with np.errstate(invalid="ignore", divide="ignore"):
        boot = (w @ sa) / (w @ ca) - (w @ sb) / (w @ cb)
    mean = sa.sum() / ca.sum() - sb.sum() / cb.sum()
    col = boot[np.isfinite(boot)]
    a = (1.0 - level) / 2.0
    lo, hi = (np.quantile(col, [a, 1 - a]) if col.size else (np.nan, np.nan))
    return Estimate(float(mean), float(lo), float(hi), int(ca.sum()), int((ca > 0).sum()))


def two_level_bootstrap(sums: np.ndarray, counts: np.ndarray, n_boot: int = 1000, seed: int = 0,
                        level: float = 0.95) -> Estimate:
    """The mean over seeds of a row's window mean, with a two-level bootstrap interval: each
    resample draws the scenes with replacement (the same draw for every seed: the seeds score the
    same windows) and the seeds with replacement, and averages the drawn seeds' window means over
    the drawn scenes. It covers both where the test scenes happen to fall and how much a fit
    varies with its seed (one seed: the scene bootstrap alone).

    Args:
        sums: (R, S) per-seed, per-scene sums of a per-window value (R seeds, S scenes).
        counts: (S,) windows per scene (the same for every seed).
        n_boot, seed, level: resamples, their seed, the interval's coverage.
    """
    if n_boot < 1:
        raise ConfigError(f"n_boot {n_boot}: expected an integer >= 1 (bootstrap resamples)")
    s = np.asarray(sums, dtype=np.float64)
    c = np.asarray(counts, dtype=np.float64)
    if s.ndim != 2 or c.shape != (s.shape[1],):
        raise ValueError(f"two_level_bootstrap: expected sums (R, S) and counts (S,), got {s.shape} and {c.shape}")
    R, S = s.shape
    if R == 0 or S == 0 or c.sum() <= 0:
        return Estimate(float("nan"), float("nan"), float("nan"), int(c.sum()), 0)
    w = resample_weights(S, n_boot, seed)                                   # (n_boot, S) scene draws
    seeds = resample_weights(R, n_boot, seed + 1) / R                      # (n_boot, R) seed weights
    with np.errstate(invalid="ignore", divide="ignore"):
        per_seed = (w @ s.T) / (w @ c)[:, None]                             # (n_boot, R)
        boot = (per_seed * seeds).sum(axis=1)
    mean = float(np.mean(s.sum(axis=1) / c.sum()))
    col = boot[np.isfinite(boot)]
    a = (1.0 - level) / 2.0
    lo, hi = (np.quantile(col, [a, 1 - a]) if col.size else (np.nan, np.nan))
    return Estimate(mean, float(lo), float(hi), int(c.sum()), int((c > 0).sum()))
