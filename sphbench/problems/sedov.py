"""Sedov-Taylor point blast in 2D (cylindrical) and 3D (spherical).

Setup.  Uniform gas (rho = 1, cold: P = ``pressure``) on a lattice in the
periodic box [-0.5, 0.5]^D, at rest; the blast energy E is deposited as
internal energy in the particles near the centre, weighted by the kernel
W(r, h_blast) with h_blast = ``blast_smoothing`` mean spacings, the usual
SPH practice.

Analysis.  The exact similarity solution (sphbench.exact.sedov, Kamm &
Timmes 2007); volume-weighted L1 of the density and of the radial velocity
inside ``analysis_radius``, the relative offset of the density peak from
the exact shock radius, and the shortfall of the peak density from the
exact one.
"""

from __future__ import annotations

import numpy as np

from sphbench.core import Options, Particles, Simulation, kernel_values
from sphbench.exact import sedov
from sphbench.ics.lattice import DEFAULT_LATTICE, cell_sides, fill_box
from sphbench.metrics import binned_l1, error_norms, particle_spacing
from sphbench.problems.radial import radius_and_radial_velocity

DEFAULTS = {"energy": 1.0, "pressure": 1e-5, "t_end": 0.1, "blast_smoothing": 2.0,
            "analysis_radius": 0.45, "lattice": ""}
#: Parameters that must be > 0 (checked when a case is read).
POSITIVE = ("energy", "pressure", "blast_smoothing", "analysis_radius")


def setup(params: dict, options: Options, resolution: int):
    ndim = options.ndim
    if ndim not in (2, 3):
        raise ValueError("the Sedov case exists in 2D and 3D")
    kind = params.get("lattice") or DEFAULT_LATTICE[ndim]
    sides = cell_sides(kind, ndim, resolution ** (-float(ndim)))
    counts = np.maximum(np.rint(1.0 / sides), 1)
    upper = 0.5 * counts * sides
    x = fill_box(kind, -upper, upper, sides)
    n = len(x)
    volume = np.prod(2 * upper) / n
    mass = volume
    r = np.linalg.norm(x, axis=1)
    h_blast = params["blast_smoothing"] * volume ** (1.0 / ndim)
    weight, _, _ = kernel_values("M4", ndim, r, h_blast)
    if not np.any(weight > 0):
        raise ValueError("blast_smoothing too small: no particle gets the blast energy")
    u_ambient = params["pressure"] / ((options.gamma - 1.0) * 1.0)
    u = u_ambient + params["energy"] * weight / np.sum(mass * weight)
    bounds = tuple(-upper) + (0.0,) * (3 - ndim), tuple(upper) + (1.0,) * (3 - ndim)
    options = options.with_(boundary=("periodic",) * ndim + ("open",) * (3 - ndim),
                            lower=bounds[0], upper=bounds[1])
    return Particles.create(x, np.zeros_like(x), mass, u, 1.0, eta=options.eta), options



def analyze(sim: Simulation, params: dict) -> dict:
    p = sim.particles
    solution = sedov.solve(params["energy"], 1.0, sim.options.gamma, p.ndim)
    r, vr = radius_and_radial_velocity(p)
    inside = r < params["analysis_radius"]
    rho, v, _ = solution.sample(r[inside], sim.time)
    volumes = p.mass[inside] / p.rho[inside]
    radius = solution.shock_radius(sim.time)
    width = 2.0 * particle_spacing(volumes, p.ndim)
    binned = {f"l1binned_{name}": binned_l1(
        r[inside], values, lambda c, k=k: solution.sample(c, sim.time)[k],
        0.0, params["analysis_radius"], width)
        for name, values, k in (("rho", p.rho[inside], 0), ("v", vr[inside], 1))}
    return {**error_norms("rho", p.rho[inside], rho, volumes),
            **error_norms("v", vr[inside], v, volumes), **binned,
            # where the SPH density peaks, against the exact shock radius
            "shock_position_error": float(abs(r[np.argmax(p.rho)] - radius) / radius),
            # how far the largest SPH density falls short of the exact peak,
            # the strong-shock compression (gamma + 1) / (gamma - 1) of the
            # ambient rho = 1: 1 - max(rho) / rho_peak (lower is better)
            "peak_rho_deficit": float(1.0 - np.max(p.rho) * (sim.options.gamma - 1.0)
                                      / (sim.options.gamma + 1.0))}
