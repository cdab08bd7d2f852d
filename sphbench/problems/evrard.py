"""The Evrard (1988) collapse of a cold gas sphere.

Setup.  M = R = G = 1, rho = M / (2 pi R^2 r) for r < R, at rest, u = 0.05 G M / R,
gamma = 5/3: equal-mass particles on an fcc lattice of spacing 1 / resolution
cut to the unit sphere and stretched radially to m(r) = M (r / R)^2
(4.19 resolution^3 particles).  The sphere falls in, bounces at t ~ 0.8 and
drives a shock outwards.

Reference.  No exact solution: the same problem in spherical symmetry solved
by sphbench.exact.lagrangian_sphere with ``reference_shells`` shells (tested
there against free fall, Noh and a static polytrope, and for convergence).

Analysis (at t_end, 0.8 by default).  The kinetic, thermal and potential
energies against the reference's (differences over |W_ref|); the radial
profiles of density, radial velocity and entropic function A = P / rho^gamma
binned in log r (20 bins per decade between 0.01 and 1), against the
reference at the bins' centres: L1 of log10 rho, of v_r and of log10 A;
the monitor keeps the energies against time.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from sphbench.core import Options, Particles, Simulation
from sphbench.exact.lagrangian_sphere import evrard_sphere, evolve
from sphbench.ics.stars import evrard_positions
from sphbench.problems.radial import radius_and_radial_velocity

DEFAULTS = {"t_end": 0.8, "thermal_energy": 0.05, "reference_shells": 2000}
#: Parameters that must be > 0 (checked when a case is read).
POSITIVE = ("thermal_energy", "reference_shells")

#: Bins of the profiles: log10 r from -2 to 0, 20 per decade.
BIN_EDGES = np.logspace(-2.0, 0.0, 41)


def setup(params: dict, options: Options, resolution: int):
    if options.ndim != 3 or options.self_gravity == "none":
        raise ValueError("the Evrard collapse is a 3D self-gravitating problem "
                         "(ndim = 3, self_gravity = 'tree')")
    x = evrard_positions(resolution)
    n = len(x)
    r = np.linalg.norm(x, axis=1)
    rho = 1.0 / (2.0 * math.pi * np.maximum(r, 1e-3))
    u = params["thermal_energy"] * options.gravitational_constant
    return Particles.create(x, np.zeros_like(x), 1.0 / n, u, rho, eta=options.eta), options


@functools.lru_cache(maxsize=8)
def reference(t_end: float, shells: int, thermal_energy: float, gamma: float):
    """The spherically symmetric solution at t_end and its energies against
    time (a sample every few steps)."""
    state = evrard_sphere(shells, thermal_energy=thermal_energy, gamma=gamma)
    samples = [dict(time=0.0, **state.energies())]

    def record(s):
        if s.time >= samples[-1]["time"] + 2e-3 or s.time >= t_end:
            samples.append(dict(time=s.time, **s.energies()))
    evolve(state, t_end, record=record)
    return state, samples


def _reference(sim: Simulation, params: dict):
    return reference(float(params["t_end"]), int(params["reference_shells"]),
                     float(params["thermal_energy"]), float(sim.options.gamma))


def monitor(sim: Simulation, params: dict) -> dict:
    totals = sim.conserved()
    return {"kinetic": totals["kinetic_energy"], "thermal": totals["thermal_energy"],
            "potential": totals["potential_energy"], "total": totals["energy"]}


def _binned(r, values, weights):
    index = np.digitize(r, BIN_EDGES) - 1
    inside = (index >= 0) & (index < len(BIN_EDGES) - 1)
    total = np.bincount(index[inside], weights=weights[inside] * values[inside],
                        minlength=len(BIN_EDGES) - 1)
    mass = np.bincount(index[inside], weights=weights[inside], minlength=len(BIN_EDGES) - 1)
    centres = np.sqrt(BIN_EDGES[1:] * BIN_EDGES[:-1])
    filled = mass > 0
    return centres[filled], total[filled] / mass[filled]


def analyze(sim: Simulation, params: dict, history: list[dict] | None = None) -> dict:
    p = sim.particles
    state, samples = _reference(sim, params)
    gamma = sim.options.gamma
    r, vr = radius_and_radial_velocity(p)
    entropy = (gamma - 1.0) * p.u * p.rho ** (1.0 - gamma)
    ref_r = state.shell_radius
    ref_log_rho = np.log10(state.rho)
    ref_v = state.shell_velocity
    ref_log_a = np.log10(state.pressure / state.rho**gamma)
    metrics = {}
    for name, values, ref in (("log_rho", np.log10(p.rho), ref_log_rho), ("v", vr, ref_v),
                              ("log_entropy", np.log10(entropy), ref_log_a)):
        centres, binned = _binned(r, values, p.mass)
        metrics[f"l1binned_{name}"] = float(np.mean(np.abs(binned - np.interp(centres, ref_r,
                                                                              ref)))) 
    totals = sim.conserved()
    final = samples[-1]
    scale = abs(final["potential"])
    metrics["energy_kinetic_error"] = abs(totals["kinetic_energy"] - final["kinetic"]) / scale
    metrics["energy_thermal_error"] = abs(totals["thermal_energy"] - final["thermal"]) / scale
    metrics["energy_potential_error"] = abs(totals["potential_energy"] - final["potential"]) / scale
    if history:
        times = np.array([s["time"] for s in samples])
        worst = 0.0
        for entry in history:
            for key in ("kinetic", "thermal", "potential"):
                expected = np.interp(entry["t"], times, [s[key] for s in samples])
                worst = max(worst, abs(entry[key] - expected) / scale)
        metrics["energy_history_error"] = worst
    return metrics


def profiles(sim: Simulation, params: dict) -> dict:
    """log10 rho and v_r against r, with the spherically symmetric reference."""
    state, _ = _reference(sim, params)
    r, vr = radius_and_radial_velocity(sim.particles)
    order = np.argsort(r, kind="stable")
    radius = state.shell_radius
    return {"r": r[order], "log_rho": np.log10(sim.particles.rho[order]),
            "log_rho_exact": np.interp(r[order], radius, np.log10(state.rho)),
            "v": vr[order], "v_exact": np.interp(r[order], radius, state.shell_velocity)}
