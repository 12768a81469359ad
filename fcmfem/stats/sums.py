"""The accumulated sums of ``SuspensionStatistics``: the layout of its serialised ``state`` dict
and the per-species updates and reductions of it (moments for eqs 2-33/2-34, ring-buffer lag
sums for eqs 2-39/2-42, velocity histograms for eq 2-37).

The state dict maps names to numpy arrays; N particles, ns species, K = ``max_lag`` lags.
Keys and shapes are the checkpoint format (``state.<key>`` in ``to_dict``) and must not change.
"""

from __future__ import annotations

import numpy as np


def empty_state(max_lag: int, n: int, nspecies: int) -> dict:
    """A fresh state dict for N = n particles of ``nspecies`` species and K = max_lag lags."""
    k, ns = max_lag, nspecies
    return {
        "samples": np.zeros((), int),
        "t": np.zeros(0),
        "temperature_series": np.zeros(0),
        "sum_v": np.zeros((ns, 3)), "sum_vv": np.zeros((ns, 3, 3)),
        "sum_w": np.zeros((ns, 3)), "sum_ww": np.zeros((ns, 3, 3)), "count_w": np.zeros(ns),
        "count": np.zeros(ns),
        "vel_buffer": np.zeros((k, n, 3)), "vel_filled": np.zeros((), int),
        "acf_sum": np.zeros((ns, k, 3)), "acf_count": np.zeros((ns, k)),
        "pos_buffer": np.zeros((k, n, 3)), "pos_filled": np.zeros((), int),
        "msd_sum": np.zeros((ns, k, 3)), "msd_count": np.zeros((ns, k)),
        "stress_sum": np.zeros(()), "stress_samples": np.zeros((), int),
        "wall_stress_sum": np.zeros(2), "wall_samples": np.zeros((), int),
        "last_shear_rate": np.zeros(()), "last_volume": np.zeros(()),
        "g_counts": np.zeros(0), "g_expected": np.zeros(0), "r_edges": np.zeros(0),
        "pdf_edges": np.zeros((0, 3)), "pdf_counts": np.zeros((ns, 0, 3)), "pdf_total": np.zeros(ns),
    }


# --------------------------------------------------------------------------------------------
# Serialisation


def state_arrays(state: dict) -> dict[str, np.ndarray]:
    """Copies of the state arrays under ``state.<key>``."""
    return {f"state.{k}": np.array(v, copy=True) for k, v in state.items()}


def state_from_arrays(d: dict) -> dict:
    """The state dict back from the ``state.<key>`` entries of ``d`` (copies)."""
    return {k[len("state."):]: np.array(v, copy=True) for k, v in d.items() if k.startswith("state.")}


def optional_array(x: float | None) -> np.ndarray:
    """0-d array of x, NaN for None."""
    return np.array(np.nan if x is None else float(x))


def optional_float(x) -> float | None:
    """Inverse of ``optional_array``: None for NaN."""
    x = float(np.asarray(x))
    return None if np.isnan(x) else x


# --------------------------------------------------------------------------------------------
# Updates, one sample at a time


def add_moments(state: dict, species: np.ndarray, nspecies: int, key1: str, key2: str, count_key: str,
                v: np.ndarray) -> None:
    """Add per species s: sum of v (ns,3) to state[key1], sum of v v^T (ns,3,3) to state[key2] and
    the number of particles (ns,) to state[count_key]. v: (N,3); species: (N,) labels."""
    for s in range(nspecies):
        vs = v[species == s]
        state[key1][s] += vs.sum(axis=0)
        state[key2][s] += vs.T @ vs
        state[count_key][s] += vs.shape[0]


def add_lag_sums(state: dict, species: np.ndarray, nspecies: int, max_lag: int, buf_key: str, fill_key: str,
                 sum_key: str, count_key: str, x: np.ndarray, product: bool) -> None:
    """Lag sums against the ring buffer: products (autocorrelation) or squared differences (MSD).

    The buffer state[buf_key] (K,N,3) holds the last K = max_lag samples, the newest at slot
    (filled - 1) % K with filled = state[fill_key].  x: (N,3) the new sample.  Adds, per species
    and lag k < min(filled, K), the sum over particles of x(t - k) x(t) (product) or
    (x(t) - x(t - k))^2 to state[sum_key] (ns,K,3) and the number of terms to state[count_key] (ns,K).
    """
    k = max_lag
    filled = int(state[fill_key])
    slot = filled % k
    state[buf_key][slot] = x
    filled += 1
    state[fill_key] = np.array(filled)
    nlag = min(filled, k)
    lags = np.arange(nlag)
    past = state[buf_key][(slot - lags) % k]  # (nlag,N,3), lag 0 first
    if product:
        terms = past * x[None]
    else:
        terms = (x[None] - past) ** 2
    for s in range(nspecies):
        sel = species == s
        state[sum_key][s, :nlag] += terms[:, sel].sum(axis=1)
        state[count_key][s, :nlag] += np.count_nonzero(sel)


def add_pdf_counts(state: dict, species: np.ndarray, nspecies: int, v: np.ndarray, bins: int,
                   width: float) -> None:
    """Histogram the fluctuations v (N,3) per species and component into state["pdf_counts"]
    (ns,bins,3).  The bin edges (bins+1,3), +-width standard deviations of the first sample with
    fluctuations in every component, are fixed then; before, nothing is counted."""
    if state["pdf_edges"].shape[0] == 0:
        std = v.std(axis=0)
        if not np.all(std > 0):
            return  # no fluctuation yet to set the velocity scale
        state["pdf_edges"] = np.stack([np.linspace(-width * s, width * s, bins + 1) for s in std], axis=1)
        state["pdf_counts"] = np.zeros((nspecies, bins, 3))
    for s in range(nspecies):
        vs = v[species == s]
        for c in range(3):
            state["pdf_counts"][s, :, c] += np.histogram(vs[:, c], bins=state["pdf_edges"][:, c])[0]
        state["pdf_total"][s] += vs.shape[0]


# --------------------------------------------------------------------------------------------
# Reductions


def species_slice(species: int | None) -> slice:
    """Rows of the per-species sums to reduce: one species, or all for None."""
    return slice(None) if species is None else slice(species, species + 1)


def covariance_from_sums(state: dict, key1: str, key2: str, count_key: str, species: int | None) -> np.ndarray | None:
    """<v v^T> - <v><v>^T (3,3) from the moments of ``add_moments`` (eqs 2-33, 2-34), for one
    species or all; None without samples."""
    sel = species_slice(species)
    cnt = state[count_key][sel].sum()
    if cnt == 0:
        return None
    mean = state[key1][sel].sum(axis=0) / cnt
    return state[key2][sel].sum(axis=0) / cnt - np.outer(mean, mean)
