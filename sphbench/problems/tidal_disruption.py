"""Tidal disruption of a star by a black hole (the seed lecture's example,
in the frozen-in approximation of Rees 1988; Lacy, Townes & Hollenbach 1982).

Setup.  The relaxed n = 1 polytrope of sphbench.problems.polytrope (M = R =
G = 1, ``resolution`` as there) on a parabolic orbit about a black hole of
mass ``black_hole_mass`` (the external potential: the Paczynski-Wiita
pseudo-Newtonian one of the seed's example, r_s = ``schwarzschild_fraction``
r_p, or a point mass), with pericentre r_p = r_t / beta, r_t =
R (M_bh / M)^(1/3) the tidal radius, started at ``start_distance`` r_t
before pericentre; t_end is counted from pericentre in dynamical times of
the star, so the run lasts t(start -> pericentre) + t_end.

Analysis (reference-only: no exact solution).  The specific orbital
energy about the black hole, e = v^2 / 2 + Phi_bh(r), of every particle
at the end: its spread against the frozen-in estimate
Delta e = G M_bh R / r_t^2 (``energy_spread``: the 5 %-95 % range of e over
2 Delta e; ``energy_spread_error`` its distance from 1), the bound fraction
(and its distance from 1/2), and the fallback rate that dM/de implies
when each bound element returns to pericentre after its Kepler period,
t = 2 pi G M_bh / (2 |e|)^(3/2): dM/dt = dM/de |de/dt|, fitted as a power of
t over ``fallback_window`` (from and to, in units of the return time of the
most bound debris).  For a flat dM/de near e = 0 the slope is -5/3.
"""

from __future__ import annotations

import math

import numpy as np

from sphbench.core import Options, Simulation
from sphbench.problems.polytrope import relaxed_star

DEFAULTS = {"t_end": 9.0, "black_hole_mass": 1000.0, "penetration": 1.0,
            "start_distance": 4.0, "relax_time": 5.0, "relax_damping": 0.1,
            "schwarzschild_fraction": 0.01, "fallback_window": [1.5, 10.0]}
#: Parameters that must be > 0, and >= 0 (checked when a case is read).
POSITIVE = ("black_hole_mass", "penetration", "start_distance", "relax_damping",
            "schwarzschild_fraction")
NON_NEGATIVE = ("relax_time",)


def tidal_radius(params: dict) -> float:
    return (float(params["black_hole_mass"]) / 1.0) ** (1.0 / 3.0)


def pericentre(params: dict) -> float:
    return tidal_radius(params) / float(params["penetration"])


def _orbit(params: dict, constant: float):
    """Position and velocity on the parabola (in the x-y plane, pericentre on
    +x) at distance start_distance r_t before pericentre, and the time to it
    (Barker's equation)."""
    gm = constant * float(params["black_hole_mass"])
    rp = pericentre(params)
    r0 = float(params["start_distance"]) * tidal_radius(params)
    if r0 <= rp:
        raise ValueError("start_distance must put the star beyond pericentre")
    p = 2.0 * rp                              # semi-latus rectum of the parabola
    anomaly = -math.acos(p / r0 - 1.0)        # approaching: negative true anomaly
    position = r0 * np.array([math.cos(anomaly), math.sin(anomaly), 0.0])
    speed = math.sqrt(gm / p)
    velocity = speed * np.array([-math.sin(anomaly), 1.0 + math.cos(anomaly), 0.0])
    d = math.tan(anomaly / 2.0)
    time_to_pericentre = -0.5 * math.sqrt(p**3 / gm) * (d + d**3 / 3.0)
    return position, velocity, time_to_pericentre


def setup(params: dict, options: Options, resolution: int):
    # The star relaxes alone; the black hole comes with the orbit.
    star = relaxed_star(resolution, options.with_(external_potential="none"),
                        params["relax_time"], params["relax_damping"])
    position, velocity, _ = _orbit(params, options.gravitational_constant)
    star.x += position
    star.v += velocity
    rp = pericentre(params)
    potential = options.external_potential
    if potential not in ("point-mass", "paczynski-wiita"):
        raise ValueError("the tidal disruption needs external_potential = point-mass or "
                         "paczynski-wiita")
    rs = float(params["schwarzschild_fraction"]) * rp if potential == "paczynski-wiita" else 0.0
    options = options.with_(potential_mass=float(params["black_hole_mass"]),
                            potential_centre=(0.0, 0.0, 0.0), schwarzschild_radius=rs)
    return star, options


def time_to_pericentre(params: dict, constant: float = 1.0) -> float:
    return _orbit(params, constant)[2]


def orbital_energy(sim: Simulation) -> np.ndarray:
    """e = v^2 / 2 + Phi_bh(r) of every particle."""
    p, o = sim.particles, sim.options
    r = np.linalg.norm(p.x - np.asarray(o.potential_centre), axis=1)
    phi = -o.gravitational_constant * o.potential_mass / (r - o.schwarzschild_radius)
    return 0.5 * np.sum(p.v**2, axis=1) + phi


def analyze(sim: Simulation, params: dict) -> dict:
    p, o = sim.particles, sim.options
    e = orbital_energy(sim)
    gm = o.gravitational_constant * o.potential_mass
    spread = gm * 1.0 / tidal_radius(params) ** 2      # G M_bh R / r_t^2
    low, high = np.percentile(e, [5.0, 95.0])
    bound = e < 0.0
    metrics = {"energy_spread": float((high - low) / (2.0 * spread)),
               "bound_fraction": float(np.sum(p.mass[bound]) / np.sum(p.mass))}
    # Against the frozen-in picture: a spread of 2 Delta e, half the mass bound.
    metrics["energy_spread_error"] = abs(metrics["energy_spread"] - 1.0)
    metrics["bound_fraction_error"] = abs(metrics["bound_fraction"] - 0.5)
    # Fallback: each bound element returns after t(e) = 2 pi G M / (2 |e|)^(3/2).
    returns = 2.0 * math.pi * gm / (2.0 * np.abs(e[bound])) ** 1.5
    first = np.min(returns)
    start, stop = (float(v) for v in params["fallback_window"])
    edges = first * np.logspace(math.log10(start), math.log10(stop), 13)
    counts, _ = np.histogram(returns, bins=edges, weights=p.mass[bound])
    rate = counts / np.diff(edges)
    centres = np.sqrt(edges[1:] * edges[:-1])
    filled = rate > 0
    if filled.sum() < 4:
        raise ValueError("too few bound particles in the fallback window")
    slope = np.polyfit(np.log(centres[filled]), np.log(rate[filled]), 1)[0]
    metrics["fallback_slope"] = float(slope)
    metrics["fallback_slope_error"] = float(abs(slope + 5.0 / 3.0))
    metrics["first_return_time"] = float(first)
    return metrics
