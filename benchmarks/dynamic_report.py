"""Summary of a dynamic FCM run against the thesis's tables 2-2 and 2-3 (phi = 10%).

Reads the ``results.json`` of a (finished or running) dynamic run and prints what
docs/suspensions.md tabulates: the velocity-fluctuation covariance T_ij, the rotation
covariance w_ij, the first zero and integral of the autocorrelations (eqs 2-39, 2-40), the
self-diffusivities from the autocorrelation (eq 2-41) and from the mean-square displacement
(eq 2-42, with its local log-log slope, so one sees whether the diffusive regime is reached),
the short-time mobility M_2 (eq 2-43) and the effective viscosity (eq 2-56).  Output in units
of a (the mean radius in the file) and 1/gamma (``--shear-rate``, default 1 as in the study's
scene), as the thesis.

    /usr/bin/python3 benchmarks/dynamic_report.py out/dynamic-study/results.json [--shear-rate 1]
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
THESIS = {"sqrt_T22": 0.169, "M2": 0.133, "T_c1": 1.16, "T_L": 0.24}


def first_zero(t: np.ndarray, r: np.ndarray) -> float | None:
    """First time where the autocorrelation r(t) crosses zero (linear interpolation)."""
    neg = np.flatnonzero(r <= 0.0)
    if neg.size == 0:
        return None
    k = int(neg[0])
    return float(t[k - 1] + (t[k] - t[k - 1]) * r[k - 1] / (r[k - 1] - r[k])) if k > 0 else float(t[0])


def msd_summary(t: np.ndarray, msd: np.ndarray) -> dict:
    """Late-time slope D = d msd / 2 dt over the last fifth of the lags, and the log-log slope there
    (t in 1/gamma, msd in a^2)."""
    late = t >= 0.8 * t[-1]
    d = float(np.polyfit(t[late], msd[late], 1)[0] / 2.0)
    pos = t > 0
    slope = local_log_slope(t[pos], msd[pos])
    finite = np.isfinite(slope)
    return {"D_late": d, "loglog_slope_last": float(slope[finite][-1]) if finite.any() else None,
            "t_max": float(t[-1])}


def report(path: Path, gamma: float = 1.0) -> dict:
    r = json.loads(path.read_text())
    s = r["statistics"]
    a = float(np.mean(r["radii"]))
    T = np.array(s["T"]) / (gamma * a) ** 2
    out = {"time": r.get("time"), "samples": s.get("samples"), "T_diag": np.diag(T).tolist(),
           "sqrt_T22": float(np.sqrt(T[1, 1])), "w_diag": np.diag(np.array(s["w"]) / gamma**2).tolist(),
           "effective_viscosity": s.get("effective_viscosity")}
    dscale = 1.0 / (gamma * a * a)
    for key, src in (("D22_msd_detected", "D22"), ("D33_msd_detected", "D33"),
                     ("D22_autocorrelation", "D22_autocorrelation"), ("D33_autocorrelation", "D33_autocorrelation")):
        out[key] = None if s.get(src) is None else s[src] * dscale
    out["integral_time"] = {k: v * gamma for k, v in (s.get("integral_time") or {}).items()}
    ac = s["autocorrelation"]
    t_ac = np.array(ac["t"]) * gamma
    out["T_c1"] = {c: first_zero(t_ac, np.array(ac[c])) for c in ("R22", "R33")}
    m = s["msd"]
    t = np.array(m["t"]) * gamma
    for c in ("y", "z"):
        out[f"msd_{c}"] = msd_summary(t, np.array(m[c]) / a**2)
    # M_2 (eq 2-43) at gamma t = 1: sqrt(<dx_2^2>) / (a t gamma)
    k = int(np.argmin(np.abs(t - 1.0)))
    out["M2_at_gamma_t_1"] = float(np.sqrt(m["y"][k]) / (a * t[k]))
    out["warnings"] = r.get("warnings", [])
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("results", type=Path)
    p.add_argument("--shear-rate", type=float, default=1.0)
    a = p.parse_args(argv)
    out = report(a.results, a.shear_rate)
    print(json.dumps(out, indent=1))
    print(f"# thesis (phi = 10%): {THESIS}")


if __name__ == "__main__":
    main()
