"""Unequal-mass contact: a dense square of heavy particles on one uniform lattice.

What it shows.  The square test of Saitoh & Makino (2013) with the
contact made by the masses instead of the spacing: one square lattice of
spacing 1/resolution fills the periodic unit box, and the particles inside
[0.25, 0.75]^2 are ``rho_inside / rho_outside`` times heavier
(``sphbench.ics.contacts.varying_masses``).  u = P / ((gamma - 1) rho)
from the nominal density, P = P0 everywhere, v = (vx, vy) uniform (0 by
default).  The exact solution is trivial: nothing changes but the
advection by v.

With standard volumes V = m / rho the SPH density sum_b m_b W_ab is
smoothed over the contact while u is a step, so the pressure has a blip of
order the density ratio there (the seed lecture's "density is smooth,
internal energy not"), which acts as surface tension.  With the volume
element X = P^k (Saitoh & Makino 2013, Hopkins 2013; Rosswog 2015) and a
uniform pressure, V_a = X_a / sum_b X_b W_ab = 1 / sum_b W_ab is the
lattice volume on both sides, rho_a = m_a / V_a is the nominal density and
P is uniform: no blip.  The initial P0 is given to the core (``pressure``
of the particles), so the first X is P0^k.

Analysis (P relative to P0, velocities relative to the outer sound speed):

- ``pressure_blip_initial``: max |P - P0| / P0 of the initial state (t = 0,
  after the first density evaluation);
- ``l1_P``, ``l1pp_P``, ``linf_P``: the norms of (P - P0) / P0 at t_end
  (volume-weighted, per particle, largest);
- ``pressure_blip_max``: the largest max |P - P0| / P0 over the run;
- ``v_rms``: rms of |v - v0| / c_out at t_end (spurious motion);
- ``dense_outside_fraction``: the volume fraction of the inner particles
  found outside the (advected) square widened by half a spacing at t_end,
  0 for a square that stays a square: the dense phase's spread.
"""

from __future__ import annotations

import numpy as np

from sphbench.core import Options, Particles, Simulation
from sphbench.ics.contacts import varying_masses
from sphbench.ics.lattice import fill_box
from sphbench.metrics import error_norms

DEFAULTS = {"t_end": 1.0, "rho_inside": 4.0, "rho_outside": 1.0, "pressure": 2.5,
            "vx": 0.0, "vy": 0.0}
#: Parameters that must be > 0 (checked when a case is read).
POSITIVE = ("rho_inside", "rho_outside", "pressure")

LOW, HIGH = 0.25, 0.75


def _inside(x, shift=(0.0, 0.0), margin: float = 0.0) -> np.ndarray:
    """Inside the square advected by ``shift`` (periodic unit box), widened by margin."""
    y = np.mod(np.asarray(x)[:, :2] - np.asarray(shift), 1.0)
    return np.all((y > LOW - margin) & (y < HIGH + margin), axis=1)


def _density(params: dict):
    return lambda x: np.where(_inside(x), params["rho_inside"], params["rho_outside"])


def setup(params: dict, options: Options, resolution: int):
    """``resolution`` = particles per unit length (a multiple of 4, so that the
    square's edges fall half-way between lattice rows)."""
    if options.ndim != 2:
        raise ValueError("the unequal-mass contact is a 2D case")
    if resolution % 4:
        raise ValueError("the unequal-mass contact needs a resolution divisible by 4")
    if not (params["rho_inside"] > 0 and params["rho_outside"] > 0 and params["pressure"] > 0):
        raise ValueError("rho_inside, rho_outside and pressure must be positive")
    spacing = 1.0 / resolution
    x = fill_box("cubic", np.zeros(2), np.ones(2), np.full(2, spacing))
    mass = varying_masses(x, _density(params), spacing**2)
    rho = _density(params)(x)
    u = params["pressure"] / ((options.gamma - 1.0) * rho)
    v = np.tile([params["vx"], params["vy"]], (len(x), 1)).astype(np.float64)
    options = options.with_(boundary=("periodic", "periodic", "open"),
                            lower=(0.0, 0.0, 0.0), upper=(1.0, 1.0, 1.0))
    # h from the lattice spacing on both sides (eta (m/rho)^(1/D) = eta dx).
    particles = Particles.create(x, v, mass, u, rho, eta=options.eta)
    particles.pressure[:] = params["pressure"]
    return particles, options


def _deviation(sim: Simulation, params: dict) -> np.ndarray:
    return (sim.particles.pressure - params["pressure"]) / params["pressure"]


def monitor(sim: Simulation, params: dict) -> dict:
    return {"blip": float(np.max(np.abs(_deviation(sim, params))))}


def analyze(sim: Simulation, params: dict, history: list[dict]) -> dict:
    p = sim.particles
    volumes = p.mass / p.rho
    p0 = params["pressure"]
    metrics = error_norms("P", p.pressure, np.full(p.n, p0), volumes, scale=p0)
    c_out = float(np.sqrt(sim.options.gamma * p0 / params["rho_outside"]))
    v0 = np.array([params["vx"], params["vy"]])
    metrics["v_rms"] = float(np.sqrt(np.mean(np.sum((p.v - v0) ** 2, axis=1)))) / c_out
    metrics["pressure_blip_initial"] = float(history[0]["blip"])
    metrics["pressure_blip_max"] = float(max(h["blip"] for h in history))
    spacing = 1.0 / np.sqrt(p.n)
    # The inner phase by its (Lagrangian) particle mass.
    heavy = np.isclose(p.mass, params["rho_inside"] * spacing**2, rtol=1e-9, atol=0.0)
    shift = v0 * sim.time
    outside = heavy & ~_inside(p.x, shift, margin=0.5 * spacing)
    metrics["dense_outside_fraction"] = float(volumes[outside].sum() / volumes[heavy].sum())
    return metrics
