"""Conservation: momentum and angular momentum to round-off, energy error ~ dt^2."""

import numpy as np
import pytest

from sphbench.core import Options, Particles, Simulation
from sphbench.ics.lattice import cell_sides, fill_box


def _perturbed_box(rng, ndim=3, ncells=5, amplitude=0.2, **option_changes):
    sides = cell_sides("fcc" if ndim == 3 else "hexagonal", ndim, 1.0)
    upper = np.rint(ncells * sides[0] / sides) * sides
    x = fill_box("fcc" if ndim == 3 else "hexagonal", np.zeros(ndim), upper, sides)
    x = (x + rng.normal(0, amplitude, x.shape)) % upper
    n = len(x)
    v = rng.normal(0, 0.3, x.shape)
    u = rng.uniform(0.5, 1.5, n)
    particles = Particles.create(x, v, 1.0, u, 1.0, eta=1.2)
    options = Options(ndim=ndim, kernel="M4", eta=1.2, boundary=("periodic",) * 3,
                      upper=tuple(upper) + (1.0,) * (3 - ndim), **option_changes)
    return particles, options


#: Equations of motion: the two formulations, and the variational one with
#: matrix gradients and / or pressure volume elements.
SCHEMES = {
    "variational": {},
    "vanilla": {"formulation": "vanilla"},
    "matrix": {"gradient": "matrix"},
    "pressure-volume": {"volume": "pressure"},
    "matrix+pressure-volume": {"gradient": "matrix", "volume": "pressure"},
    "reconstruction": {"reconstruction": "van-leer"},
}


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("switches", [("none", "none"), ("cullen-dehnen", "price2008"),
                                      ("morris-monaghan", "none"), ("entropy", "price2008"),
                                      ("entropy-noise", "none"), ("rosswog2020", "price2008"),
                                      ("cullen-dehnen", "price2008", "linear")])
def test_momentum_conserved_to_round_off(rng, scheme, switches):
    signal = {"cond_signal": switches[2]} if len(switches) > 2 else {}
    particles, options = _perturbed_box(rng, av_switch=switches[0], cond_switch=switches[1],
                                        **signal, **SCHEMES[scheme])
    sim = Simulation(particles, options)
    start = sim.conserved()
    for _ in range(40):
        sim.step()
    end = sim.conserved()
    scale = np.sum(particles.mass * np.linalg.norm(particles.v, axis=1))
    for axis in "xyz":
        assert abs(end[f"momentum_{axis}"] - start[f"momentum_{axis}"]) < 1e-13 * scale
    assert sim.steps == 40 and np.isfinite(end["energy"])


def test_angular_momentum_of_isolated_rotating_cloud(rng):
    """A uniform sphere in rigid rotation, open boundaries, 60 steps."""
    sides = cell_sides("fcc", 3, 1.0)
    x = fill_box("fcc", -6 * sides, 6 * sides, sides)
    x = x[np.linalg.norm(x, axis=1) < 5.5 * sides[0]]
    x += rng.normal(0, 0.05, x.shape)
    omega = 0.3
    v = np.stack([-omega * x[:, 1], omega * x[:, 0], np.zeros(len(x))], axis=1)
    particles = Particles.create(x, v, 1.0, 0.05, 1.0, eta=1.2)
    options = Options(ndim=3, kernel="M4", eta=1.2, av_switch="cullen-dehnen")
    sim = Simulation(particles, options)
    start = sim.conserved()["angular_momentum_z"]
    for _ in range(60):
        sim.step()
    end = sim.conserved()["angular_momentum_z"]
    assert abs(end - start) < 1e-13 * abs(start)
    assert np.max(np.linalg.norm(particles.x, axis=1)) > 5.6 * sides[0]  # it did evolve


def _energy_error(dt, steps, **changes):
    """Total energy error of a periodic 1D flow that steepens into shocks."""
    n = 200
    x = (np.arange(n) + 0.5) / n
    particles = Particles.create(x, 0.5 * np.sin(2 * np.pi * x), 1.0 / n, 1.0, 1.0, eta=1.2)
    settings = dict(ndim=1, kernel="M6", eta=1.2, boundary=("periodic", "open", "open"),
                    av_switch="morris-monaghan", alpha_u=1.0)
    settings.update(changes)
    sim = Simulation(particles, Options(**settings))
    e0 = sim.conserved()["energy"]
    for _ in range(steps):
        sim.step(dt)
    return abs(sim.conserved()["energy"] - e0) / e0


@pytest.mark.parametrize("changes", [
    {},
    {"formulation": "vanilla"},
    {"av_switch": "cullen-dehnen", "cond_switch": "price2008"},
    {"av_switch": "cullen-dehnen", "cond_switch": "price2008", "cond_signal": "linear"},
    {"cond_signal": "approach-linear", "reconstruction": "van-leer"},
    {"gradient": "matrix"},
    {"volume": "pressure", "volume_exponent": 0.5},
    {"gradient": "matrix", "volume": "pressure", "av_switch": "cullen-dehnen"},
    {"reconstruction": "van-leer", "gradient": "matrix"},
    {"av_switch": "entropy", "cond_switch": "price2008"},
    {"av_switch": "entropy-noise", "gradient": "matrix", "volume": "pressure"},
    {"av_switch": "rosswog2020", "cond_switch": "price2008", "alpha_min": 0.1},
])
def test_energy_error_falls_like_dt_squared(changes):
    """Dissipation conserves energy: what is left is the leapfrog's O(dt^2)."""
    t = 0.2
    errors = [_energy_error(t / steps, steps, **changes) for steps in (100, 200, 400)]
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert errors[0] > 1e-9  # measurable, not round-off
    for ratio in ratios:
        assert 3.2 < ratio < 4.8, (errors, ratios)


def test_uniform_gravity_accelerates_a_uniform_box_exactly(rng):
    """In a periodic uniform lattice the pressure forces cancel, so every
    particle falls with v_y = g t (the external acceleration of the core)."""
    particles, options = _perturbed_box(rng, ndim=2, amplitude=0.0)
    particles.v[:] = 0.0
    particles.u[:] = 1.0
    g = -0.5
    sim = Simulation(particles, options.with_(gravity=(0.0, g, 0.0)))
    for _ in range(20):
        sim.step(1e-3)
    np.testing.assert_allclose(particles.v[:, 1], g * sim.time, rtol=1e-10)
    assert np.max(np.abs(particles.v[:, 0])) < 1e-12
