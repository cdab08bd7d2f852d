"""Special-relativistic shock tubes (Marti & Mueller 1994, 2003; Rosswog 2010),
1D, with the special-relativistic core (``physics = "special-relativistic"``).

States are given as computing-frame (N, v, P), as in the seed lecture and
issue 5; units c = 1.  Setup: the Newtonian family's particles
(:mod:`sphbench.problems.shock_tube`: equal baryon numbers nu on lattices
whose spacing follows N, frozen boundary particles beyond |x| = 0.5) with
the rest-frame internal energy u = P / ((Gamma - 1) n), n = N / gamma.

The right state may carry a sinusoidal density perturbation (Rosswog 2010,
test 5): N_R(x) = N_R (1 + perturbation sin(wavenumber x)) / ..., realised by
moving the right-hand particles (equal nu) so that their density follows it.

Analysis: the exact solution (sphbench.exact.sr_riemann, rest-frame states
n = N / gamma) at the particles; volume-weighted L1 errors of the rest-frame
density n, of v_x and of P over the gas inside the tube.  With a
perturbation there is no exact solution; the family then compares with a
converged high-resolution run of the scheme itself (``reference_resolution``),
stated as such in the case file.

``frame_velocity`` V (general-relativistic core only) runs the same tube in
coordinates moving with V along x, x' = x - V t (``metric = moving-frame``:
g_00 = -(1 - V^2), g_0x = V): every coordinate velocity is v - V at the start,
and the analysis maps the particles back, x = x' + V t, v = v' + V, before
comparing with the exact solution, which is the lab frame's.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import optimize

from sphbench.core import Options, Particles, Simulation, relativistic
from sphbench.exact.sr_riemann import sample
from sphbench.metrics import l1_error
from sphbench.problems import shock_tube

DEFAULTS = {
    "left": [10.0, 0.0, 40.0 / 3.0],
    "right": [1.0, 0.0, 1e-6],
    "x0": 0.0,
    "t_end": 0.35,
    "wall": "frozen",
    "lattice": "",
    "perturbation": 0.0,
    "wavenumber": 50.0,
    "reference_resolution": 0,
    "frame_velocity": 0.0,
}
#: Parameters that must be > 0, and >= 0 (checked when a case is read).
POSITIVE = ("wavenumber",)
NON_NEGATIVE = ("reference_resolution",)

HALF_LENGTH = shock_tube.HALF_LENGTH


def _lorentz(v: float) -> float:
    return 1.0 / math.sqrt((1.0 - abs(v)) * (1.0 + abs(v)))


def rest_frame_state(state) -> tuple[float, float, float]:
    """(n, v, P) of a computing-frame state (N, v, P)."""
    density, v, pressure = map(float, state)
    return density / _lorentz(v), v, pressure


def setup(params: dict, options: Options, resolution: int):
    if options.ndim != 1:
        raise ValueError("the relativistic shock tubes exist in 1D")
    options = options.with_(physics=relativistic(options))
    particles, options = shock_tube.setup(params, options, resolution)
    gamma = options.gamma
    x = particles.x[:, 0]
    n_left, v_left, p_left = rest_frame_state(params["left"])
    n_right, v_right, p_right = rest_frame_state(params["right"])
    left = x < float(params["x0"])
    amplitude = float(params["perturbation"])
    if amplitude:
        if not abs(amplitude) < 1:
            raise ValueError("perturbation must satisfy |A| < 1")
        x[~left] = _perturbed_positions(x[~left], float(params["x0"]), amplitude,
                                        float(params["wavenumber"]))
        particles.x[:, 0] = x
    rest = np.where(left, n_left, n_right)
    if amplitude:
        rest = np.where(left, rest, n_right * _shape(x, amplitude, float(params["wavenumber"])))
    pressure = np.where(left, p_left, p_right)
    particles.u[:] = pressure / ((gamma - 1.0) * rest)
    lorentz = np.where(left, _lorentz(v_left), _lorentz(v_right))
    particles.rho[:] = rest * lorentz
    particles.h[:] = options.eta * particles.mass / particles.rho
    frame = float(params["frame_velocity"])
    if frame:
        if not options.general_relativistic:
            raise ValueError("frame_velocity needs physics = general-relativistic")
        if not abs(frame) < 1.0:
            raise ValueError("frame_velocity must satisfy |V| < 1")
        options = options.with_(metric="moving-frame", frame_velocity=(frame, 0.0, 0.0))
        particles.v[:, 0] -= frame
    return particles, options


def _shape(x, amplitude, wavenumber):
    return 1.0 + amplitude * np.sin(wavenumber * np.asarray(x))


def _perturbed_positions(x, x0, amplitude, wavenumber):
    """Move equally spaced right-hand particles so that their density follows
    1 + A sin(k x) (inverse of the cumulative profile from x0)."""
    def cumulative(y):
        return (y - x0) - amplitude / wavenumber * (np.cos(wavenumber * y)
                                                    - np.cos(wavenumber * x0))
    order = np.argsort(x)
    xs = x[order]
    # The unperturbed lattice puts particle k at x0 + (k + 1/2) dx; the
    # perturbed one where the cumulative profile reaches the same value.
    targets = xs - x0
    out = np.empty_like(xs)
    for i, target in enumerate(targets):
        lo, hi = x0, x0 + 2.0 * target + 1.0
        out[i] = optimize.brentq(lambda y: cumulative(y) - target, lo, hi, xtol=1e-15,
                                 rtol=1e-15)
    result = np.empty_like(x)
    result[order] = out
    return result


def exact_profiles(params: dict, gamma: float, x, t: float) -> dict[str, np.ndarray]:
    n, v, p = sample(np.asarray(x), t, rest_frame_state(params["left"]),
                     rest_frame_state(params["right"]), gamma, x0=float(params["x0"]))
    return {"n": n, "v": v, "P": p}


def _lab_frame(sim: Simulation) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities along x in the frame of the exact solution."""
    p = sim.particles
    frame = sim.options.frame_velocity[0] if sim.options.metric == "moving-frame" else 0.0
    return p.x[:, 0] + frame * sim.time, p.v[:, 0] + frame


def _measured(sim: Simulation, mask) -> dict[str, np.ndarray]:
    p = sim.particles
    v = _lab_frame(sim)[1][mask]
    lorentz = 1.0 / np.sqrt((1.0 - v) * (1.0 + v))
    return {"n": p.rho[mask] / lorentz, "v": v, "P": p.pressure[mask]}


def analyze(sim: Simulation, params: dict) -> dict:
    """L1 errors of n, v_x and P over the gas in |x| < 0.5 against the exact
    solution, or with a perturbation against the reference run."""
    p = sim.particles
    x_lab = _lab_frame(sim)[0]
    gas = p.gas & (np.abs(x_lab) < HALF_LENGTH)
    x = x_lab[gas]
    measured = _measured(sim, gas)
    volumes = p.mass[gas] / p.rho[gas]
    if float(params["perturbation"]):
        exact = reference_profiles(params, sim.options, sim.time, x)
    else:
        exact = exact_profiles(params, sim.options.gamma, x, sim.time)
    return {f"l1_{name}": l1_error(measured[name], exact[name], volumes)
            for name in ("n", "v", "P")}


_REFERENCES: dict = {}


def reference_profiles(params: dict, options: Options, t: float, x) -> dict[str, np.ndarray]:
    """The scheme's own run at ``reference_resolution``, interpolated to x
    (cached per process)."""
    resolution = int(params["reference_resolution"])
    if resolution < 2:
        raise ValueError("a perturbed shock tube needs a reference_resolution")
    key = (repr(sorted((k, repr(v)) for k, v in params.items())), repr(options), t)
    if key not in _REFERENCES:
        particles, ref_options = setup(params, options, resolution)
        sim = Simulation(particles, ref_options)
        sim.run(t)
        gas = sim.particles.gas
        x_lab = _lab_frame(sim)[0][gas]
        order = np.argsort(x_lab)
        measured = _measured(sim, gas)
        _REFERENCES[key] = (x_lab[order], {k: v[order] for k, v in measured.items()})
    xr, values = _REFERENCES[key]
    return {k: np.interp(x, xr, v) for k, v in values.items()}


def profiles(sim: Simulation, params: dict) -> dict[str, np.ndarray]:
    p = sim.particles
    gas = p.gas
    x_lab = _lab_frame(sim)[0]
    order = np.argsort(x_lab[gas], kind="stable")
    x = x_lab[gas][order]
    measured = {k: v[order] for k, v in _measured(sim, gas).items()}
    out = {"x": x, **measured}
    if not float(params["perturbation"]):
        exact = exact_profiles(params, sim.options.gamma, x, sim.time)
        out.update({f"{k}_exact": v for k, v in exact.items()})
    return out
