"""The catalogue as pytest cases: every case file, every dimension it defines.

quick tier (default, CI): each case at its default resolution against its
L1 gates, with no non-finite value and, in closed periodic boxes, momentum
conserved to round-off; nightly tier (``-m nightly``): the cases of
``tier = "nightly"`` (long runs) the same way, and the convergence study over
the case's resolutions against its minimum orders.  A gate marked ``xfail`` in
the case file is a known failure of the scheme: it is reported as XFAIL
with its reason, and an unexpected pass is an error (the reason is stale).
"""

import numpy as np
import pytest

from sphbench.cases import catalogue, load_case
from sphbench.convergence import converge
from sphbench.runner import run_case

CASES = [pytest.param(case.name, dim, id=f"{case.name}-{dim}d",
                      marks=[pytest.mark.nightly] if case.tier == "nightly" else [])
         for case in catalogue() for dim in sorted(case.dims)]
CONVERGENCE = [(case.name, dim) for case in catalogue() for dim in sorted(case.dims)
               if len(case.resolutions(dim)) >= 2 and case.order_gates(dim)]


def _ids(items):
    return [f"{name}-{dim}d" for name, dim in items]


def _judge(checks, failed_key):
    """Fail on a real failure; xfail on a known one; error on a stale xfail."""
    failures = [c for c in checks if not c["passed"] and not c["xfail"]]
    assert not failures, "; ".join(failed_key(c) for c in failures)
    stale = [c for c in checks if c["passed"] and c["xfail"]]
    assert not stale, f"expected failure now passes, update the case file: {stale}"
    known = [c for c in checks if not c["passed"] and c["xfail"]]
    if known:
        pytest.xfail("; ".join(f"{failed_key(c)}: {c['xfail']}" for c in known))


@pytest.mark.parametrize("name,dim", CASES)
def test_quick_tier(name, dim):
    case = load_case(name)
    result = run_case(case, dim)
    p = result["simulation"].particles
    for field in ("x", "v", "u", "rho", "h", "pressure"):
        assert np.all(np.isfinite(getattr(p, field))), f"non-finite {field}"
    assert all(np.isfinite(v) for v in result["metrics"].values())
    options = result["simulation"].options
    closed = (all(b == "periodic" for b in options.boundary[:dim]) and not np.any(p.frozen)
              and not any(options.gravity))
    if closed:
        # A periodic box without boundary particles or gravity conserves
        # momentum exactly: only round-off accumulated over the run may change
        # it (errors scaled by sqrt(2 M E), see runner.conservation_errors;
        # largest measured 3.1e-12, sr_square at W = 70.7; 3e-17 for Gresho).
        drift = {k: v for k, v in result["conservation"].items() if k.startswith("momentum_")}
        assert all(abs(v) < 1e-10 for v in drift.values()), drift
    xfail = {g.metric: g.xfail for g in case.gates(dim)}
    checks = [dict(g, xfail=xfail.get(g["metric"], "")) for g in result["gates"]]
    assert checks, f"{name} {dim}D has no gates"
    _judge(checks, lambda c: f"{c['metric']} = {c['value']:.4e} > {c['threshold']:.4e}")


@pytest.mark.nightly
@pytest.mark.parametrize("name,dim", CONVERGENCE, ids=_ids(CONVERGENCE))
def test_nightly_convergence(name, dim):
    study = converge(load_case(name), dim, jobs=2)
    assert all("error" not in run for run in study["runs"]), study["runs"]
    assert study["order_gates"], f"{name} {dim}D has no order gates"
    _judge(study["order_gates"], lambda c: f"order of {c['metric']} = {c['order']:.2f} "
                                           f"< {c['minimum']}")
