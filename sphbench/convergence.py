"""Convergence studies: one case at several resolutions, L1 errors and fitted orders."""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from sphbench.cases import Case, load_case
from sphbench.metrics import fit_convergence, fit_self_convergence
from sphbench.problems import family
from sphbench.processes import end_with_parent, worker_context


def _run_one(case_path: str, dim: int, resolution: int, threads: int, overrides: dict,
             progress=None) -> dict:
    from sphbench.runner import run_case
    case = load_case(case_path)
    try:
        result = run_case(case, dim, resolution=resolution, threads=threads, overrides=overrides,
                          progress=progress)
    except Exception as error:   # a failed resolution is recorded, the study goes on
        return {"resolution": resolution, "error": f"{type(error).__name__}: {error}"}
    result.pop("simulation")
    return result


def converge(case: Case, dim: int, resolutions: list[int] | None = None, jobs: int = 1,
             overrides: dict | None = None, threads: int | None = None,
             progress=None) -> dict:
    """Run every resolution (``jobs`` at a time, one thread each when jobs > 1)
    and fit L1 ~ dx^order for each metric; dx = 1 / resolution.  A family's
    ``REFERENCE_METRICS`` (name prefixes of metrics that are values, not
    errors) get the order of their self-convergence instead.

    ``progress(fraction)`` (serial runs only) reports the share of runs done."""
    resolutions = sorted(resolutions or case.resolutions(dim))
    if len(resolutions) < 2:
        raise ValueError(f"case {case.name!r} needs at least two resolutions in {dim}-D")
    overrides = overrides or {}
    threads = 1 if jobs > 1 else threads
    args = [(str(case.path), dim, r, threads, overrides) for r in resolutions]
    if jobs > 1:
        with ProcessPoolExecutor(max_workers=jobs, initializer=end_with_parent,
                                 initargs=(os.getpid(),), mp_context=worker_context()) as pool:
            runs = list(pool.map(_run_one, *zip(*args, strict=True)))
    else:
        runs = []
        for index, a in enumerate(args):
            step = None
            if progress is not None:
                def step(fraction, index=index):
                    progress((index + fraction) / len(args))
            runs.append(_run_one(*a, progress=step))
    good = [r for r in runs if "error" not in r]
    fits = {}
    # A family's reference metrics are values of the flow, not errors: their
    # order is that of self-convergence (sphbench.metrics.fit_self_convergence).
    reference = getattr(family(case.family), "REFERENCE_METRICS", ())
    if len(good) >= 2:
        spacing = 1.0 / np.array([r["resolution"] for r in good], dtype=float)
        for metric in good[0]["metrics"]:
            values = np.array([r["metrics"][metric] for r in good])
            self_convergence = metric.startswith(reference)
            try:
                fit = (fit_self_convergence if self_convergence else fit_convergence)(
                    spacing, values)
                fits[metric] = {"order": fit.order, "stderr": fit.stderr}
            except ValueError as error:
                fits[metric] = {"order": float("nan"), "stderr": float("nan"),
                                "error": str(error)}
            if self_convergence:
                fits[metric]["kind"] = "self-convergence"
    checks = []
    for gate in case.order_gates(dim) if not overrides and resolutions == sorted(
            case.resolutions(dim)) else []:
        order = fits.get(gate.metric, {}).get("order", float("nan"))
        checks.append({"metric": gate.metric, "order": order, "minimum": gate.minimum,
                       "theory": gate.theory, "xfail": gate.xfail,
                       "passed": bool(np.isfinite(order) and order >= gate.minimum)})
    return {"case": case.name, "dim": dim, "runs": runs, "fits": fits, "order_gates": checks,
            "passed": all(c["passed"] or c["xfail"] for c in checks)
            and len(good) == len(runs)}


def default_jobs() -> int:
    return max(1, min(2, os.cpu_count() or 1))
