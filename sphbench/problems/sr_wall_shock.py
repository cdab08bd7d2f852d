"""Ultra-relativistic wall shock (Rosswog 2010, test 6; seed lecture "Test 6"),
1D, with the special-relativistic core; units c = 1.

Setup: cold gas of computing-frame density N1 and rest-frame internal energy
u1 moving in +x with Lorentz factor W (``lorentz_factor``; v = sqrt(1 - 1/W^2)
is formed without cancellation) fills -1 < x < 1 with equal baryon numbers
on a uniform lattice; mirror walls at x = -1 and x = +1.  The shock starts
at the wall x = +1 and runs back at V (about 1/3 for gamma = 4/3); the gas
leaves the wall at x = -1 behind it, so the analysis keeps to
x > ``analysis_from``.

Analysis: the exact solution (sphbench.exact.sr_wall_shock, Blandford &
McKee 1976 jump conditions) with rest-frame n1 = N1 / W; L1 errors of the
rest-frame density n, of v_x and of P, each relative to its post-shock (for
v: upstream) value, so that they compare across Lorentz factors
(P2 grows as W).
"""

from __future__ import annotations

import math

import numpy as np

from sphbench.core import Options, Particles, Simulation, relativistic
from sphbench.exact.sr_wall_shock import solve
from sphbench.ics.budget import check_particle_count
from sphbench.metrics import l1_error

DEFAULTS = {
    "density": 1.0,
    "u1": 1e-5,
    "lorentz_factor": 10.0,
    "t_end": 1.0,
    "analysis_from": 0.2,
}
#: Parameters that must be > 0, and >= 0 (checked when a case is read).
POSITIVE = ("density",)
NON_NEGATIVE = ("u1", "analysis_from")

WALL = 1.0
LOWER = -1.0


def _speed(lorentz: float) -> float:
    inverse = 1.0 / lorentz
    return math.sqrt((1.0 - inverse) * (1.0 + inverse))


def setup(params: dict, options: Options, resolution: int):
    if options.ndim != 1:
        raise ValueError("the relativistic wall shock exists in 1D")
    lorentz = float(params["lorentz_factor"])
    if not lorentz > 1.0:
        raise ValueError(f"lorentz_factor must be > 1, got {lorentz!r}")
    if not (params["density"] > 0 and params["u1"] >= 0):
        raise ValueError("the wall shock needs density > 0 and u1 >= 0")
    if not (isinstance(resolution, int) and resolution >= 2):
        raise ValueError(f"resolution must be an integer >= 2, got {resolution!r}")
    check_particle_count((WALL - LOWER) * resolution)
    count = int(round((WALL - LOWER) * resolution))
    x = LOWER + (np.arange(count) + 0.5) * (WALL - LOWER) / count
    density = float(params["density"])
    mass = density * (WALL - LOWER) / count
    options = options.with_(physics=relativistic(options), boundary=("mirror", "open", "open"),
                            lower=(LOWER, 0.0, 0.0), upper=(WALL, 1.0, 1.0))
    particles = Particles.create(x, np.full(count, _speed(lorentz)), mass, float(params["u1"]),
                                 density, eta=options.eta)
    return particles, options


def _shock(params: dict, gamma: float):
    lorentz = float(params["lorentz_factor"])
    return solve(float(params["density"]) / lorentz, None, float(params["u1"]), gamma,
                 lorentz_factor=lorentz)


def exact_profiles(params: dict, gamma: float, x, t: float) -> dict:
    n, v, p = _shock(params, gamma).sample(WALL - np.asarray(x), t)
    return {"n": n, "v": v, "P": p}


def _measured(sim: Simulation, keep) -> dict:
    p = sim.particles
    return {"n": p.rho[keep] / p.lorentz_factor()[keep], "v": p.v[keep, 0],
            "P": p.pressure[keep]}


def analyze(sim: Simulation, params: dict) -> dict:
    p = sim.particles
    keep = p.gas & (p.x[:, 0] > params["analysis_from"])
    x = p.x[keep, 0]
    exact = exact_profiles(params, sim.options.gamma, x, sim.time)
    shock = _shock(params, sim.options.gamma)
    scales = {"n": shock.rho2, "v": shock.v1, "P": shock.p2}
    volumes = p.mass[keep] / p.rho[keep]
    measured = _measured(sim, keep)
    return {f"l1_{name}": l1_error(measured[name], exact[name], volumes) / scales[name]
            for name in ("n", "v", "P")}


def profiles(sim: Simulation, params: dict) -> dict:
    p = sim.particles
    order = np.argsort(p.x[:, 0], kind="stable")
    x = p.x[order, 0]
    exact = exact_profiles(params, sim.options.gamma, x, sim.time)
    out = {"x": x, **{k: v[order] for k, v in _measured(sim, np.ones(p.n, bool)).items()}}
    out.update({f"{k}_exact": val for k, val in exact.items()})
    return out
