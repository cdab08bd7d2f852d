"""Advection of a density sine wave through a periodic box (1D and 2D).

Setup.  rho = rho0 (1 + A sin(2 pi x)), uniform pressure, uniform velocity
v_x.  Equal-mass particles: a lattice whose x coordinates are mapped
through the inverse of the cumulative mass, so that the particle density
follows the profile exactly in the continuum; each particle gets
u = P / ((gamma - 1) rho(x)).

Analysis.  The exact solution is the initial profile translated by v_x t;
volume-weighted L1 error of the density.
"""

from __future__ import annotations

import numpy as np
from scipy import optimize

from sphbench.core import Options, Particles, Simulation
from sphbench.ics.lattice import DEFAULT_LATTICE, cell_sides, fill_box
from sphbench.metrics import error_norms

DEFAULTS = {
    "rho0": 1.0,
    "amplitude": 0.1,
    "pressure": 1.0,
    "velocity": 1.0,
    "t_end": 1.0,
    "lattice": "",
}
#: Parameters that must be > 0 (checked when a case is read).
POSITIVE = ("rho0", "pressure")


def density(params: dict, x) -> np.ndarray:
    return params["rho0"] * (1.0 + params["amplitude"] * np.sin(2.0 * np.pi * np.asarray(x)))


def _cumulative(params: dict, x):
    """Mass per unit cross-section from 0 to x, over rho0."""
    a = params["amplitude"]
    return x + a / (2.0 * np.pi) * (1.0 - np.cos(2.0 * np.pi * x))


def _invert_cumulative(params: dict, s: np.ndarray) -> np.ndarray:
    """x with M(x) = s for s in [0, 1) (M is monotonic for |A| < 1)."""
    out = np.empty_like(s)
    for i, target in enumerate(s):
        out[i] = optimize.brentq(lambda x: _cumulative(params, x) - target, -1e-12, 1.0 + 1e-12,
                                 xtol=1e-15, rtol=1e-15)
    return out


def setup(params: dict, options: Options, resolution: int):
    """``resolution`` = particles per unit length along x (mean spacing 1/resolution)."""
    ndim = options.ndim
    if ndim not in (1, 2):
        raise ValueError("the sine advection case exists in 1D and 2D")
    if not abs(params["amplitude"]) < 1:
        raise ValueError("amplitude must satisfy |A| < 1")
    kind = params.get("lattice") or DEFAULT_LATTICE[ndim]
    sides = cell_sides(kind, ndim, resolution ** (-float(ndim)))
    # Whole cells in the unit box: round the counts, then fit the sides.
    counts = np.maximum(np.rint(1.0 / sides), 1)
    sides = 1.0 / counts
    x = fill_box(kind, np.zeros(ndim), np.ones(ndim), sides)
    unique_x, inverse = np.unique(x[:, 0], return_inverse=True)
    x[:, 0] = _invert_cumulative(params, unique_x)[inverse]
    n = len(x)
    mass = params["rho0"] / n
    rho = density(params, x[:, 0])
    u = params["pressure"] / ((options.gamma - 1.0) * rho)
    v = np.zeros_like(x)
    v[:, 0] = params["velocity"]
    boundary = ("periodic",) * ndim + ("open",) * (3 - ndim)
    options = options.with_(boundary=boundary, lower=(0.0, 0.0, 0.0), upper=(1.0, 1.0, 1.0))
    return Particles.create(x, v, mass, u, rho, eta=options.eta), options


def analyze(sim: Simulation, params: dict) -> dict:
    p = sim.particles
    shifted = (p.x[:, 0] - params["velocity"] * sim.time) % 1.0
    exact = density(params, shifted)
    volumes = p.mass / p.rho
    pressure_scale = params["pressure"]
    return {**error_norms("rho", p.rho, exact, volumes),
            **error_norms("P", p.pressure, np.full(p.n, params["pressure"]), volumes,
                          scale=pressure_scale)}


def profiles(sim: Simulation, params: dict) -> dict:
    p = sim.particles
    order = np.argsort(p.x[:, 0], kind="stable")
    x = p.x[order, 0]
    exact = density(params, (x - params["velocity"] * sim.time) % 1.0)
    return {"x": x, "rho": p.rho[order], "rho_exact": exact}
