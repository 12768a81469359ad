"""Summary of a dynamic FCM run against the thesis's tables 2-2 and 2-3 (phi = 10%).

Reads the ``results.json`` of a (finished or running) dynamic run, with its statistics
recomputed from ``checkpoint.npz`` next to it when there is one, and prints what
docs/suspensions.md tabulates: the velocity-fluctuation covariance T_ij, the rotation
covariance w_ij, the first zero and integral of the autocorrelations (eqs 2-39, 2-40), the
self-diffusivities from the autocorrelation (eq 2-41) and from the mean-square displacement
(eq 2-42, with its local log-log slope, so one sees whether the diffusive regime is reached),
the short-time mobility M_2 (eq 2-43) and the effective viscosity (eq 2-56).  Output in units
of a (the mean radius in the file) and 1/gamma (``--shear-rate``, default 1 as in the study's
scene), as the thesis.

    /usr/bin/python3 benchmarks/dynamic_report.py out/dynamic-study/results.json [--shear-rate 1]
        [--figure docs/img/dynamic-study.png]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fcmfem.stats import local_log_slope  # noqa: E402

#: Thesis values at phi = 10% (tables 2-2 and 2-3).
THESIS = {"sqrt_T22": 0.169, "M2": 0.133, "T_c1": 1.16, "T_c2": 8.8, "T_L": 0.24}


def first_zero(t: np.ndarray, r: np.ndarray) -> float | None:
    """First time where the autocorrelation r(t) crosses zero (linear interpolation)."""
    neg = np.flatnonzero(r <= 0.0)
    if neg.size == 0:
        return None
    k = int(neg[0])
    return float(t[k - 1] + (t[k] - t[k - 1]) * r[k - 1] / (r[k - 1] - r[k])) if k > 0 else float(t[0])


def msd_summary(t: np.ndarray, msd: np.ndarray) -> dict:
    """Late-time slope D = d msd / 2 dt over the last fifth of the (reliable) lags, and the log-log slope there
    (t in 1/gamma, msd in a^2)."""
    late = t >= 0.8 * t[-1]
    d = float(np.polyfit(t[late], msd[late], 1)[0] / 2.0)
    pos = t > 0
    slope = local_log_slope(t[pos], msd[pos])
    finite = np.isfinite(slope)
    return {"D_late": d, "loglog_slope_last": float(slope[finite][-1]) if finite.any() else None,
            "t_max": float(t[-1])}


def recomputed_statistics(checkpoint: Path) -> dict:
    """The ``statistics`` of a run recomputed by this version of ``fcmfem.stats`` from the
    accumulated sums in its checkpoint (no g(r) domain needed: the sums are stored)."""
    from fcmfem.stats import SuspensionStatistics

    with np.load(checkpoint, allow_pickle=False) as z:
        arrays = {k[4:]: z[k] for k in z.files if k.startswith("sta_")}
    return SuspensionStatistics.from_arrays(arrays).results()


def load(path: Path) -> tuple[dict, dict, float]:
    """results.json, its statistics (recomputed from checkpoint.npz beside it if there is one)
    and the mean radius."""
    r = json.loads(path.read_text())
    checkpoint = path.with_name("checkpoint.npz")
    s = recomputed_statistics(checkpoint) if checkpoint.is_file() else r["statistics"]
    return r, s, float(np.mean(r["radii"]))


def report(path: Path, gamma: float = 1.0) -> dict:
    r, s, a = load(path)
    T = np.array(s["T"]) / (gamma * a) ** 2
    out = {"time": r.get("time"), "samples": s.get("samples"), "T_diag": np.diag(T).tolist(),
           "sqrt_T22": float(np.sqrt(T[1, 1])), "w_diag": np.diag(np.array(s["w"]) / gamma**2).tolist(),
           "effective_viscosity": s.get("effective_viscosity"),
           "msd_reliable_lag": None if s.get("msd_reliable_lag") is None else s["msd_reliable_lag"] * gamma}
    dscale = 1.0 / (gamma * a * a)
    for key, src in (("D22_msd_detected", "D22"), ("D33_msd_detected", "D33"),
                     ("D22_autocorrelation", "D22_autocorrelation"), ("D33_autocorrelation", "D33_autocorrelation")):
        out[key] = None if s.get(src) is None else s[src] * dscale
    out["integral_time"] = {k: v * gamma for k, v in (s.get("integral_time") or {}).items()}
    ac = s["autocorrelation"]
    t_ac = np.array(ac["t"]) * gamma
    out["T_c1"] = {c: first_zero(t_ac, np.array(ac[c])) for c in ("R22", "R33")}
    # The integral over the whole lag window picks up the weak negative tail and the noise of
    # R beyond decorrelation; the thesis's T_L is read where its R has decayed (T_c2 = 8.8):
    # give the running integral there too, and the D = T T_L it implies.
    cut = t_ac <= THESIS["T_c2"] * (1 + 1e-12)
    dt_ac = t_ac[1] - t_ac[0]
    for k in (2, 3):
        r_c = np.array(ac[f"R{k}{k}"])[cut]
        tl = float(dt_ac * (r_c.sum() - 0.5 * (r_c[0] + r_c[-1])))
        out[f"T_L{k}_to_T_c2"] = tl
        out[f"D{k}{k}_autocorrelation_to_T_c2"] = float(T[k - 1, k - 1] * tl)
    m = s["msd"]
    t = np.array(m["t"]) * gamma
    reliable = t <= out["msd_reliable_lag"] * (1 + 1e-12)
    for c in ("y", "z"):
        out[f"msd_{c}"] = msd_summary(t[reliable], np.array(m[c])[reliable] / a**2)
    # M_2 (eq 2-43) at gamma t = 1: sqrt(<dx_2^2>) / (a t gamma)
    k = int(np.argmin(np.abs(t - 1.0)))
    out["M2_at_gamma_t_1"] = float(np.sqrt(m["y"][k]) / (a * t[k]))
    out["warnings"] = r.get("warnings", [])
    return out


def figure(path: Path, out: Path, gamma: float = 1.0) -> None:
    """R22, R33 (fig 2-14) and MSD / 2t (fig 2-15b) of a run, in units of a and 1/gamma."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    _, s, a = load(path)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.4))
    ac = s["autocorrelation"]
    t = np.array(ac["t"]) * gamma
    for c in ("R22", "R33"):
        ax1.plot(t, ac[c], label=c)
    ax1.axhline(0.0, color="k", lw=0.5)
    ax1.axvline(THESIS["T_c2"], color="grey", ls=":", lw=0.8)
    ax1.set(xlabel=r"$\gamma t$", ylabel="R", xlim=(0, min(20.0, float(t[-1]))), title="velocity autocorrelation (eq 2-39)")
    ax1.legend()
    m = s["msd"]
    tm = np.array(m["t"]) * gamma
    ok = (tm > 0) & (tm <= s["msd_reliable_lag"] * gamma * (1 + 1e-12))
    for c in ("y", "z"):
        ax2.plot(tm[ok], np.array(m[c])[ok] / (2 * a * a * tm[ok]), label=f"<d{c}^2>/2t")
    ax2.axhline(THESIS["sqrt_T22"] ** 2 * THESIS["T_L"], color="grey", ls=":", lw=0.8, label="thesis T22 T_L")
    ax2.set(xlabel=r"$\gamma t$", ylabel=r"$D / \gamma a^2$", title="MSD / 2t (fig 2-15b)")
    ax2.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=90)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("results", type=Path)
    p.add_argument("--shear-rate", type=float, default=1.0)
    p.add_argument("--figure", type=Path, default=None, help="also draw R and MSD/2t into this PNG")
    a = p.parse_args(argv)
    out = report(a.results, a.shear_rate)
    if a.figure is not None:
        figure(a.results, a.figure, a.shear_rate)
    print(json.dumps(out, indent=1))
    print(f"# thesis (phi = 10%): {THESIS}")


if __name__ == "__main__":
    main()
