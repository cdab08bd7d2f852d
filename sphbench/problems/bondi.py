"""Spherical accretion onto a Schwarzschild black hole (Michel 1972, the
relativistic Bondi flow), 3D, general-relativistic core in Kerr-Schild
coordinates; G = c = M = 1.

Setup: the transonic flow of sphbench.exact.michel through the sonic radius
``sonic_radius`` (density ``sonic_density`` there, adiabatic index from the
options) in a shell from ``inner_radius`` (inside the horizon, where the
Kerr-Schild coordinates are regular) to ``outer_radius``: an fcc lattice of
spacing 1 / ``resolution`` cut to the unit sphere and stretched radially (as
sphbench.ics.stars does for stars) so that the baryon number inside each
radius is the flow's, integral 4 pi r^2 N*(r) dr; equal baryon numbers, each
the shell's over (4 pi / 3) resolution^3 (the lattice's volume per particle); the
exact coordinate velocity, N* and u = K n^(Gamma-1) / (Gamma - 1) at each
particle.  The flow is smooth, so no dissipation (alpha = alpha_u = beta = 0 in
the case: the core's beta term acts without alpha).  Particles inside the
``accretion_radius`` leave the run, and the gas left keeps its entropy
(``fortran/sr_step.f90``, sr_rates).

The flow inside the sonic radius is supersonic, so neither the inner edge
nor the outer one (a free surface whose rarefaction moves in at about the
sound speed) reaches the measured region [``r_low``, ``r_high``] by t_end:
there the run should hold the steady solution.

Analysis: L1 of the rest-frame density n = N* / Theta relative to the exact
one, mean over the particles in [r_low, r_high], of the radial coordinate
velocity and of the entropy K = P / n^Gamma relative to the exact; the
accretion rate, the slope of the absorbed baryon number against time over the
second half of the run, and the baryon flux through the measured region at the
end (sum nu |dr/dt| / (r_high - r_low)), both against 4 pi n U r^2.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import cumulative_trapezoid

from sphbench.core import Options, Particles, Simulation, metric_values
from sphbench.exact.michel import MichelFlow
from sphbench.ics.stars import lattice_sphere

DEFAULTS = {"t_end": 4.0, "sonic_radius": 8.0, "sonic_density": 1.0, "inner_radius": 1.6,
            "outer_radius": 12.0, "r_low": 2.5, "r_high": 6.0}
POSITIVE = ("sonic_radius", "sonic_density", "inner_radius", "outer_radius", "r_low",
            "r_high")


def flow_of(params: dict, options: Options) -> MichelFlow:
    return MichelFlow(float(params["sonic_radius"]), float(params["sonic_density"]),
                      options.gamma)


def setup(params: dict, options: Options, resolution: int):
    if options.ndim != 3 or not options.general_relativistic or options.metric != "schwarzschild":
        raise ValueError("the Bondi flow is 3D, physics = general-relativistic, metric = "
                         "schwarzschild")
    if options.black_hole_mass != 1.0 or options.test_particles:
        raise ValueError("the Bondi flow needs a hole of mass 1 and gas, not test particles")
    r_in, r_out = float(params["inner_radius"]), float(params["outer_radius"])
    if not (options.accretion_radius < r_in < params["r_low"] < params["r_high"] < r_out):
        raise ValueError("need accretion_radius < inner_radius < r_low < r_high < outer_radius")
    flow = flow_of(params, options)
    x, baryons_per_particle = stretched_shell(resolution, r_in, r_out,
                                              lambda radius: flow.kerr_schild(radius)["N"])
    r = np.linalg.norm(x, axis=1)
    exact = flow.kerr_schild(r)
    v = exact["v_r"][:, None] * x / r[:, None]
    particles = Particles.create(x, v, mass=baryons_per_particle, u=exact["u"],
                                 rho=exact["N"], eta=options.eta)
    return particles, options


def stretched_shell(resolution: int, r_in: float, r_out: float, computing_density):
    """Positions and baryon number per particle of the shell [r_in, r_out] whose
    coordinate baryon density is ``computing_density(r)`` (N*): the fcc unit sphere
    of spacing 1 / resolution stretched radially so that the fraction of the unit
    sphere's volume inside r_u is that of the baryons inside r.

    Each lattice particle stands for the volume resolution^-3, so it carries the
    shell's baryons times resolution^-3 / (4 pi / 3); dividing by the particle
    count instead would put the cut lattice's surface excess or deficit (a few
    tenths of a per cent, of either sign and not monotone in the resolution) into
    every density."""
    grid = np.geomspace(r_in, r_out, 4001)
    enclosed = cumulative_trapezoid(4.0 * np.pi * grid**2 * computing_density(grid), grid,
                                    initial=0.0)
    x = lattice_sphere(resolution)
    uniform = np.linalg.norm(x, axis=1)
    r = np.interp(uniform**3 * enclosed[-1], enclosed, grid)
    return x * (r / uniform)[:, None], enclosed[-1] / (4.0 / 3.0 * np.pi * resolution**3)


def monitor(sim: Simulation, params: dict) -> dict:
    return {"absorbed": sim.absorbed.get("mass", 0.0)}


def lorentz_factor(x, v) -> np.ndarray:
    """Theta = U^t of coordinate velocities v at x (Kerr-Schild Schwarzschild metric)."""
    g = metric_values(x, "schwarzschild")["g"]
    four = np.concatenate([np.ones((len(x), 1)), v], axis=1)
    return 1.0 / np.sqrt(-np.einsum("ni,nij,nj->n", four, g, four))


def profiles(sim: Simulation, params: dict) -> dict[str, np.ndarray]:
    p = sim.particles
    r = np.linalg.norm(p.x, axis=1)
    order = np.argsort(r, kind="stable")
    r = r[order]
    theta = lorentz_factor(p.x, p.v)[order]
    n = p.rho[order] / theta
    v_r = np.einsum("ni,ni->n", p.v, p.x)[order] / r
    gamma = sim.options.gamma
    exact = flow_of(params, sim.options).kerr_schild(r)
    return {"r": r, "n": n, "v_r": v_r, "U": -theta * v_r, "mass": p.mass[order],
            "entropy": (gamma - 1.0) * p.u[order] / n ** (gamma - 1.0),
            "n_exact": exact["n"], "v_r_exact": exact["v_r"], "U_exact": exact["U"]}


def entropy_error(out: dict, params: dict, flow: MichelFlow) -> float:
    """Mean |K / K_exact - 1| over the measured region of ``profiles``, K = P /
    n^Gamma = (Gamma - 1) u / n^(Gamma - 1): the flow is isentropic, so any change
    is the scheme's (with no dissipation, the energy equation's discretisation error)."""
    inside = (out["r"] > params["r_low"]) & (out["r"] < params["r_high"])
    return float(np.mean(np.abs(out["entropy"][inside] / flow.polytropic_constant - 1.0)))


def _baryon_flux(out: dict, params: dict) -> float:
    """The inward baryon flux through the measured region at the end: with
    integral 4 pi r^2 N* dr = sum nu over the particles in [r_low, r_high] and
    N* |dr/dt| = n U in Kerr-Schild coordinates, 4 pi r^2 n U (constant in a
    steady flow) is sum nu |dr/dt| / (r_high - r_low)."""
    inside = (out["r"] > params["r_low"]) & (out["r"] < params["r_high"])
    return float(-np.sum(out["mass"][inside] * out["v_r"][inside])
                 / (params["r_high"] - params["r_low"]))


def analyze(sim: Simulation, params: dict, history: list[dict] | None = None) -> dict:
    out = profiles(sim, params)
    flow = flow_of(params, sim.options)
    inside = (out["r"] > params["r_low"]) & (out["r"] < params["r_high"])
    if inside.sum() < 10:
        raise ValueError("fewer than 10 particles in the measured region")
    metrics = {
        "l1_n": float(np.mean(np.abs(out["n"][inside] / out["n_exact"][inside] - 1.0))),
        "l1_v": float(np.mean(np.abs(out["v_r"][inside] / out["v_r_exact"][inside] - 1.0))),
        "l1_entropy": entropy_error(out, params, flow),
        "flux_error": abs(_baryon_flux(out, params) / flow.accretion_rate - 1.0),
    }
    samples = [(h["t"], h["absorbed"]) for h in history or [] if h["t"] >= 0.5 * sim.time]
    if len(samples) >= 3 and samples[-1][1] > samples[0][1]:
        t, absorbed = np.array(samples).T
        rate = float(np.polyfit(t, absorbed, 1)[0])
        metrics["accretion_rate_error"] = abs(rate / flow.accretion_rate - 1.0)
    else:
        raise ValueError("no accretion recorded over the second half of the run")
    return metrics
