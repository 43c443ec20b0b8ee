"""Sensor noise models: GPS sampled at its own rate and resampled to the camera's frames, and
odometry (dead reckoning) integrated from the true start.

GPS error = white Gaussian + first-order Gauss-Markov bias (standard deviation ``sigma_bias_m``,
correlation time ``tau_bias_s``) + multipath outliers + dropouts. The fix stream is sampled at
``rate_hz`` with a random phase, then resampled to frame times by linear interpolation (the
paper's ``interl_gps``) and by nearest sample (``nearst_gps``). The model applies to synthetic
tracks and, on top of box-derived positions, to real data. Every draw comes from the
``numpy.random.Generator`` passed in, so the same seed gives the same bytes.

Odometry: speed and heading measured with noise (white speed noise, a per-agent scale error, a
heading random walk and a gyro bias) and integrated from the true first position, so the error
drifts with time instead of staying bounded as GPS error does.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from oostraj_bench.infra.config import require


def _number(ok: bool, value: float, where: str, expected: str) -> None:
    """Require a finite ``value`` for which ``ok`` holds (inf and nan are refused whatever the range)."""
    try:
        finite = not isinstance(value, bool) and math.isfinite(float(value))
    except (TypeError, ValueError):
        finite = False
    require(finite and ok, where, f"a finite {expected}", value)


@dataclass(frozen=True)
class GpsNoiseConfig:
    """Parameters of the GPS error model; distances in metres, times in seconds.

    The stationary per-axis error standard deviation, outliers aside, is
    ``sqrt(sigma_white_m**2 + sigma_bias_m**2)``. Where the scene has buildings and
    ``multipath_near_m > 0``, fixes within that distance of a building are multipath outliers
    ``multipath_factor`` times as often.

    ``shared_sigma_m`` > 0 adds an error shared by receivers near each other (the errors of
    the satellites and of the atmosphere that every receiver of an area sees, :class:`SharedGpsField`):
    a zero-mean Gaussian field over the ground and time, per-axis standard deviation
    ``shared_sigma_m``, spatial correlation ``exp(-d**2 / (2 shared_length_m**2))`` at distance
    ``d`` and temporal correlation ``exp(-|dt| / shared_tau_s)``. The stationary per-axis sigma is
    then ``sqrt(sigma_white_m**2 + sigma_bias_m**2 + shared_sigma_m**2)``.

    ``phone_share`` in (0, 1]: the seeded share of pedestrians that carry a receiver (a phone);
    the others have no sensor track (NaN), so they are never a target or a context agent, but
    still occlude and appear in images. Vehicles always carry one.
    """

    rate_hz: float = 1.0
    sigma_white_m: float = 1.0
    sigma_bias_m: float = 1.5
    tau_bias_s: float = 30.0
    outlier_prob: float = 0.01
    outlier_sigma_m: float = 8.0
    dropout_prob: float = 0.02
    multipath_near_m: float = 0.0
    multipath_factor: float = 4.0
    shared_sigma_m: float = 0.0
    shared_length_m: float = 200.0
    shared_tau_s: float = 60.0
    phone_share: float = 1.0

    def __post_init__(self) -> None:
        w = "noise.gps"
        _number(self.rate_hz > 0, self.rate_hz, f"{w}.rate_hz", "rate > 0 Hz")
        _number(self.sigma_white_m >= 0, self.sigma_white_m, f"{w}.sigma_white_m", "sigma >= 0 m")
        _number(self.sigma_bias_m >= 0, self.sigma_bias_m, f"{w}.sigma_bias_m", "sigma >= 0 m")
        _number(self.tau_bias_s > 0, self.tau_bias_s, f"{w}.tau_bias_s", "correlation time > 0 s")
        _number(0 <= self.outlier_prob < 1, self.outlier_prob, f"{w}.outlier_prob", "probability in [0, 1)")
        _number(self.outlier_sigma_m >= 0, self.outlier_sigma_m, f"{w}.outlier_sigma_m", "sigma >= 0 m")
        _number(0 <= self.dropout_prob < 1, self.dropout_prob, f"{w}.dropout_prob", "probability in [0, 1)")
        _number(self.multipath_near_m >= 0, self.multipath_near_m, f"{w}.multipath_near_m", "distance >= 0 m")
        _number(self.multipath_factor >= 1, self.multipath_factor, f"{w}.multipath_factor", "factor >= 1")
        _number(self.shared_sigma_m >= 0, self.shared_sigma_m, f"{w}.shared_sigma_m", "sigma >= 0 m")
        _number(self.shared_length_m > 0, self.shared_length_m, f"{w}.shared_length_m", "correlation length > 0 m")
        _number(self.shared_tau_s > 0, self.shared_tau_s, f"{w}.shared_tau_s", "correlation time > 0 s")
        _number(0 < self.phone_share <= 1, self.phone_share, f"{w}.phone_share",
                "share in (0, 1] of the pedestrians that carry a receiver")

    @property
    def stationary_sigma_m(self) -> float:
        """Per-axis standard deviation of the error without outliers, metres."""
        return float(np.sqrt(self.sigma_white_m ** 2 + self.sigma_bias_m ** 2 + self.shared_sigma_m ** 2))


#: Random Fourier features of the shared GPS error field (per axis).
SHARED_FEATURES = 64


@dataclass(frozen=True)
class SharedGpsField:
    """One scene's shared GPS error: a sum of random Fourier features whose amplitudes evolve as
    unit Gauss-Markov processes sampled on a time grid (``dt`` s from ``t0``).

    ``e_a(p, t) = sigma * sqrt(2 / K) * sum_k A_ak(t) cos(w_ak . p + phi_ak)`` for each axis
    ``a``, with ``w_ak ~ N(0, I / L**2)`` (a Gaussian spatial covariance of length ``L``) and
    ``phi_ak`` uniform: receivers metres apart see nearly the same error, receivers ``3 L``
    apart independent ones.
    """

    sigma: float
    wave: np.ndarray       # (2, K, 2) 1/m
    phase: np.ndarray      # (2, K) rad
    amplitude: np.ndarray  # (G, 2, K) unit Gauss-Markov, on the time grid
    t0: float
    dt: float

    def __call__(self, t: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """The error (S, 2) metres at times ``t`` (S,) s and positions ``xy`` (S, 2) m (amplitudes
        linearly interpolated in time, held at the grid's ends)."""
        g = np.clip((np.asarray(t, np.float64) - self.t0) / self.dt, 0.0, len(self.amplitude) - 1.0)
        i = np.minimum(np.floor(g).astype(np.int64), len(self.amplitude) - 2) if len(self.amplitude) > 1 else \
            np.zeros(len(g), np.int64)
        f = (g - i)[:, None, None]
        j = np.minimum(i + 1, len(self.amplitude) - 1)
        amp = self.amplitude[i] * (1.0 - f) + self.amplitude[j] * f                   # (S, 2, K)
        arg = np.einsum("akd,sd->sak", self.wave, np.asarray(xy, np.float64)) + self.phase[None]
        k = self.wave.shape[1]
        return self.sigma * np.sqrt(2.0 / k) * np.sum(amp * np.cos(arg), axis=-1)


def shared_gps_field(cfg: GpsNoiseConfig, t0: float, t1: float, rng: np.random.Generator) -> SharedGpsField | None:
    """The shared error field of a scene spanning ``[t0, t1]`` seconds (None where
    ``cfg.shared_sigma_m`` is 0), every draw from ``rng``."""
    if cfg.shared_sigma_m <= 0:
        return None
    k = SHARED_FEATURES
    wave = rng.standard_normal((2, k, 2)) / cfg.shared_length_m
    phase = rng.uniform(0.0, 2.0 * np.pi, (2, k))
    dt = min(1.0, cfg.shared_tau_s / 10.0)
    n = int(np.ceil(max(t1 - t0, 0.0) / dt)) + 2
    amp = gauss_markov(n, dt, 1.0, cfg.shared_tau_s, rng, dims=2 * k).reshape(n, 2, k)
    return SharedGpsField(float(cfg.shared_sigma_m), wave, phase, amp, float(t0), float(dt))


def gauss_markov(n: int, dt: float, sigma: float, tau: float, rng: np.random.Generator, dims: int = 2) -> np.ndarray:
    """A stationary first-order Gauss-Markov process (n, dims) sampled every ``dt`` seconds.

    ``b[k] = phi * b[k-1] + sqrt(1 - phi**2) * sigma * e[k]`` with ``phi = exp(-dt / tau)`` and
    ``b[0] ~ N(0, sigma**2)``; its autocorrelation at lag ``k`` is ``phi**k``.
    """
    phi = float(np.exp(-dt / tau))
    drive = rng.standard_normal((n, dims)) * (sigma * np.sqrt(1.0 - phi * phi))
    if n:
        drive[0] = rng.standard_normal(dims) * sigma
    return lfilter([1.0], [1.0, -phi], drive, axis=0)


def sample_gps_errors(n: int, cfg: GpsNoiseConfig, rng: np.random.Generator,
                      outlier_prob: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Errors (n, 2) metres of ``n`` consecutive GPS fixes, and the kept mask (n,) after dropouts.

    ``outlier_prob`` (n,) overrides ``cfg.outlier_prob`` per fix (the draws are the same either
    way). At least one fix is always kept.
    """
    dt = 1.0 / cfg.rate_hz
    err = rng.standard_normal((n, 2)) * cfg.sigma_white_m
    err += gauss_markov(n, dt, cfg.sigma_bias_m, cfg.tau_bias_s, rng)
    outlier = rng.random(n) < (cfg.outlier_prob if outlier_prob is None else outlier_prob)
    err += outlier[:, None] * rng.standard_normal((n, 2)) * cfg.outlier_sigma_m
    kept = rng.random(n) >= cfg.dropout_prob
    if n and not kept.any():
        kept[rng.integers(n)] = True
    return err, kept


def resample(t_fix: np.ndarray, xy_fix: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Resample fixes (S,) s / (S, 2) m to times (T,) s: (linear, nearest), each (T, 2).

    Linear interpolation holds the end values outside the fixes' time span.
    """
    lin = np.stack([np.interp(t, t_fix, xy_fix[:, 0]), np.interp(t, t_fix, xy_fix[:, 1])], axis=-1)
    j = np.clip(np.searchsorted(t_fix, t), 1, max(len(t_fix) - 1, 1))
    if len(t_fix) == 1:
        near = np.repeat(xy_fix[:1], len(t), axis=0)
    else:
        left_closer = (t - t_fix[j - 1]) <= (t_fix[j] - t)
        near = xy_fix[np.where(left_closer, j - 1, j)]
    return lin, near


def simulate_gps(
    t: np.ndarray, xy: np.ndarray, cfg: GpsNoiseConfig, rng: np.random.Generator,
    near_building: Callable[[np.ndarray], np.ndarray] | None = None,
    shared: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Noisy GPS of one agent, resampled to its frame times.

    Args:
        t: (T,) increasing frame times, seconds.
        xy: (T, 2) true positions at those times, metres.
        cfg: the error model.
        rng: the source of every draw.
        near_building: maps fix positions (S, 2) m to (S,) bool, True within
            ``cfg.multipath_near_m`` of a building (more multipath there); None: no buildings.
        shared: the scene's shared error, ``shared(t_fix (S,), xy_fix (S, 2)) -> (S, 2)`` metres
            (:class:`SharedGpsField`), added to every fix; None: none.

    Returns:
        ``(interpolated, nearest)``, each (T, 2) metres.
    """
    t = np.asarray(t, dtype=np.float64)
    xy = np.asarray(xy, dtype=np.float64)
    dt = 1.0 / cfg.rate_hz
    phase = rng.random() * dt
    n = int(np.floor((t[-1] - t[0] - phase) / dt)) + 1 if t[-1] - t[0] >= phase else 1
    t_fix = t[0] + phase + dt * np.arange(max(n, 1))
    t_fix = np.minimum(t_fix, t[-1])
    true_fix = np.stack([np.interp(t_fix, t, xy[:, 0]), np.interp(t_fix, t, xy[:, 1])], axis=-1)
    prob = None
    if near_building is not None and cfg.multipath_near_m > 0:
        prob = np.where(near_building(true_fix), min(cfg.outlier_prob * cfg.multipath_factor, 1.0), cfg.outlier_prob)
    err, kept = sample_gps_errors(len(t_fix), cfg, rng, prob)
    if shared is not None:
        err = err + shared(t_fix, true_fix)
    return resample(t_fix[kept], true_fix[kept] + err[kept], t)


@dataclass(frozen=True)
class OdometryNoiseConfig:
    """Dead reckoning: noisy speed and heading integrated from the true start, so error drifts.

    Per step the measured speed is ``v * (1 + scale + sigma_speed_frac * n)`` with a per-agent
    scale error ``scale ~ N(0, sigma_scale_frac**2)``; the measured heading is the true heading
    plus a random walk with increments ``N(0, sigma_heading_rad**2 * dt)`` and a per-agent gyro
    bias ``N(0, sigma_gyro_bias_rad_s**2)`` (rad/s) integrated over time.
    """

    sigma_speed_frac: float = 0.05
    sigma_scale_frac: float = 0.03
    sigma_heading_rad: float = 0.02
    sigma_gyro_bias_rad_s: float = 0.005

    def __post_init__(self) -> None:
        w = "noise.odometry"
        for name in ("sigma_speed_frac", "sigma_scale_frac", "sigma_heading_rad", "sigma_gyro_bias_rad_s"):
            v = getattr(self, name)
            _number(v >= 0, v, f"{w}.{name}", "sigma >= 0")


def simulate_odometry(
    t: np.ndarray, xy: np.ndarray, cfg: OdometryNoiseConfig, rng: np.random.Generator
) -> np.ndarray:
    """Dead-reckoned track (T, 2) metres of one agent from its true track (T, 2) at times (T,) s.

    Starts at the true first position; the error then grows with distance travelled and time.
    """
    t = np.asarray(t, dtype=np.float64)
    xy = np.asarray(xy, dtype=np.float64)
    out = np.empty_like(xy)
    out[0] = xy[0]
    if len(t) < 2:
        return out
    d = np.diff(xy, axis=0)
    dt = np.diff(t)
    dist = np.hypot(d[:, 0], d[:, 1])
    heading = np.arctan2(d[:, 1], d[:, 0])
    n = len(d)
    scale = rng.normal(0.0, cfg.sigma_scale_frac)
    gyro = rng.normal(0.0, cfg.sigma_gyro_bias_rad_s)
    dist_m = dist * (1.0 + scale + cfg.sigma_speed_frac * rng.standard_normal(n))
    drift = np.cumsum(gyro * dt + cfg.sigma_heading_rad * np.sqrt(dt) * rng.standard_normal(n))
    h = heading + drift
    out[1:] = xy[0] + np.cumsum(np.stack([dist_m * np.cos(h), dist_m * np.sin(h)], axis=-1), axis=0)
    return out


def simulate_ego_odometry(speed: np.ndarray, yaw_rate: np.ndarray, dt: float, cfg: OdometryNoiseConfig,
                          rng: np.random.Generator) -> np.ndarray:
    """A vehicle's measured speed and yaw rate (T, 2) from the true ones (T,) m/s and (T,) rad/s
    sampled every ``dt`` s, with the error model of :class:`OdometryNoiseConfig`: speed
    ``v * (1 + scale + sigma_speed_frac * n)`` (scale drawn once), yaw rate plus a gyro bias drawn
    once and white noise of ``sigma_heading_rad / sqrt(dt)`` (whose integral is the heading random
    walk of :func:`simulate_odometry`)."""
    speed = np.asarray(speed, np.float64)
    yaw_rate = np.asarray(yaw_rate, np.float64)
    scale = rng.standard_normal() * cfg.sigma_scale_frac
    bias = rng.standard_normal() * cfg.sigma_gyro_bias_rad_s
    v = speed * (1.0 + scale + cfg.sigma_speed_frac * rng.standard_normal(len(speed)))
    w = yaw_rate + bias + cfg.sigma_heading_rad / np.sqrt(dt) * rng.standard_normal(len(yaw_rate))
    return np.stack([np.maximum(v, 0.0), w], axis=-1)
