"""Orbits of point masses: a Kepler binary, and a test mass in the
point-mass and Paczynski-Wiita potentials (G = 1, no gas).

Setup (``system``):
* ``binary``: two sinks of masses 0.5 on an orbit of semi-major axis 1 and
  eccentricity ``eccentricity``, started at apoapsis, centre of mass at rest;
  period 2 pi sqrt(a^3 / (G M)).
* ``point-mass`` and ``paczynski-wiita``: a sink of mass 1e-12 between the
  turning points ``periapsis`` and ``apoapsis`` of the external potential
  of mass 1 (Schwarzschild radius the option ``schwarzschild_radius`` for the
  second), started at apoapsis.
``resolution`` sets the step: orbit_factor = 1 / resolution (dt <= that times
sqrt(r^3 / (G M)); resolution 50 is about 330 steps per orbit at e = 0.5).

Analysis.  The monitor notes each periapsis passage (the minimum of the
separation, from a parabola through the three samples around it) and the
polar angle there.  A straight-line fit of those times against their count
gives the radial period, of the angles the periapsis advance per orbit,
against sphbench.exact.orbits (the Kepler period; for Paczynski-Wiita the
quadrature of T_r and of the precession); energy and angular momentum
errors over the run come from the harness's conservation record.
"""

from __future__ import annotations

import math

import numpy as np

from sphbench.core import Options, Particles, PointMasses, Simulation
from sphbench.exact.orbits import kepler_period, pw_orbit

DEFAULTS = {"t_end": 628.3185307179587, "system": "binary", "eccentricity": 0.5,
            "periapsis": 1.0, "apoapsis": 2.0}
#: Parameters that must be > 0 (checked when a case is read).
POSITIVE = ("periapsis", "apoapsis")
#: The set-up has point masses (sinks), whatever the parameters.
POINT_MASSES = True
SYSTEMS = ("binary", "point-mass", "paczynski-wiita")
TEST_MASS = 1e-12


def setup(params: dict, options: Options, resolution: int):
    system = params["system"]
    if system not in SYSTEMS:
        raise ValueError(f"unknown system {system!r}; known: {', '.join(SYSTEMS)}")
    if options.ndim != 3:
        raise ValueError("the Kepler problems are 3D")
    options = options.with_(orbit_factor=1.0 / resolution)
    if system == "binary":
        e = float(params["eccentricity"])
        apo = 1.0 + e
        speed = math.sqrt((1.0 - e) / (1.0 + e))
        sinks = PointMasses.create([[-0.5 * apo, 0, 0], [0.5 * apo, 0, 0]],
                                   [[0, -0.5 * speed, 0], [0, 0.5 * speed, 0]], [0.5, 0.5])
        return Particles.empty(3), options.with_(external_potential="none"), sinks
    rs = options.schwarzschild_radius if system == "paczynski-wiita" else 0.0
    orbit = pw_orbit(params["periapsis"], params["apoapsis"], schwarzschild_radius=rs)
    apo = float(params["apoapsis"])
    sinks = PointMasses.create([[apo, 0, 0]], [[0, orbit["angular_momentum"] / apo, 0]],
                               [TEST_MASS])
    options = options.with_(external_potential=system, potential_mass=1.0,
                            schwarzschild_radius=rs, potential_centre=(0.0, 0.0, 0.0))
    return Particles.empty(3), options, sinks


def expected(params: dict, options: Options) -> tuple[float, float]:
    """The radial period and the periapsis advance per radial period."""
    if params["system"] == "binary":
        return kepler_period(1.0, 1.0), 0.0
    rs = options.schwarzschild_radius if params["system"] == "paczynski-wiita" else 0.0
    orbit = pw_orbit(params["periapsis"], params["apoapsis"], schwarzschild_radius=rs)
    return orbit["radial_period"], orbit["precession"]


def _separation(sim: Simulation) -> np.ndarray:
    s = sim.sinks
    return s.x[1] - s.x[0] if s.n == 2 else s.x[0].copy()


def make_monitor(params: dict):
    """A monitor that returns an entry only at each periapsis passage."""
    samples: list[tuple[float, float, float]] = []   # (t, r, unwrapped angle)
    last = {"raw": None}

    def observe(sim: Simulation):
        d = _separation(sim)
        raw = math.atan2(d[1], d[0])
        if last["raw"] is None:
            angle = raw
        else:
            delta = raw - last["raw"]
            angle = samples[-1][2] + delta - 2.0 * math.pi * round(delta / (2.0 * math.pi))
        last["raw"] = raw
        samples.append((sim.time, float(np.linalg.norm(d)), angle))
        del samples[:-3]
        if len(samples) < 3:
            return None
        (t0, r0, _), (t1, r1, a1), (t2, r2, _) = samples
        if not (r1 < r0 and r1 <= r2):
            return None
        fit = np.polyfit([t0 - t1, 0.0, t2 - t1], [r0, r1, r2], 2)
        at = t1 - fit[1] / (2.0 * fit[0])
        angle_at = float(np.interp(at, [t0, t1, t2], [s[2] for s in samples]))
        return {"periapsis_time": at, "periapsis_angle": angle_at}
    return observe


def analyze(sim: Simulation, params: dict, history: list[dict] | None = None) -> dict:
    passages = history or []
    period, precession = expected(params, sim.options)
    if len(passages) < 3:
        raise ValueError(f"only {len(passages)} periapsis passages recorded: "
                         "t_end must cover at least three orbits")
    count = np.arange(len(passages))
    times = np.array([p["periapsis_time"] for p in passages])
    angles = np.array([p["periapsis_angle"] for p in passages])
    measured_period = np.polyfit(count, times, 1)[0]
    measured_advance = np.polyfit(count, angles, 1)[0] - 2.0 * math.pi
    return {"period_error": float(abs(measured_period / period - 1.0)),
            "precession_error": float(abs(measured_advance - precession))}
