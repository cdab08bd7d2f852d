"""Rayleigh-Taylor instability (2D), the set-up of Abel (2011) as widely used.

Setup.  x in [0, 0.5] periodic, y in [0, 1]; rho = 1 + 1/(1 + exp(-(y - 0.5)/0.025))
(heavy gas on top), uniform gravity g = -0.5 in y, hydrostatic pressure with
P = 10/7 at y = 0.5, gamma = 1.4; seed v_y = 0.025 (1 + cos 8 pi (x + 1/4))
(1 + cos 5 pi (y - 1/2)) for 0.3 < y < 0.7.  Equal masses on a hexagonal
lattice stretched in y through the inverse cumulative mass; beyond y = 0 and
y = 1 the lattice continues as frozen layers in the hydrostatic state.

Analysis.  The seed is a velocity, not an eigenmode: its v_y decays while the
interface it displaces grows, so the metric follows the interface itself:
the k = 8 pi Fourier amplitude of the height y - 1/2 of the particles in the
layer 1.25 < rho < 1.75, every step.  Its e-folding rate over the early
phase (t = 0.25-1.25, after the seed has displaced the interface and before
the fingers turn non-linear) against the sharp-interface linear rate
sqrt(A k |g|) (Atwood number A = 1/3; Chandrasekhar 1961), which the smoothed
layer (k L = 0.63) lowers; the amplitude at the end; and the mixing-layer
half-height from the 1.5-density contour.

Measured (2026-12-14, resolution 64): with the catalogue's M6 / Cullen-Dehnen
numerics the amplitude creeps from 1e-2 to 5e-2 by t = 3; the `standard`
scheme does not grow at all (3e-3 throughout); `best` grows at 1.9 per unit
time early on, close to the sharp-interface 2.05 (the seed lecture's
"best" vs "worst = std. approach" picture).
"""

from __future__ import annotations

import math

import numpy as np

from sphbench.core import Options, Particles, Simulation
from sphbench.ics.lattice import DEFAULT_LATTICE, cell_sides, fill_box

DEFAULTS = {"t_end": 2.0, "gravity": -0.5, "interface_pressure": 10.0 / 7.0,
            "smoothing": 0.025, "seed": 0.025, "lattice": ""}
#: Parameters that must be > 0, and >= 0 (checked when a case is read).
POSITIVE = ("interface_pressure",)
NON_NEGATIVE = ("smoothing",)

#: Window of the early growth fit.
EARLY = (0.25, 1.25)

WIDTH = 0.5
WAVENUMBER = 8.0 * math.pi
SUPPORT_MARGIN = 1.2


def density(params, y):
    return 1.0 + 1.0 / (1.0 + np.exp(-(np.asarray(y) - 0.5) / params["smoothing"]))


def _cumulative(params, y):
    """int_0^y rho dy' (exact: softplus)."""
    s = params["smoothing"]
    return y + s * (np.logaddexp(0.0, (y - 0.5) / s) - np.logaddexp(0.0, -0.5 / s))


def pressure(params, y):
    """Hydrostatic: P(y) = P_i + g int_{1/2}^{y} rho dy'."""
    return params["interface_pressure"] + params["gravity"] * (
        _cumulative(params, np.asarray(y)) - _cumulative(params, 0.5))


def setup(params: dict, options: Options, resolution: int):
    if options.ndim != 2:
        raise ValueError("the Rayleigh-Taylor case is 2D")
    kind = params.get("lattice") or DEFAULT_LATTICE[2]
    support = options.support_radius
    layer = SUPPORT_MARGIN * support * options.eta / resolution
    y_low, y_high = -layer, 1.0 + layer
    mass_low, mass_high = _cumulative(params, y_low), _cumulative(params, y_high)
    # lattice in (x, s) with s the mass coordinate (unit density in the light gas)
    sides = cell_sides(kind, 2, resolution**-2.0)
    counts = np.maximum(np.rint(np.array([WIDTH, mass_high - mass_low]) / sides), 1)
    sides = np.array([WIDTH, mass_high - mass_low]) / counts
    points = fill_box(kind, np.array([0.0, mass_low]), np.array([WIDTH, mass_high]), sides)
    table_y = np.linspace(y_low, y_high, 400001)
    x = points.copy()
    x[:, 1] = np.interp(points[:, 1], _cumulative(params, table_y), table_y)
    y = x[:, 1]
    rho = density(params, y)
    u = pressure(params, y) / ((options.gamma - 1.0) * rho)
    v = np.zeros_like(x)
    seeded = (y > 0.3) & (y < 0.7)
    v[seeded, 1] = params["seed"] * (1 + np.cos(WAVENUMBER * (x[seeded, 0] + 0.25))) * (
        1 + np.cos(5 * math.pi * (y[seeded] - 0.5)))
    frozen = ((y < 0.0) | (y > 1.0)).astype(np.intc)
    v[frozen == 1] = 0.0
    mass = np.prod(sides) / 2.0 * 1.0   # two lattice points per cell, unit s-density
    options = options.with_(boundary=("periodic", "open", "open"), lower=(0.0, 0.0, 0.0),
                            upper=(WIDTH, 1.0, 1.0), gravity=(0.0, params["gravity"], 0.0))
    return Particles.create(x, v, mass, u, rho, frozen=frozen, eta=options.eta), options


def interface_amplitude(p: Particles) -> float:
    """k = 8 pi amplitude of the height of the interface layer 1.25 < rho < 1.75."""
    layer = p.gas & (np.abs(p.rho - 1.5) < 0.25)
    if not np.any(layer):
        return float("nan")
    phase = WAVENUMBER * (p.x[layer, 0] + 0.25)
    height = p.x[layer, 1] - 0.5
    return float(2.0 * math.hypot(np.mean(height * np.cos(phase)),
                                  np.mean(height * np.sin(phase))))


def monitor(sim: Simulation, params: dict) -> dict:
    return {"amplitude": interface_amplitude(sim.particles)}


def early_growth_rate(history: list[dict]) -> float:
    """Least-squares e-folding rate of the interface amplitude in EARLY."""
    t = np.array([h["t"] for h in history])
    a = np.array([h["amplitude"] for h in history])
    window = (t >= EARLY[0]) & (t <= EARLY[1]) & (a > 0) & np.isfinite(a)
    if window.sum() < 3:
        return float("nan")
    slope, _ = np.polyfit(t[window], np.log(a[window]), 1)
    return float(slope)


def linear_rate(params: dict) -> float:
    atwood = (2.0 - 1.0) / (2.0 + 1.0)
    return math.sqrt(atwood * WAVENUMBER * abs(params["gravity"]))


def analyze(sim: Simulation, params: dict, history: list[dict]) -> dict:
    p = sim.particles
    gas = p.gas
    light_up = p.x[gas, 1][p.rho[gas] < 1.5]
    heavy_down = p.x[gas, 1][p.rho[gas] > 1.5]
    height = 0.5 * (light_up.max() - heavy_down.min()) if len(light_up) and len(heavy_down) \
        else float("nan")
    rate = early_growth_rate(history)
    return {"growth_rate": rate, "growth_deficit": 1.0 - rate / linear_rate(params),
            "amplitude_end": interface_amplitude(p), "mixing_height": float(height)}
