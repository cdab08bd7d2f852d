"""Kelvin-Helmholtz instability, triggered (McNally, Lyra & Passy 2012).

Setup (their eqs. 1-4).  Periodic unit box; two shear layers at y = 1/4 and
3/4 smoothed over L = 0.025: rho from 1 to 2 and v_x from +0.5 to -0.5, each
as a pair of exponentials; v_y = 0.01 sin(4 pi x); P = 2.5; gamma = 5/3.
Equal masses: a hexagonal lattice in (x, mass coordinate), stretched in y
through the inverse cumulative mass, so the particle density follows rho(y).
``smoothing = 0`` gives sharp contacts (the untriggered variant uses a
sharp contact and no seed: ``seed = 0``).  ``lattice = "glass"``
relaxes the mapped lattice into a glass at fixed u per particle
(sphbench.ics.glass.relax_positions), so that it keeps the layers'
densities; each particle keeps the state (rho, u, v_x) of its place on the
lattice: a contact defined by the particles, with glass-like noise.

Analysis.  The mode amplitude of McNally et al. (their eqs. 6-9): the
v_y-weighted sin/cos(4 pi x) moments with exp(-4 pi |y - y_layer|)
weights, recorded every step; the e-folding rate fitted over the early
phase (amplitude between 1.5 and 5 times its initial value), and its
deficit against the sharp-interface incompressible rate
k |dU| sqrt(rho1 rho2) / (rho1 + rho2) (Chandrasekhar 1961), which the
smoothed layer does not reach.
"""

from __future__ import annotations

import math

import numpy as np

from sphbench.core import Options, Particles, Simulation
from sphbench.ics.contacts import equal_mass_positions
from sphbench.ics.glass import relax_positions
from sphbench.ics.lattice import DEFAULT_LATTICE, cell_sides, fill_box

DEFAULTS = {"t_end": 1.5, "rho1": 1.0, "rho2": 2.0, "u1": 0.5, "u2": -0.5,
            "smoothing": 0.025, "seed": 0.01, "pressure": 2.5, "lattice": ""}
#: Parameters that must be > 0, and >= 0 (checked when a case is read).
POSITIVE = ("rho1", "rho2", "pressure")
NON_NEGATIVE = ("smoothing",)

WAVENUMBER = 4.0 * math.pi
#: Glass start (lattice = "glass"): displacement of up to this many local
#: spacings before relaxing, and the seed of the random numbers.
GLASS_PERTURBATION = 0.5
GLASS_SEED = 0
#: Regression tolerances (sphbench.regress): the growth rate is no error
#: norm; a change either way is a change of the scheme's behaviour.
REGRESSION = {"growth_rate": {"direction": "either", "rtol": 0.05}}


def _profile(params: dict, y, outer: float, inner: float):
    """McNally et al. (2012), eq. 1-2: the smoothed two-layer profile."""
    y = np.asarray(y, dtype=np.float64)
    mid = 0.5 * (outer - inner)
    length = params["smoothing"]
    if length == 0:
        return np.where((y >= 0.25) & (y < 0.75), inner, outer)
    return np.select(
        [y < 0.25, y < 0.5, y < 0.75],
        [outer - mid * np.exp((y - 0.25) / length),
         inner + mid * np.exp((0.25 - y) / length),
         inner + mid * np.exp((y - 0.75) / length)],
        outer - mid * np.exp((0.75 - y) / length))


def density(params, y):
    return _profile(params, y, params["rho1"], params["rho2"])


def shear_velocity(params, y):
    return _profile(params, y, params["u1"], params["u2"])


def setup(params: dict, options: Options, resolution: int):
    if options.ndim != 2:
        raise ValueError("the Kelvin-Helmholtz case is 2D")
    kind = params.get("lattice") or DEFAULT_LATTICE[2]
    glass = kind == "glass"
    if glass:
        kind = DEFAULT_LATTICE[2]
    # Lattice in (x, s), s the mass coordinate; mean spacing 1 / resolution in the
    # low-density gas.
    mean_rho = (params["rho1"] + params["rho2"]) / 2.0
    sides = cell_sides(kind, 2, 1.0 / (resolution**2 * mean_rho / params["rho1"]))
    counts = np.maximum(np.rint(1.0 / sides), 1)
    sides = 1.0 / counts
    points = fill_box(kind, np.zeros(2), np.ones(2), sides)
    x, total_mass = equal_mass_positions(points, lambda y: density(params, y), 1, 0.0, 1.0)
    rho = density(params, x[:, 1])
    u = params["pressure"] / ((options.gamma - 1.0) * rho)
    mass = total_mass / len(x)
    if glass:
        # Each particle keeps the state of its place on the mapped lattice (its
        # phase); the positions relax at fixed u towards uniform pressure, so
        # the glass keeps the density contrast (sphbench.ics.glass).
        rng = np.random.default_rng(GLASS_SEED)
        spacing = 1.0 / np.sqrt(len(x) * rho / total_mass)
        start = x + rng.uniform(-GLASS_PERTURBATION, GLASS_PERTURBATION, x.shape) \
            * spacing[:, None]
        relaxed, _, _ = relax_positions(start, np.ones(2), kernel=options.kernel,
                                        eta=options.eta, u=u, mass=mass)
        phase_y = x[:, 1]
        x = relaxed
    else:
        phase_y = x[:, 1]
    v = np.stack([shear_velocity(params, phase_y),
                  params["seed"] * np.sin(WAVENUMBER * x[:, 0])], axis=1)
    options = options.with_(boundary=("periodic", "periodic", "open"),
                            lower=(0.0, 0.0, 0.0), upper=(1.0, 1.0, 1.0))
    return Particles.create(x, v, mass, u, rho, eta=options.eta), options


def mode_amplitude(particles: Particles) -> float:
    """McNally et al. (2012), eqs. 6-9, with SPH volumes m/rho."""
    x, y = particles.x[:, 0], particles.x[:, 1]
    vy = particles.v[:, 1]
    distance = np.where(y < 0.5, np.abs(y - 0.25), np.abs((1.0 - y) - 0.25))
    weight = np.exp(-WAVENUMBER * distance) * particles.mass / particles.rho
    s = np.sum(vy * np.sin(WAVENUMBER * x) * weight)
    c = np.sum(vy * np.cos(WAVENUMBER * x) * weight)
    d = np.sum(weight)
    return float(2.0 * math.hypot(s / d, c / d))


def monitor(sim: Simulation, params: dict) -> dict:
    return {"amplitude": mode_amplitude(sim.particles)}


def sharp_interface_rate(params: dict) -> float:
    rho1, rho2 = params["rho1"], params["rho2"]
    return WAVENUMBER * abs(params["u1"] - params["u2"]) * math.sqrt(rho1 * rho2) / (rho1 + rho2)


def growth_rate(history: list[dict]) -> float:
    """Least-squares e-folding rate while 1.5 a0 < a < 5 a0 (nan if never)."""
    t = np.array([h["t"] for h in history])
    a = np.array([h["amplitude"] for h in history])
    a0 = a[0]
    window = (a > 1.5 * a0) & (a < 5.0 * a0)
    if a0 <= 0 or window.sum() < 3:
        return float("nan")
    slope, _ = np.polyfit(t[window], np.log(a[window]), 1)
    return float(slope)


def analyze(sim: Simulation, params: dict, history: list[dict]) -> dict:
    if params["seed"] == 0:
        # Untriggered: only the scheme's own noise seeds the mode.
        return {"amplitude_end": mode_amplitude(sim.particles),
                "amplitude_max": float(max(h["amplitude"] for h in history))}
    rate = growth_rate(history)
    return {
        "amplitude_end": mode_amplitude(sim.particles),
        "growth_rate": rate,
        "growth_deficit": 1.0 - rate / sharp_interface_rate(params),
    }
