"""The blob test (Agertz et al. 2007, MNRAS 380, 963), in 2D.

Setup.  A cold dense cloud of radius R (= ``radius``, the unit of length)
at rest in pressure equilibrium with a supersonic wind: density contrast
chi = rho_cloud / rho_wind = 10, so T_wind = chi T_cloud; the wind moves
along +x at Mach 2.7 of its own sound speed.  Periodic box 40 R x 10 R,
cloud centre at (5 R, 5 R): the 2D geometry of the blob test in Spheral
(tests/functional/Hydro/Blob/Blob-2d.py there).  Equal-mass particles on
hexagonal lattices, the wind's with a hole of radius R, the cloud's with
spacing 1/sqrt(chi) of the wind's, a sharp contact as in Agertz et al.
``resolution`` is the number of wind particle spacings per cloud radius.

Agertz et al. ran the test in 3D; on two shared cores a 3D run resolving
the cloud takes hours, so the catalogue has the 2D (cylindrical cloud)
version, which keeps what the test probes: whether the instabilities at
the cloud's surface strip it and mix it into the wind.

Metric (reference only: there is no exact solution).  The surviving cloud
mass fraction against time in units of the cloud-crushing time
t_cc = 2 R chi^(1/2) / v_wind (Agertz et al. 2007; so also Spheral's test):
cloud material is gas with rho > 0.64 rho_cloud and T < 0.9 T_wind (the
criterion of Agertz et al.; T is u here, the mean molecular weight being
the same everywhere), as a fraction of the initial cloud mass.  Agertz et al. give time in units
of t_KH = 1.6 t_cc; the default end t = 7.25775 is 2.5 t_KH = 4 t_cc for
gamma = 5/3 (t_cc = 1.8145).  The fraction is of the nominal cloud mass
chi rho_wind pi R^2; at t = 0 it is below 1 (``cloud_fraction_start``):
SPH smooths the density of the cloud's outer particles below 0.64 rho_cloud.
"""

from __future__ import annotations

import math

import numpy as np

from sphbench.core import Options, Particles, Simulation
from sphbench.ics.lattice import cell_sides, fill_box

DEFAULTS = {"chi": 10.0, "mach": 2.7, "pressure": 1.0, "rho_wind": 1.0, "radius": 1.0,
            "t_end": 7.25775, "report_tcc": [1.0, 2.0, 3.0],
            "density_threshold": 0.64, "temperature_threshold": 0.9}
#: Parameters that must be > 0 (checked when a case is read).
POSITIVE = ("chi", "mach", "pressure", "rho_wind", "radius", "density_threshold",
            "temperature_threshold")

#: Box in cloud radii (Spheral's 2D blob test) and the cloud centre.
BOX = (40.0, 10.0)
CENTRE = (5.0, 5.0)
#: The surviving fraction is a smooth function of time, not an error norm: a
#: change either way is a change of the scheme's mixing (sphbench.regress).
REGRESSION = {f"cloud_fraction_{when}": {"direction": "either", "rtol": 0.05}
              for when in ("start", "1tcc", "2tcc", "3tcc", "end")}


def wind_speed(params: dict, gamma: float) -> float:
    return params["mach"] * math.sqrt(gamma * params["pressure"] / params["rho_wind"])


def crushing_time(params: dict, gamma: float) -> float:
    """t_cc = 2 R chi^(1/2) / v_wind (Agertz et al. 2007)."""
    return 2.0 * params["radius"] * math.sqrt(params["chi"]) / wind_speed(params, gamma)


def _check(params: dict) -> None:
    for key in ("chi", "mach", "pressure", "rho_wind", "radius"):
        value = params[key]
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"blob parameter {key!r} must be a positive number, got {value!r}")
    if not params["chi"] > 1:
        raise ValueError(f"the cloud must be denser than the wind: chi > 1, got {params['chi']}")


def setup(params: dict, options: Options, resolution: int):
    if options.ndim != 2:
        raise ValueError("the blob case is 2D (see sphbench.problems.blob for why)")
    _check(params)
    if not (isinstance(resolution, int) and resolution >= 2):
        raise ValueError(f"resolution must be an integer >= 2, got {resolution!r}")
    radius, chi = params["radius"], params["chi"]
    box = np.array(BOX) * radius
    centre = np.array(CENTRE) * radius
    rho_wind = params["rho_wind"]
    rho_cloud = chi * rho_wind
    # Wind lattice: whole hexagonal cells across the periodic box.
    sides = cell_sides("hexagonal", 2, (radius / resolution) ** 2)
    sides = box / np.maximum(np.rint(box / sides), 1)
    wind = fill_box("hexagonal", np.zeros(2), box, sides)
    wind = wind[np.linalg.norm(wind - centre, axis=1) >= radius]
    mass = rho_wind * np.prod(box) / (np.prod(box / sides) * 2)
    # Cloud lattice: the same mass per particle at chi times the density.
    cloud_sides = cell_sides("hexagonal", 2, mass / rho_cloud)
    counts = np.ceil(2.0 * radius / cloud_sides)
    cloud = fill_box("hexagonal", centre - 0.5 * counts * cloud_sides,
                     centre + 0.5 * counts * cloud_sides, cloud_sides)
    cloud = cloud[np.linalg.norm(cloud - centre, axis=1) < radius]
    x = np.concatenate([wind, cloud])
    in_cloud = np.arange(len(x)) >= len(wind)
    rho = np.where(in_cloud, rho_cloud, rho_wind)
    u = params["pressure"] / ((options.gamma - 1.0) * rho)
    v = np.zeros_like(x)
    v[~in_cloud, 0] = wind_speed(params, options.gamma)
    options = options.with_(boundary=("periodic", "periodic", "open"), lower=(0.0, 0.0, 0.0),
                            upper=(float(box[0]), float(box[1]), 1.0))
    return Particles.create(x, v, mass, u, rho, eta=options.eta), options


def cloud_mass(particles: Particles, params: dict, gamma: float) -> float:
    """Mass of the gas with rho > 0.64 rho_cloud and T < 0.9 T_wind (Agertz et al. 2007)."""
    rho_cloud = params["chi"] * params["rho_wind"]
    u_wind = params["pressure"] / ((gamma - 1.0) * params["rho_wind"])
    cold_dense = (particles.rho > params["density_threshold"] * rho_cloud) \
        & (particles.u < params["temperature_threshold"] * u_wind)
    return float(particles.mass[cold_dense].sum())


def initial_cloud_mass(params: dict) -> float:
    """chi rho_wind pi R^2: the mass of the cloud as set up (per unit length)."""
    return params["chi"] * params["rho_wind"] * math.pi * params["radius"] ** 2


def monitor(sim: Simulation, params: dict) -> dict:
    return {"cloud_fraction": cloud_mass(sim.particles, params, sim.options.gamma)
            / initial_cloud_mass(params)}


def fraction_at(history: list[dict], t_tcc: float, t_cc: float) -> float:
    """The surviving fraction at t / t_cc (linear between the recorded steps)."""
    t = np.array([h["t"] for h in history]) / t_cc
    f = np.array([h["cloud_fraction"] for h in history])
    if not t[0] <= t_tcc <= t[-1] + 1e-9:
        raise ValueError(f"t/t_cc = {t_tcc} is outside the run (0 to {t[-1]:.3f})")
    return float(np.interp(t_tcc, t, f))


def analyze(sim: Simulation, params: dict, history: list[dict]) -> dict:
    t_cc = crushing_time(params, sim.options.gamma)
    metrics = {"cloud_fraction_start": history[0]["cloud_fraction"]}
    end = history[-1]["t"] / t_cc
    for t_tcc in params["report_tcc"]:
        if t_tcc <= end + 1e-9:
            metrics[f"cloud_fraction_{t_tcc:g}tcc"] = fraction_at(history, t_tcc, t_cc)
    metrics["cloud_fraction_end"] = history[-1]["cloud_fraction"]
    return metrics
