"""Single-particle dispersion: Lagrangian autocorrelation and integral time (eqs 2-39 to
2-41), mean-square displacement and the diffusivity of its linear regime (eq 2-42)."""

from __future__ import annotations

import numpy as np


# --------------------------------------------------------------------------------------------
# Lagrangian autocorrelation, eqs 2-39 to 2-41


def autocorrelation(fluctuations: np.ndarray, max_lag: int) -> np.ndarray:
    """R(k dt) of eq 2-39 for k = 0..max_lag-1, averaged over particles and time origins.

    Args:
        fluctuations: (S,N) or (S,N,C) samples at a fixed interval.
        max_lag: number of lags (at most S).

    Returns:
        (max_lag,) or (max_lag,C): covariance at lag k over its variance (lag 0).
    """
    v = np.asarray(fluctuations, dtype=float)
    squeeze = v.ndim == 2
    if squeeze:
        v = v[..., None]
    mean = v.reshape(-1, v.shape[-1]).mean(axis=0)
    s = v.shape[0]
    max_lag = min(max_lag, s)
    # <v(tau) v(tau + t)> over the origins available at that lag, minus the overall mean^2
    c = np.array([np.einsum("snc,snc->c", v[: s - k], v[k:]) / ((s - k) * v.shape[1]) for k in range(max_lag)])
    c = c - mean**2
    r = c / c[0]
    return r[:, 0] if squeeze else r


def integral_time(correlation: np.ndarray, dt: float) -> np.ndarray:
    """T_L = int_0^{t_max} R dt (eq 2-40) by the trapezoidal rule over every lag given.

    R must have decayed within the lags given; negative loops (fig 2-14) are included.
    (K,) or (K,C) -> scalar or (C,).
    """
    r = np.asarray(correlation, dtype=float)
    return dt * (r.sum(axis=0) - 0.5 * (r[0] + r[-1]))


def autocorrelation_diffusivity(variance: np.ndarray, correlation: np.ndarray, dt: float) -> np.ndarray:
    """D_aa = T_aa T_L (eq 2-41, dimensional)."""
    return np.asarray(variance) * integral_time(correlation, dt)


# --------------------------------------------------------------------------------------------
# Mean-square displacement and diffusivity, eq 2-42


def mean_square_displacement(displacements: np.ndarray, max_lag: int) -> np.ndarray:
    """<(x(t + k dt) - x(t))^2> for k = 0..max_lag-1 over particles and origins t.

    Args:
        displacements: (S,N,C) unwrapped positions (or displacements from a fixed start).
        max_lag: number of lags.

    Returns:
        (max_lag, C).
    """
    x = np.asarray(displacements, dtype=float)
    s = x.shape[0]
    max_lag = min(max_lag, s)
    return np.array([np.mean((x[k:] - x[: s - k]) ** 2, axis=(0, 1)) for k in range(max_lag)])


def local_log_slope(t: np.ndarray, msd: np.ndarray, window: float = 2.0) -> np.ndarray:
    """d ln(msd) / d ln(t) by least squares over t' in [t / sqrt(window), t sqrt(window)].

    t, msd: (K,) with t > 0 and msd > 0.  Returns (K,), nan where the window is not fully
    inside the data.
    """
    lt, lm = np.log(t), np.log(msd)
    half = 0.5 * np.log(window)
    out = np.full(t.shape, np.nan)
    for k in range(t.size):
        if lt[k] - half < lt[0] - 1e-12 or lt[k] + half > lt[-1] + 1e-12:
            continue
        sel = np.abs(lt - lt[k]) <= half + 1e-12
        if np.count_nonzero(sel) >= 3:
            out[k] = np.polyfit(lt[sel], lm[sel], 1)[0]
    return out


def diffusive_regime(t: np.ndarray, msd: np.ndarray, tol: float = 0.15, window: float = 2.0,
                     min_span: float = 2.0) -> slice | None:
    """Indices of the long-time tail where msd grows linearly, or None.

    The tail starts at the earliest lag from which every local log-log slope (over a
    ``window`` factor in t) is within ``tol`` of 1 up to the last lag, and must cover a factor
    ``min_span`` in t; otherwise the motion is not (yet) diffusive.
    """
    t = np.asarray(t, dtype=float)
    msd = np.asarray(msd, dtype=float)
    ok = (t > 0) & (msd > 0)
    if np.count_nonzero(ok) < 5:
        return None
    idx = np.flatnonzero(ok)
    slope = local_log_slope(t[idx], msd[idx], window)
    defined = np.flatnonzero(~np.isnan(slope))
    if defined.size == 0:
        return None
    good = np.abs(slope[defined] - 1.0) <= tol
    if not good[-1]:
        return None
    first_bad = np.flatnonzero(~good)
    start = defined[first_bad[-1] + 1] if first_bad.size else defined[0]
    # the slope at a point uses a window around it: the linear regime reaches half a window below
    t_start = t[idx[start]] / np.sqrt(window)
    begin = idx[np.searchsorted(t[idx], t_start * (1 - 1e-12))]
    if t[idx[-1]] / t[begin] < min_span:
        return None
    return slice(int(begin), int(idx[-1]) + 1)


# D22/D33 of every run: FCM (SuspensionStatistics) and DPS (dps_stats.self_diffusivity)
def diffusivity(t: np.ndarray, msd: np.ndarray, tol: float = 0.15, window: float = 2.0,
                min_span: float = 2.0) -> float | None:
    """D = (1/2) d msd / dt in the detected diffusive regime (eq 2-42, dimensional), or None."""
    reg = diffusive_regime(t, msd, tol, window, min_span)
    if reg is None:
        return None
    slope = np.polyfit(np.asarray(t)[reg], np.asarray(msd)[reg], 1)[0]
    return float(0.5 * slope)

