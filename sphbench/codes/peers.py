"""What the adapters of the peer codes (SWIFT, PHANTOM) share: finding an
executable, which cases a hydrodynamics-only mapping can express, and the
box that holds an open axis inside a periodic one."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from sphbench.cases import Case
from sphbench.score import unscorable


def find_executable(label: str, path: str | None, environment: str, command: str,
                    hint: str) -> Path:
    """``path``, else ``$environment``, else ``command`` on PATH; a missing or
    unusable one is a CodeError naming it (``hint``: how to build it)."""
    from sphbench.codes import CodeError

    candidate = path or os.environ.get(environment) or shutil.which(command)
    if not candidate:
        raise CodeError(f"no {label} executable: give its path (--code-path) or set "
                        f"${environment} ({hint}; README)")
    found = Path(candidate)
    if not (found.is_file() and os.access(found, os.X_OK)):
        raise CodeError(f"{label} executable {str(found)!r} does not exist or cannot run")
    return found


def build_dimension(environment: str) -> int:
    """The dimension a peer was compiled for: ``$environment``, default 3."""
    return int(os.environ.get(environment, "3"))


def hydro_only(case: Case, dim: int, label: str, families, dimension_environment: str
               ) -> str | None:
    """Why a hydrodynamics-only mapping cannot express or score the case, or
    None: a family it does not map, another dimension than the build's, no
    time to run, mirror walls, gravity."""
    reason = unscorable(case, dim)
    if reason:
        return reason
    if case.family not in families:
        return (f"family {case.family!r} is not mapped to {label} (the adapter maps "
                f"{', '.join(families)})")
    built = build_dimension(dimension_environment)
    if dim != built:
        return (f"the {label} build is {built}-D (${dimension_environment}); its dimension "
                f"is fixed when it is compiled")
    params = case.parameters
    if not float(params["t_end"]) > 0.0:
        return "t_end = 0: there is nothing to run"
    if params.get("wall", "frozen") != "frozen":
        return f"mirror walls have no {label} counterpart"
    options = case.options(params, dim)
    if options.self_gravity != "none" or options.external_potential != "none" \
            or any(options.gravity):
        return f"gravity is not mapped to {label}"
    return None


def periodic_box(options, x: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corners of a box periodic on every axis that holds the
    case: a periodic axis is the case's, an open one twice the particles'
    extent (at least ``margin``), centred on them, so that the empty half
    keeps the two ends apart as they are in the open case."""
    ndim = x.shape[1]
    lower, upper = np.zeros(3), np.ones(3)
    for axis in range(ndim):
        if options.boundary[axis] == "periodic":
            lower[axis], upper[axis] = options.lower[axis], options.upper[axis]
        else:
            low, high = x[:, axis].min(), x[:, axis].max()
            extent = max(high - low, margin)
            lower[axis] = low - 0.5 * extent
            upper[axis] = lower[axis] + 2.0 * extent
    return lower, upper
