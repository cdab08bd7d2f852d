"""A star in hydrostatic equilibrium: the n = 1 polytrope (gamma = 2).

Setup.  M = R = G = 1: rho = rho_c sin(xi) / xi, xi = pi r, P = K rho^2 with
K = 2 / pi (sphbench.ics.stars), so that u = P / ((gamma - 1) rho) = K rho.
Equal-mass particles on an fcc lattice cut to the sphere and stretched to
the profile's enclosed mass; ``resolution`` is the inverse spacing of that
lattice (4.19 resolution^3 particles).  They are then relaxed in their own
gravity for ``relax_time`` dynamical times, t_dyn = sqrt(R^3 / (G M)): the
velocities damped by exp(-dt / (relax_damping t_dyn)) after every step and
u reset to K rho (the entropy of the model), so that the particles settle
into the discrete equilibrium of the scheme; then v = 0 and t = 0.

Run.  t_end dynamical times, adiabatic.

Analysis.  The analytic density profile about the centre of mass:
volume-weighted L1 of rho / rho_c (``l1_rho``), the binned profile's L1
(``l1binned_rho``), the drift of the centre of mass, and the largest speed
over the escape speed sqrt(2 G M / R).
"""

from __future__ import annotations

import math

import numpy as np

from sphbench.core import Options, Particles, Simulation
from sphbench.ics.stars import polytrope_constant, polytrope_density, polytrope_positions
from sphbench.metrics import binned_l1, error_norms, particle_spacing

DEFAULTS = {"t_end": 10.0, "relax_time": 5.0, "relax_damping": 0.1}
#: Parameters that must be > 0, and >= 0 (checked when a case is read).
POSITIVE = ("relax_damping",)
NON_NEGATIVE = ("relax_time",)

MASS = RADIUS = 1.0


def relaxed_star(resolution: int, options: Options, relax_time: float,
                 relax_damping: float) -> Particles:
    """The polytrope's particles, relaxed as described in the module."""
    if options.ndim != 3 or options.self_gravity == "none":
        raise ValueError("the polytrope is a 3D self-gravitating problem "
                         "(ndim = 3, self_gravity = 'tree')")
    if not math.isclose(options.gamma, 2.0):
        raise ValueError(f"an n = 1 polytrope needs gamma = 2, got {options.gamma}")
    constant = options.gravitational_constant
    kappa = polytrope_constant(MASS, RADIUS, constant)
    x = polytrope_positions(resolution, RADIUS)
    n = len(x)
    rho = polytrope_density(np.linalg.norm(x, axis=1), MASS, RADIUS)
    particles = Particles.create(x, np.zeros_like(x), MASS / n, kappa * rho, rho,
                                 eta=options.eta)
    if relax_time > 0:
        simulation = Simulation(particles, options)
        dynamical = math.sqrt(RADIUS**3 / (constant * MASS))
        particles.u[:] = kappa * particles.rho
        while simulation.time < relax_time * dynamical:
            dt = simulation.step()
            particles.v *= math.exp(-dt / (relax_damping * dynamical))
            particles.u[:] = kappa * particles.rho
        particles.v[:] = 0.0
    return particles


def setup(params: dict, options: Options, resolution: int):
    particles = relaxed_star(resolution, options, params["relax_time"], params["relax_damping"])
    return particles, options


def centre_of_mass(particles: Particles) -> np.ndarray:
    return np.sum(particles.mass[:, None] * particles.x, axis=0) / np.sum(particles.mass)


def analyze(sim: Simulation, params: dict) -> dict:
    p = sim.particles
    centre = centre_of_mass(p)
    r = np.linalg.norm(p.x - centre, axis=1)
    rho_c = math.pi * MASS / (4.0 * RADIUS**3)
    exact = polytrope_density(r, MASS, RADIUS)
    volumes = p.mass / p.rho
    width = 2.0 * particle_spacing(volumes, 3)
    escape = math.sqrt(2.0 * sim.options.gravitational_constant * MASS / RADIUS)
    return {
        **error_norms("rho", p.rho, exact, volumes, scale=rho_c),
        "l1binned_rho": binned_l1(r, p.rho / rho_c,
                                  lambda c: polytrope_density(c, MASS, RADIUS) / rho_c,
                                  0.0, RADIUS, width),
        "centre_drift": float(np.linalg.norm(centre)),
        "speed_max": float(np.max(np.linalg.norm(p.v, axis=1)) / escape),
    }


def profiles(sim: Simulation, params: dict) -> dict:
    """rho against r about the centre of mass, with the analytic profile."""
    p = sim.particles
    r = np.linalg.norm(p.x - centre_of_mass(p), axis=1)
    order = np.argsort(r, kind="stable")
    return {"r": r[order], "rho": p.rho[order],
            "rho_exact": polytrope_density(r[order], MASS, RADIUS)}
