"""Planar wall shock (1, 2, 3 D): gas streaming into a reflecting wall.

Setup.  A uniform state (rho1, v1, P1) moving towards +x fills the tube
-0.5 < x < 0.5 (the shock-tube lattices and walls, with both states
equal); the wall at x = +0.5 is either frozen boundary particles at rest
or a mirror wall.  The gas leaves the wall at x = -0.5 behind it, so the
analysis keeps to x > ``analysis_from``; where it leaves a mirror wall the
trailing particles thin out and their h grows (in 1D to 2.7 times the
spacing by t = 0.5): in 2D and 3D ``h_growth`` widens the periodic tube
(a factor on its width) so that it holds that h.

Analysis.  The exact post-shock state and shock speed
(sphbench.exact.wall_shock); volume-weighted L1 errors of rho, v_x and P.
"""

from __future__ import annotations

import numpy as np

from sphbench.core import Options, Simulation
from sphbench.exact.wall_shock import solve
from sphbench.metrics import binned_l1, error_norms, particle_spacing
from sphbench.problems import shock_tube

DEFAULTS = {
    "rho1": 1.0,
    "v1": 1.0,
    "p1": 1e-4,
    "t_end": 0.5,
    "wall": "frozen",
    "lattice": "",
    "analysis_from": 0.1,
    "h_growth": 1.0,
}
#: Parameters that must be > 0, and >= 0 (checked when a case is read).
POSITIVE = ("rho1", "p1", "h_growth")
NON_NEGATIVE = ("analysis_from",)

WALL = shock_tube.HALF_LENGTH


def setup(params: dict, options: Options, resolution: int):
    state = [params["rho1"], params["v1"], params["p1"]]
    tube = {"left": state, "right": state, "x0": 0.0, "wall": params["wall"], "t_end": params["t_end"],
            "lattice": params["lattice"], "h_growth": params["h_growth"]}
    particles, options = shock_tube.setup(tube, options, resolution)
    if params["wall"] == "frozen":
        # The shock tube moves its boundary particles with the end state (in-
        # or outflow); beyond x = +0.5 they are the wall, at rest.
        particles.v[(particles.frozen != 0) & (particles.x[:, 0] >= WALL)] = 0.0
    return particles, options


def exact_profiles(params: dict, gamma: float, x, t: float) -> dict:
    shock = solve(params["rho1"], params["v1"], params["p1"], gamma)
    rho, v, p = shock.sample(WALL - np.asarray(x), t)
    return {"rho": rho, "v": v, "P": p}


def analyze(sim: Simulation, params: dict) -> dict:
    p = sim.particles
    keep = p.gas & (p.x[:, 0] > params["analysis_from"])
    x = p.x[keep, 0]
    exact = exact_profiles(params, sim.options.gamma, x, sim.time)
    volumes = p.mass[keep] / p.rho[keep]
    measured = {"rho": p.rho[keep], "v": p.v[keep, 0], "P": p.pressure[keep]}
    metrics = {}
    for name in ("rho", "v", "P"):
        metrics.update(error_norms(name, measured[name], exact[name], volumes))
    if p.ndim > 1:
        # Profiles along x in bins two spacings of the inflowing gas wide.
        width = 2.0 * particle_spacing(volumes, p.ndim, quantile=0.1)
        for name in ("rho", "v", "P"):
            metrics[f"l1binned_{name}"] = binned_l1(
                x, measured[name], lambda c, name=name: exact_profiles(
                    params, sim.options.gamma, c, sim.time)[name],
                float(params["analysis_from"]), float(np.max(x)), width)
    return metrics


def profiles(sim: Simulation, params: dict) -> dict:
    p = sim.particles
    order = np.argsort(p.x[p.gas, 0], kind="stable")
    x = p.x[p.gas, 0][order]
    exact = exact_profiles(params, sim.options.gamma, x, sim.time)
    out = {"x": x, "rho": p.rho[p.gas][order], "v": p.v[p.gas, 0][order],
           "P": p.pressure[p.gas][order]}
    out.update({f"{k}_exact": val for k, val in exact.items()})
    return out
