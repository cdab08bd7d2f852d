"""Special-relativistic advection of a density sine wave through a periodic
box (Rosswog 2010, test 1; seed lecture "Test 1: Advection of sine"), with
the special-relativistic core; units c = 1.

Setup: computing-frame density N = N0 (1 + A sin(2 pi x)), uniform pressure
P and velocity v_x (v = 0.997: Lorentz factor 12.92); equal baryon numbers
placed as in :mod:`sphbench.problems.advection` (the particle density
follows N in the continuum); u = P / ((Gamma - 1) n), n = N / gamma.

Analysis: the exact solution is the initial profile translated by v t.
Volume-weighted L1 error of N relative to N0, and of P relative to P.
"""

from __future__ import annotations

import math

import numpy as np

from sphbench.core import Options, Simulation, relativistic
from sphbench.metrics import l1_error
from sphbench.problems import advection

DEFAULTS = {
    "rho0": 1.0,
    "amplitude": 0.5,
    "pressure": 1.0,
    "velocity": 0.997,
    "t_end": 1.0,
    "lattice": "",
}
#: Parameters that must be > 0 (checked when a case is read).
POSITIVE = ("rho0", "pressure")


def setup(params: dict, options: Options, resolution: int):
    if options.ndim != 1:
        raise ValueError("the relativistic sine advection exists in 1D")
    if not abs(params["velocity"]) < 1:
        raise ValueError("velocity must satisfy |v| < 1")
    particles, options = advection.setup(params, options.with_(physics=relativistic(options)),
                                         resolution)
    lorentz = 1.0 / math.sqrt(1.0 - params["velocity"] ** 2)
    rest = particles.rho / lorentz
    particles.u[:] = params["pressure"] / ((options.gamma - 1.0) * rest)
    return particles, options


def _exact(params: dict, x, t: float):
    return advection.density(params, (np.asarray(x) - params["velocity"] * t) % 1.0)


def analyze(sim: Simulation, params: dict) -> dict:
    p = sim.particles
    volumes = p.mass / p.rho
    exact = _exact(params, p.x[:, 0], sim.time)
    return {
        "l1_N": l1_error(p.rho, exact, volumes) / params["rho0"],
        "l1_P": l1_error(p.pressure, np.full(p.n, params["pressure"]), volumes)
        / params["pressure"],
    }


def profiles(sim: Simulation, params: dict) -> dict:
    p = sim.particles
    order = np.argsort(p.x[:, 0], kind="stable")
    x = p.x[order, 0]
    return {"x": x, "N": p.rho[order], "N_exact": _exact(params, x, sim.time),
            "P": p.pressure[order], "P_exact": np.full(p.n, params["pressure"])}
