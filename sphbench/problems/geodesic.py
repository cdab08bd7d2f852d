"""Test particles on geodesics of the Schwarzschild and Kerr metrics
(general-relativistic core, ``test_particles = true``; G = c = M = 1).

Setup (``orbit``), positions in Cartesian Kerr-Schild coordinates, hole at
the origin with its spin along +z:
* ``near-circular``: four particles at Boyer-Lindquist radius ``radius`` in
  the equatorial plane: a circular prograde orbit; the same with a radial
  velocity ``kick`` times its orbital speed (at the circular orbit's U_phi);
  the same with that vertical
  velocity; and a circular retrograde orbit at ``retrograde_radius``.  A
  circular orbit at BL radius r is a circle of Cartesian radius
  sqrt(r^2 + a^2) turning at Omega (t_KS and phi_KS differ from BL by
  functions of r alone).
* ``eccentric``: one particle between ``periapsis`` and ``apoapsis``
  (Schwarzschild), started at apoapsis with U_phi = L.
* ``plunge``: a particle released from rest at ``start``; two circular
  orbits at ``inside`` and ``outside`` the innermost stable circular orbit,
  each given the inward radial ``kick``.  Particles that fall within
  ``accretion_radius`` (inside the horizon) leave the run.
``resolution`` sets the step: orbit_factor = 1 / resolution (dt <= that
times sqrt(r^3 / M) for every particle).

Analysis.  The monitor records, per particle (by original index), the times
at which the unwrapped azimuth passes a multiple of 2 pi, the radial
coordinate velocity dr/dt turns positive (periapsis) and z turns positive
(ascending node), each by cubic interpolation through the four samples
around it, and for the infall the time r reaches the horizon.  Straight-line
fits of event times against their count give the periods, compared with
sphbench.exact.geodesics; the energy -U_0 (epsilon) and U_phi (x S_y - y S_x)
of each surviving particle are compared with their initial values.
"""

from __future__ import annotations

import math

import numpy as np

from scipy.optimize import brentq

from sphbench.core import Options, Particles, Simulation, gr_conserved, metric_values
from sphbench.exact.geodesics import (circular_frequency, infall_time, isco_radius,
                                      radial_epicyclic_frequency, schwarzschild_orbit,
                                      vertical_epicyclic_frequency)

DEFAULTS = {"t_end": 2000.0, "orbit": "near-circular", "radius": 10.0, "retrograde_radius": 12.0,
            "kick": 1e-4, "periapsis": 8.0, "apoapsis": 12.0, "start": 10.0, "inside": 5.5,
            "outside": 6.5}
POSITIVE = ("radius", "retrograde_radius", "periapsis", "apoapsis", "start", "inside", "outside")
NON_NEGATIVE = ("kick",)
ORBITS = ("near-circular", "eccentric", "plunge")


def _circular(radius: float, spin: float, prograde: bool = True, phase: float = 0.0):
    """Position and coordinate velocity of a circular equatorial orbit."""
    omega = circular_frequency(radius, 1.0, spin, prograde)
    rho = math.sqrt(radius**2 + spin**2)
    x = np.array([rho * math.cos(phase), rho * math.sin(phase), 0.0])
    return x, omega * np.array([-x[1], x[0], 0.0])


def _angular_momentum(x, v, options: Options) -> float:
    momentum = gr_conserved([x], [v], 0.0, 1.0, options.gamma, options.metric,
                            options.black_hole_mass, options.black_hole_spin)[0][0]
    return float(x[0] * momentum[1] - x[1] * momentum[0])


def _radial_kick(x, v, kick: float, options: Options):
    """v plus an outward radial velocity kick |v|, with the orbital part scaled
    so that U_phi stays that of the circular orbit.  Kerr-Schild's g_tr makes
    Theta, and so U_phi and E, change to first order in a bare kick, which
    would move the guiding centre by O(kick) and the measured epicyclic
    frequency with it; at fixed U_phi the centre moves by O(kick^2)."""
    radial = kick * np.linalg.norm(v) * x / np.linalg.norm(x)
    target = _angular_momentum(x, v, options)
    scale = brentq(lambda f: _angular_momentum(x, radial + f * v, options) - target,
                   0.9, 1.1, xtol=1e-16, rtol=1e-15)
    return radial + scale * v


def setup(params: dict, options: Options, resolution: int):
    orbit = params["orbit"]
    if orbit not in ORBITS:
        raise ValueError(f"unknown orbit {orbit!r}; known: {', '.join(ORBITS)}")
    if options.ndim != 3 or not options.general_relativistic or not options.test_particles:
        raise ValueError("the geodesic problems are 3D test particles of physics = "
                         "general-relativistic")
    if options.metric == "minkowski" or options.black_hole_mass != 1.0:
        raise ValueError("the geodesic problems need a black hole of mass 1")
    spin = options.black_hole_spin if options.metric == "kerr" else 0.0
    options = options.with_(orbit_factor=1.0 / resolution)
    kick = float(params["kick"])
    if orbit == "near-circular":
        r = float(params["radius"])
        x0, v0 = _circular(r, spin)
        radial = _radial_kick(x0, v0, kick, options)
        vertical = v0 + kick * np.linalg.norm(v0) * np.array([0.0, 0.0, 1.0])
        x3, v3 = _circular(float(params["retrograde_radius"]), spin, prograde=False)
        x = [x0, x0, x0, x3]
        v = [v0, radial, vertical, v3]
    elif orbit == "eccentric":
        if spin != 0.0:
            raise ValueError("eccentric orbits are Schwarzschild's (metric = schwarzschild)")
        exact = schwarzschild_orbit(params["periapsis"], params["apoapsis"])
        apo = float(params["apoapsis"])
        # At apoapsis U^r = 0 and U_phi = L: in Kerr-Schild (a = 0) the coordinate
        # velocity is v^y = (L / r^2) / U^t with U^t = E / (1 - 2/r) (+ the
        # Kerr-Schild shift 2/r U^r = 0).
        ut = exact["energy"] / (1.0 - 2.0 / apo)
        x = [np.array([apo, 0.0, 0.0])]
        v = [np.array([0.0, exact["angular_momentum"] / apo / ut, 0.0])]
    else:
        if options.accretion_radius <= 0.0:
            raise ValueError("the plunge needs an accretion_radius inside the horizon")
        isco = isco_radius(1.0, spin)
        if not params["inside"] < isco < params["outside"]:
            raise ValueError(f"inside and outside must bracket the innermost stable circular "
                             f"orbit, r = {isco:.6g}")
        inner_x, inner_v = _circular(float(params["inside"]), spin, phase=2.0)
        outer_x, outer_v = _circular(float(params["outside"]), spin, phase=4.0)
        inner_v = inner_v - kick * np.linalg.norm(inner_v) * inner_x / np.linalg.norm(inner_x)
        outer_v = outer_v - kick * np.linalg.norm(outer_v) * outer_x / np.linalg.norm(outer_x)
        x = [np.array([float(params["start"]), 0.0, 0.0]), inner_x, outer_x]
        v = [np.zeros(3), inner_v, outer_v]
    # Test particles have no neighbours: rho and h only satisfy the state checks.
    particles = Particles.create(np.array(x), np.array(v), mass=1.0, u=0.0, rho=1.0, h=1.0)
    return particles, options


def make_monitor(params: dict):
    """Event times per particle (see the module's docstring)."""
    samples: dict[int, list] = {}   # original index -> last four (t, azimuth, v_r, z, r)
    horizon = {"r": None}

    def observe(sim: Simulation):
        o = sim.options
        p = sim.particles
        if horizon["r"] is None:
            a = o.black_hole_spin if o.metric == "kerr" else 0.0
            horizon["r"] = 1.0 + math.sqrt(1.0 - a * a)
            # The first call: each particle's energy -U_0 and U_phi = x S_y - y S_x.
            angular = p.x[:, 0] * p.momentum[:, 1] - p.x[:, 1] * p.momentum[:, 0]
            initial = {"energy": p.energy.tolist(), "angular_momentum": angular.tolist()}
        else:
            initial = None
        radius = metric_values(p.x, o.metric, o.black_hole_mass, o.black_hole_spin,
                               o.frame_velocity)["radius"]
        events = []
        for k, index in enumerate(sim.original_index):
            x, v = p.x[k], p.v[k]
            raw = math.atan2(x[1], x[0])
            history = samples.setdefault(int(index), [])
            if history:
                delta = raw - history[-1][1]
                azimuth = history[-1][1] + delta - 2.0 * math.pi * round(delta / (2.0 * math.pi))
            else:
                azimuth = raw
            # dr/dt with r^2 = |x|^2 - a^2 in the equatorial plane (and |x| for a = 0);
            # the radial orbits stay in the plane, so this is exact for them.
            v_r = float(x @ v) / radius[k]
            history.append((sim.time, azimuth, v_r, x[2], radius[k]))
            del history[:-4]
            if len(history) < 4:
                continue
            events.extend(_events(int(index), history, horizon["r"]))
        if initial is not None:
            return {"events": events, "initial": initial}
        return {"events": events} if events else None
    return observe


def _crossing(history, column: int, level: float, upward: bool = True):
    """Time at which column crosses `level` between the middle two samples
    (cubic through the four), or None."""
    before, after = history[1][column] - level, history[2][column] - level
    if not ((before < 0.0 <= after) if upward else (before > 0.0 >= after)):
        return None
    t = np.array([h[0] for h in history])
    y = np.array([h[column] for h in history]) - level
    centre, scale = t[1], t[2] - t[1]
    cubic = np.polynomial.Polynomial.fit((t - centre) / scale, y, 3, domain=[-1, 1],
                                         window=[-1, 1])
    roots = [r.real for r in cubic.roots() if abs(r.imag) < 1e-12 and -1e-9 <= r.real <= 1 + 1e-9]
    return centre + scale * roots[0] if roots else None


def _events(index: int, history, horizon_radius: float) -> list[dict]:
    out = []
    turns = math.floor(history[1][1] / (2.0 * math.pi))
    for level, upward in (((turns + 1) * 2.0 * math.pi, True), (turns * 2.0 * math.pi, False)):
        at = _crossing(history, 1, level, upward)
        if at is not None:
            out.append({"particle": index, "kind": "azimuth", "time": at})
    at = _crossing(history, 2, 0.0)
    if at is not None:
        t = [h[0] for h in history]
        angle = float(np.polyval(np.polyfit(np.array(t) - t[1], [h[1] for h in history], 3),
                                 at - t[1]))
        out.append({"particle": index, "kind": "periapsis", "time": at, "angle": angle})
    at = _crossing(history, 3, 0.0)
    if at is not None:
        out.append({"particle": index, "kind": "node", "time": at})
    at = _crossing(history, 4, horizon_radius, upward=False)
    if at is not None:
        out.append({"particle": index, "kind": "horizon", "time": at})
    return out


def _period(events: list[dict], particle: int, kind: str, minimum: int = 3) -> tuple[float, list]:
    chosen = [e for e in events if e["particle"] == particle and e["kind"] == kind]
    if len(chosen) < minimum:
        raise ValueError(f"particle {particle}: only {len(chosen)} {kind} events recorded; "
                         "t_end must cover more orbits")
    times = np.array([e["time"] for e in chosen])
    return float(np.polyfit(np.arange(len(times)), times, 1)[0]), chosen


def analyze(sim: Simulation, params: dict, history: list[dict] | None = None) -> dict:
    events = [e for entry in (history or []) for e in entry["events"]]
    o = sim.options
    spin = o.black_hole_spin if o.metric == "kerr" else 0.0
    metrics = {}
    orbit = params["orbit"]
    if orbit == "near-circular":
        r = float(params["radius"])
        period, _ = _period(events, 0, "azimuth")
        metrics["circular_period_error"] = abs(period * abs(circular_frequency(r, 1.0, spin))
                                               / (2.0 * math.pi) - 1.0)
        period, _ = _period(events, 1, "periapsis")
        metrics["radial_frequency_error"] = abs(
            2.0 * math.pi / period / radial_epicyclic_frequency(r, 1.0, spin) - 1.0)
        period, _ = _period(events, 2, "node")
        metrics["vertical_frequency_error"] = abs(
            2.0 * math.pi / period / vertical_epicyclic_frequency(r, 1.0, spin) - 1.0)
        period, _ = _period(events, 3, "azimuth")
        omega = circular_frequency(float(params["retrograde_radius"]), 1.0, spin, prograde=False)
        metrics["retrograde_period_error"] = abs(period * abs(omega) / (2.0 * math.pi) - 1.0)
    elif orbit == "eccentric":
        exact = schwarzschild_orbit(params["periapsis"], params["apoapsis"])
        period, chosen = _period(events, 0, "periapsis")
        angles = np.array([e["angle"] for e in chosen])
        advance = float(np.polyfit(np.arange(len(angles)), angles, 1)[0]) - 2.0 * math.pi
        metrics["radial_period_error"] = abs(period / exact["radial_period"] - 1.0)
        metrics["precession_error"] = abs(advance / exact["precession"] - 1.0)
    else:
        crossing = [e["time"] for e in events if e["particle"] == 0 and e["kind"] == "horizon"]
        if not crossing:
            raise ValueError("the infalling particle did not reach the horizon by t_end")
        exact = infall_time(params["start"], 1.0 + math.sqrt(1.0 - spin * spin))
        metrics["horizon_time_error"] = abs(crossing[0] / exact - 1.0)
        # 0 when each particle did what it should (gated with max = 0.5).
        gone = set(sim.absorbed_indices)
        metrics["infall_survived"] = float(0 not in gone)
        metrics["inside_isco_survived"] = float(1 not in gone)
        metrics["outside_isco_absorbed"] = float(2 in gone)
    metrics.update(_drifts(sim, history[0]["initial"]))
    return metrics


def _drifts(sim: Simulation, first: dict) -> dict:
    """Largest changes over the run of each surviving particle's energy -U_0,
    relative to its binding energy |1 - E|, and of its U_phi, relative to |U_phi|."""
    p = sim.particles
    energy, angular = 0.0, 0.0
    for k, index in enumerate(sim.original_index):
        e0, l0 = first["energy"][index], first["angular_momentum"][index]
        l = p.x[k, 0] * p.momentum[k, 1] - p.x[k, 1] * p.momentum[k, 0]
        energy = max(energy, abs(p.energy[k] - e0) / abs(1.0 - e0))
        if abs(l0) > 0.0:
            angular = max(angular, abs(l - l0) / abs(l0))
    return {"energy_drift": energy, "angular_momentum_drift": angular}
