"""Regression detection: each metric of a run against its accepted baseline.

A metric's tolerance is tol = max(rtol |baseline|, atol), and its direction
says what "worse" means:

  lower   (default) closer to zero is better: regressed when
          |value| > |baseline| + tol, improved when |value| < |baseline| - tol
  higher  larger is better (fitted orders): regressed when value < baseline - tol
  either  any change beyond tol is a regression (e.g. a growth rate)

A metric that became NaN (or missing) where the baseline had a value has
regressed; one without a baseline is 'new'.  Tolerances come from, in order:
the case file's ``[regression.METRIC]`` table, the problem family's
``REGRESSION`` dict, the defaults per metric kind below.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Defaults per metric kind.  Results are bit-for-bit reproducible for any
#: thread count, so a change is a change of code, compiler or flags; 5 % in
#: an L1 error is what a scheme change shows, smaller shifts are flagged as
#: unchanged.  The absolute floors keep round-off level metrics (the density
#: error on a lattice, conservation errors) from flagging noise.
DEFAULT_TOLERANCES = {
    "accuracy": {"rtol": 0.05, "atol": 1e-12, "direction": "lower"},
    "order": {"rtol": 0.0, "atol": 0.1, "direction": "higher"},
    "conservation": {"rtol": 0.25, "atol": 1e-10, "direction": "lower"},
}


@dataclass(frozen=True)
class Tolerance:
    rtol: float
    atol: float
    direction: str

    def band(self, baseline: float) -> float:
        return max(self.rtol * abs(baseline), self.atol)


def tolerance_for(metric: str, kind: str, case_regression: dict | None = None,
                  family_regression: dict | None = None) -> Tolerance:
    settings = dict(DEFAULT_TOLERANCES[kind])
    for source in (family_regression or {}, case_regression or {}):
        settings.update(source.get(metric, {}))
    return Tolerance(float(settings["rtol"]), float(settings["atol"]), settings["direction"])


def verdict(value: float | None, baseline: float | None, tolerance: Tolerance) -> str:
    """'regressed', 'improved', 'unchanged' or 'new' (no baseline)."""
    if baseline is None or not math.isfinite(baseline):
        return "new"
    if value is None or not math.isfinite(value):
        return "regressed"
    band = tolerance.band(baseline)
    if tolerance.direction == "lower":
        change = abs(value) - abs(baseline)
    elif tolerance.direction == "higher":
        change = baseline - value
    else:
        return "regressed" if abs(value - baseline) > band else "unchanged"
    if change > band:
        return "regressed"
    if change < -band:
        return "improved"
    return "unchanged"


def compare_run(history, run_id: int) -> list[dict]:
    """Every metric of the run's cases against the current baselines of the
    code that ran each case."""
    from sphbench.cases import CaseError, load_case
    from sphbench.problems import family

    baselines = history.baselines()
    metrics = history.metrics_frame(run_id)
    case_settings: dict[str, tuple[dict, dict]] = {}
    out = []
    for row in metrics.itertuples(index=False):
        if row.case_name not in case_settings:
            try:
                case = load_case(row.case_name)
                case_settings[row.case_name] = (case.regression,
                                                getattr(family(case.family), "REGRESSION", {}))
            except (CaseError, ValueError):
                case_settings[row.case_name] = ({}, {})  # a case no longer in the catalogue
        case_regression, family_regression = case_settings[row.case_name]
        tolerance = tolerance_for(row.metric, row.kind, case_regression, family_regression)
        # Each code is held to its own baseline.
        base = baselines.get((row.code, row.case_name, row.dim, row.metric))
        value = None if row.value is None or math.isnan(row.value) else float(row.value)
        baseline_value = base["value"] if base else None
        out.append({"case_id": int(row.case_id), "case": row.case_name, "dim": int(row.dim),
                    "code": row.code,
                    "metric": row.metric, "kind": row.kind, "value": value,
                    "baseline_value": baseline_value,
                    "baseline_run_id": base["run_id"] if base else None,
                    "rtol": tolerance.rtol, "atol": tolerance.atol,
                    "direction": tolerance.direction,
                    "verdict": verdict(value, baseline_value, tolerance)})
    return out


def relative_change(value: float | None, baseline: float | None) -> float | None:
    if value is None or baseline is None or not math.isfinite(value) or baseline == 0:
        return None
    return (value - baseline) / abs(baseline)
