"""Validation cases: a test asserts a measured value against an independent reference *and*
records the comparison, so that ``docs/validation.md`` lists what the suite actually measured.

    from validation import check_close, check_below

    check_close("single sphere V, periodic box L = 10a", v, hasimoto, rtol=2e-3,
                reference="Hasimoto 1959, V 6 pi mu a/F = 1 - 2.8373 a/L + 4 (a/L)^3",
                tolerance_from="P2 mesh error h^3 at h = sigma'/1.5 (docs/fem.md)")

The assertion is the test's own: a failure raises AssertionError with the numbers.  When the
environment variable ``FCMFEM_VALIDATION_LOG`` names a file, each call appends one JSON line
(case, reference, measured, expected, tolerance, passed, the test's node id) to it;
``benchmarks/validate.py`` runs the suite that way and builds the report's table.  Without the
variable nothing is written, so the ordinary test run is unchanged.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

LOG_ENV = "FCMFEM_VALIDATION_LOG"


def _test_id() -> str:
    """pytest's node id of the running test, without the phase suffix."""
    return os.environ.get("PYTEST_CURRENT_TEST", "").split(" (")[0]


def _record(row: dict) -> None:
    path = os.environ.get(LOG_ENV)
    if not path:
        return
    row = {"test": _test_id(), **row}
    with Path(path).open("a", encoding="utf-8") as fh:
        fh.write(json.dumps(row) + "\n")


def _scalar(x) -> float:
    """Largest magnitude of an array-valued measurement (its worst component), or the scalar."""
    a = np.asarray(x, dtype=float)
    return float(a.reshape(-1)[np.argmax(np.abs(a))]) if a.size > 1 else float(a)


def check_close(case: str, measured, expected, *, reference: str, tolerance_from: str,
                rtol: float = 0.0, atol: float = 0.0) -> None:
    """Assert |measured - expected| <= atol + rtol |expected| (elementwise) and record it.

    measured, expected: scalars or arrays of one shape; the recorded value is the worst
    component's (the error is the largest elementwise error).  ``reference`` names the
    independent truth (analytic result, thesis equation/table, other code); ``tolerance_from``
    says where the tolerance comes from (the method's known accuracy, a statistical error).
    """
    m = np.asarray(measured, dtype=float)
    e = np.broadcast_to(np.asarray(expected, dtype=float), m.shape)
    err = np.abs(m - e)
    bound = atol + rtol * np.abs(e)
    passed = bool(np.all(err <= bound))
    worst = int(np.argmax(err - bound)) if m.size > 1 else 0
    rel = float(err.reshape(-1)[worst] / abs(e.reshape(-1)[worst])) if e.reshape(-1)[worst] != 0 else None
    tol = " + ".join(s for s in (f"{rtol:.2g} rel" if rtol else "", f"{atol:.2g} abs" if atol else "") if s)
    _record({"case": case, "reference": reference, "measured": float(m.reshape(-1)[worst]),
             "expected": float(e.reshape(-1)[worst]), "error": float(err.reshape(-1)[worst]),
             "relative_error": rel, "tolerance": tol or "exact", "tolerance_from": tolerance_from,
             "passed": passed})
    assert passed, (f"{case}: measured {m.reshape(-1)[worst]:.6g}, expected {e.reshape(-1)[worst]:.6g} "
                    f"({reference}); error {err.reshape(-1)[worst]:.3g} > {tol} ({tolerance_from})")


def check_bound(case: str, measured, *, reference: str, tolerance_from: str,
                below: float | None = None, above: float | None = None) -> None:
    """Assert above <= measured <= below (either may be None) and record it.

    For quantities whose truth is a bound or a limit (a convergence rate at least p, an error
    below a level, an iteration count): ``reference`` names what sets the bound.
    """
    value = _scalar(measured)
    passed = (below is None or value <= below) and (above is None or value >= above)
    parts = [f">= {above:.4g}" if above is not None else "", f"<= {below:.4g}" if below is not None else ""]
    tol = " and ".join(p for p in parts if p)
    _record({"case": case, "reference": reference, "measured": value, "expected": None, "error": None,
             "relative_error": None, "tolerance": tol, "tolerance_from": tolerance_from, "passed": bool(passed)})
    assert passed, f"{case}: measured {value:.6g}, required {tol} ({reference}; {tolerance_from})"
