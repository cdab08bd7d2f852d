"""Noh (1987) implosion in 2D (cylindrical) and 3D (spherical).

Setup.  A disc (sphere) of radius ``radius`` cut from a lattice, rho = 1,
cold (P = ``pressure``), every particle moving at v0 towards the centre;
open boundaries: the free outer edge moves in ballistically, and the
analysis stays inside ``analysis_radius`` < radius - v0 t_end, clear of it.

Analysis.  The exact solution (sphbench.exact.noh); volume-weighted L1 of
the density, and of the radial velocity.
"""

from __future__ import annotations

import numpy as np

from sphbench.core import Options, Particles, Simulation
from sphbench.exact import noh
from sphbench.ics.lattice import DEFAULT_LATTICE, cell_sides, fill_box
from sphbench.metrics import binned_l1, error_norms, particle_spacing
from sphbench.problems.radial import radius_and_radial_velocity

DEFAULTS = {"radius": 1.0, "v0": 1.0, "pressure": 1e-6, "t_end": 0.6,
            "analysis_radius": 0.3, "lattice": ""}
#: Parameters that must be > 0, and >= 0 (checked when a case is read).
POSITIVE = ("radius", "pressure", "analysis_radius")
NON_NEGATIVE = ("v0",)


def setup(params: dict, options: Options, resolution: int):
    ndim = options.ndim
    if ndim not in (2, 3):
        raise ValueError("the Noh case exists in 2D and 3D")
    radius = float(params["radius"])
    if not params["analysis_radius"] < radius - params["v0"] * params["t_end"]:
        raise ValueError("analysis_radius must lie inside radius - v0 t_end")
    kind = params.get("lattice") or DEFAULT_LATTICE[ndim]
    sides = cell_sides(kind, ndim, resolution ** (-float(ndim)))
    counts = np.ceil(2.0 * radius / sides)
    x = fill_box(kind, -0.5 * counts * sides, 0.5 * counts * sides, sides)
    r = np.linalg.norm(x, axis=1)
    x, r = x[r < radius], r[r < radius]
    with np.errstate(invalid="ignore", divide="ignore"):
        direction = np.where(r[:, None] > 0, -x / r[:, None], 0.0)
    v = params["v0"] * direction
    rho = np.ones(len(x))
    u = params["pressure"] / ((options.gamma - 1.0) * rho)
    mass = 1.0 / resolution**ndim
    options = options.with_(boundary=("open", "open", "open"))
    return Particles.create(x, v, mass, u, rho, eta=options.eta), options



def analyze(sim: Simulation, params: dict) -> dict:
    p = sim.particles
    r, vr = radius_and_radial_velocity(p)
    inside = r < params["analysis_radius"]
    rho, v, _ = noh.sample(r[inside], sim.time, sim.options.gamma, p.ndim, 1.0, params["v0"])
    volumes = p.mass[inside] / p.rho[inside]
    width = 2.0 * particle_spacing(volumes, p.ndim)
    binned = {f"l1binned_{name}": binned_l1(
        r[inside], values, lambda c, k=k: noh.sample(c, sim.time, sim.options.gamma, p.ndim,
                                                     1.0, params["v0"])[k],
        0.0, params["analysis_radius"], width)
        for name, values, k in (("rho", p.rho[inside], 0), ("v", vr[inside], 1))}
    return {**error_norms("rho", p.rho[inside], rho, volumes),
            **error_norms("v", vr[inside], v, volumes), **binned}


def profiles(sim: Simulation, params: dict) -> dict:
    p = sim.particles
    r, vr = radius_and_radial_velocity(p)
    order = np.argsort(r, kind="stable")
    rho, v, _ = noh.sample(r[order], sim.time, sim.options.gamma, p.ndim, 1.0, params["v0"])
    return {"r": r[order], "rho": p.rho[order], "v": vr[order], "rho_exact": rho, "v_exact": v}
