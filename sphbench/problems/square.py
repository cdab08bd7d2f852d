"""Square test (Saitoh & Makino 2013): a dense square in pressure equilibrium.

Setup.  Periodic unit box; rho = 4 inside [0.25, 0.75]^2, 1 outside,
P = 2.5 everywhere, at rest, gamma = 5/3.  Equal masses on square lattices
whose spacing halves inside.  ``contact = "careless"`` sets
u = P / ((gamma - 1) rho) from the nominal step in density: SPH smooths the
density but not u, so the pressure has a blip at the contact that acts as
surface tension (the seed lecture's warning).  ``contact = "careful"``
sets u from the SPH density of the initial particles, so the initial
pressure is uniform.

Analysis.  Pressure noise std(P)/<P>, and the fraction of the dense phase
(rho > 2.5, by volume) found outside the original square: 0 for a square
that stays a square.
"""

from __future__ import annotations

import numpy as np

from sphbench.core import Options, Particles, Simulation
from sphbench.ics.lattice import fill_box

DEFAULTS = {"t_end": 2.0, "contact": "careless", "rho_inside": 4.0, "rho_outside": 1.0,
            "pressure": 2.5}
#: Parameters that must be > 0 (checked when a case is read).
POSITIVE = ("rho_inside", "rho_outside", "pressure")

LOW, HIGH = 0.25, 0.75


def _inside(x, margin=0.0):
    return np.all((x > LOW - margin) & (x < HIGH + margin), axis=1)


def setup(params: dict, options: Options, resolution: int):
    """``resolution`` = particles per unit length outside (must be a multiple of 4)."""
    if options.ndim != 2:
        raise ValueError("the square test is a 2D case")
    if resolution % 4:
        raise ValueError("the square test needs a resolution divisible by 4")
    if params["contact"] not in ("careless", "careful"):
        raise ValueError("contact must be 'careless' or 'careful'")
    ratio = np.sqrt(params["rho_inside"] / params["rho_outside"])
    if abs(ratio - round(ratio)) > 1e-12:
        raise ValueError("rho_inside / rho_outside must be a square number (lattices nest)")
    outer = fill_box("cubic", np.zeros(2), np.ones(2), np.full(2, 1.0 / resolution))
    outer = outer[~_inside(outer)]
    inner = fill_box("cubic", np.full(2, LOW), np.full(2, HIGH),
                     np.full(2, 1.0 / (resolution * round(ratio))))
    x = np.concatenate([outer, inner])
    rho = np.where(_inside(x), params["rho_inside"], params["rho_outside"])
    mass = params["rho_outside"] / resolution**2
    gamma = options.gamma
    options = options.with_(boundary=("periodic", "periodic", "open"),
                            lower=(0.0, 0.0, 0.0), upper=(1.0, 1.0, 1.0))
    u = params["pressure"] / ((gamma - 1.0) * rho)
    particles = Particles.create(x, np.zeros_like(x), mass, u, rho, eta=options.eta)
    if params["contact"] == "careful":
        # Uniform initial pressure: u from the SPH density these particles have.
        probe = Particles.create(x, np.zeros_like(x), mass, u, rho, eta=options.eta)
        Simulation(probe, options)
        particles = Particles.create(x, np.zeros_like(x), mass,
                                     params["pressure"] / ((gamma - 1.0) * probe.rho),
                                     probe.rho, h=probe.h)
    return particles, options


def analyze(sim: Simulation, params: dict) -> dict:
    p = sim.particles
    volumes = p.mass / p.rho
    dense = p.rho > 0.5 * (params["rho_inside"] + params["rho_outside"])
    spacing = 1.0 / np.sqrt(p.n)
    outside = dense & ~_inside(p.x, margin=0.5 * spacing)
    return {
        "pressure_noise": float(np.std(p.pressure) / np.mean(p.pressure)),
        "dense_outside_fraction": float(volumes[outside].sum() / volumes[dense].sum()),
    }
