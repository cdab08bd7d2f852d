"""Gresho-Chan vortex: a stationary, pressure-supported vortex (2D, or 3D
as a thin periodic slab of the 2D problem).

Setup.  rho = 1; v_phi = 5r (r < 0.2), 2 - 5r (0.2 <= r < 0.4), 0 beyond;
P = 5 + 12.5 r^2, 9 + 12.5 r^2 - 20 r + 4 ln(r/0.2), 3 + 4 ln 2 in the same
ranges (Gresho & Chan 1990; Liska & Wendroff 2003); periodic box
[-0.5, 0.5]^2 on a hexagonal (or cubic) lattice.  In 3D the box is
[-0.5, 0.5]^2 x [0, Lz], periodic in z too, on an FCC lattice, Lz whole
cells at least ``slab`` spacings thick (codes whose kernel or cell
structure need a thicker slab, e.g. SWIFT's three cells of its kernel
support across, can set it; 3D-only codes such as PHANTOM run the problem
this way).

Analysis.  The exact solution is the initial one.  L1(v_phi) per particle
(volume-weighted) and binned: the mean v_phi in radial bins against the
exact profile at the bin centre.
"""

from __future__ import annotations

import math

import numpy as np

from sphbench.core import Options, Particles, Simulation
from sphbench.ics.lattice import DEFAULT_LATTICE, cell_sides, fill_box
from sphbench.metrics import error_norms

DEFAULTS = {"t_end": 1.0, "lattice": "", "bins": 20, "slab": 8.0}
#: Parameters that must be > 0 (checked when a case is read).
POSITIVE = ("bins", "slab")


def azimuthal_velocity(r):
    r = np.asarray(r, dtype=np.float64)
    return np.where(r < 0.2, 5.0 * r, np.where(r < 0.4, 2.0 - 5.0 * r, 0.0))


def pressure(r):
    r = np.asarray(r, dtype=np.float64)
    safe = np.maximum(r, 1e-300)
    inner = 5.0 + 12.5 * r**2
    ring = 9.0 + 12.5 * r**2 - 20.0 * r + 4.0 * np.log(safe / 0.2)
    outer = 3.0 + 4.0 * math.log(2.0)
    return np.where(r < 0.2, inner, np.where(r < 0.4, ring, outer))


def setup(params: dict, options: Options, resolution: int):
    ndim = options.ndim
    if ndim not in (2, 3):
        raise ValueError("the Gresho-Chan vortex is a 2D case (or a 3D slab of it)")
    kind = params.get("lattice") or DEFAULT_LATTICE[ndim]
    sides = cell_sides(kind, ndim, resolution ** -float(ndim))
    counts = np.maximum(np.rint(1.0 / sides[:2]), 1)
    lower, upper = np.full(ndim, -0.5), np.full(ndim, 0.5)
    if ndim == 3:
        # Whole cells across the slab; the volume per particle stays 1/res^3.
        layers = max(math.ceil(float(params["slab"]) / resolution / sides[2]), 1)
        lower[2], upper[2] = 0.0, layers * sides[2]
        counts = np.append(counts, layers)
    sides = (upper - lower) / counts
    x = fill_box(kind, lower, upper, sides)
    r = np.hypot(x[:, 0], x[:, 1])
    vphi = azimuthal_velocity(r)
    with np.errstate(invalid="ignore", divide="ignore"):
        ex = np.where(r > 0, -x[:, 1] / r, 0.0)
        ey = np.where(r > 0, x[:, 0] / r, 0.0)
    v = np.zeros_like(x)
    v[:, 0], v[:, 1] = vphi * ex, vphi * ey
    rho = np.ones(len(x))
    u = pressure(r) / ((options.gamma - 1.0) * rho)
    volume = float(np.prod(upper - lower))
    if ndim == 2:
        options = options.with_(boundary=("periodic", "periodic", "open"),
                                lower=(-0.5, -0.5, 0.0), upper=(0.5, 0.5, 1.0))
    else:
        options = options.with_(boundary=("periodic",) * 3, lower=tuple(lower),
                                upper=tuple(upper))
    return Particles.create(x, v, volume / len(x), u, rho, eta=options.eta), options


def _vphi(p: Particles):
    r = np.hypot(p.x[:, 0], p.x[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        vphi = np.where(r > 0, (p.x[:, 0] * p.v[:, 1] - p.x[:, 1] * p.v[:, 0]) / r, 0.0)
    return r, vphi


def analyze(sim: Simulation, params: dict) -> dict:
    p = sim.particles
    r, vphi = _vphi(p)
    volumes = p.mass / p.rho
    inside = r < 0.5
    edges = np.linspace(0.0, 0.5, int(params["bins"]) + 1)
    index = np.digitize(r[inside], edges) - 1
    binned = []
    for b in range(len(edges) - 1):
        sel = index == b
        if np.any(sel):
            centre = 0.5 * (edges[b] + edges[b + 1])
            binned.append(abs(np.mean(vphi[inside][sel]) - azimuthal_velocity(centre)))
    return {
        **error_norms("vphi", vphi[inside], azimuthal_velocity(r[inside]), volumes[inside]),
        "l1_vphi_binned": float(np.mean(binned)),
    }


def profiles(sim: Simulation, params: dict) -> dict:
    r, vphi = _vphi(sim.particles)
    order = np.argsort(r, kind="stable")
    return {"r": r[order], "vphi": vphi[order], "vphi_exact": azimuthal_velocity(r[order])}
