"""Self-gravity in the SPH core: the equations of motion with kernel softening
(Price & Monaghan 2007) are the gradient of the potential energy, the totals
are conserved, and the results do not depend on threads or memory order."""

import numpy as np
import pytest

from sphbench import Options, Particles, Simulation
from sphbench.core import SphInputError, gravity_field
from sphbench.ics.spheres import plummer_sphere

N = 400


def _cloud(u=0.0, seed=3):
    x = np.random.default_rng(seed).normal(size=(N, 3)) * 0.3
    return x, Particles.create(x, np.zeros((N, 3)), mass=1.0 / N, u=u, rho=1.0, eta=1.2)


def _options(**changes):
    base = Options(ndim=3, kernel="M4", eta=1.2, self_gravity="tree", opening_angle=0.0)
    return base.with_(**changes)


def _energy(x, options):
    """Potential energy of a cold cloud at positions x (h from the density)."""
    particles = Particles.create(x, np.zeros((N, 3)), mass=1.0 / N, u=0.0, rho=1.0, eta=1.2)
    return Simulation(particles, options).info.potential_energy


@pytest.mark.parametrize("softening", ["kernel", "fixed"])
def test_acceleration_is_minus_the_gradient_of_the_potential_energy(softening):
    """m_a a_a = -dW/dx_a by central differences, with h following the
    density (the zeta terms of Price & Monaghan 2007) for kernel softening.
    u = 0 and v = 0: no pressure, no viscosity; measured agreement 1.6e-7
    (kernel) and 1.2e-7 (fixed), the difference error of a step of 1e-6."""
    options = _options(softening=softening, softening_length=0.05)
    x, particles = _cloud()
    simulation = Simulation(particles, options)
    acc = particles.acc.copy()
    step = 1e-6
    differences, forces = [], []
    for a in (0, 5, 17, 123):
        for axis in range(3):
            up, down = x.copy(), x.copy()
            up[a, axis] += step
            down[a, axis] -= step
            differences.append(-(_energy(up, options) - _energy(down, options)) / (2 * step))
            forces.append(particles.mass[a] * acc[a, axis])
    error = np.max(np.abs(np.subtract(differences, forces))) / np.max(np.abs(forces))
    assert error < 1e-6
    if softening == "kernel":
        # Without the zeta terms the force is not the gradient (the test can fail).
        plain = gravity_field(particles.x, particles.mass, particles.h, opening_angle=0.0)
        index = [(a, k) for a in (0, 5, 17, 123) for k in range(3)]
        plain_forces = [particles.mass[a] * plain.acc[a, k] for a, k in index]
        plain_error = np.max(np.abs(np.subtract(differences, plain_forces))) / np.max(
            np.abs(forces))
        assert plain_error > 100 * error
    assert simulation.info.potential_energy < 0.0


@pytest.mark.parametrize("theta,energy,angular", [(0.0, 2.6e-4, 1e-17), (0.5, 2.6e-4, 5.1e-6)])
def test_totals_are_conserved_in_a_collapsing_cloud(theta, energy, angular):
    """A warm Plummer cloud (virial ratio about 0.2) contracting for 0.3 time
    units (10 steps): momentum to round-off for any opening angle (mutual
    multipole forces); angular momentum to round-off with direct sums and to
    the tree's force error otherwise; energy to the leapfrog's error, second
    order in the step (measured 2.6e-4 of |W| in 10 steps, 6.0e-5 with the
    Courant and force factors halved).  Gates: the measured values times 1.5."""
    n = 2000
    x = plummer_sphere(n, scale=0.5, truncation=4.0, seed=11)
    particles = Particles.create(x, np.zeros((n, 3)), mass=1.0 / n, u=0.05, rho=1.0, eta=1.2)
    options = _options(opening_angle=theta, av_switch="cullen-dehnen")
    simulation = Simulation(particles, options, threads=2)
    start = simulation.conserved()
    simulation.run(0.3)
    end = simulation.conserved()
    scale = abs(start["potential_energy"])
    assert abs(end["energy"] - start["energy"]) < 1.5 * energy * scale
    for axis in "xyz":
        assert abs(end[f"momentum_{axis}"]) < 1e-16
        assert abs(end[f"angular_momentum_{axis}"]) < 1.5 * angular
    assert end["potential_energy"] < start["potential_energy"]   # it contracts


def test_the_same_bits_for_any_thread_count_and_memory_order():
    x, particles = _cloud(u=0.1)
    options = _options(opening_angle=0.5, pairs_per_thread=0.0)   # every thread, any size
    runs = []
    order = np.random.default_rng(2).permutation(N)
    for threads, permutation in ((1, np.arange(N)), (2, np.arange(N)), (2, order)):
        p = Particles.create(x[permutation], np.zeros((N, 3)), mass=1.0 / N, u=0.1, rho=1.0,
                             eta=1.2)
        simulation = Simulation(p, options, threads=threads)
        for _ in range(5):
            simulation.step()
        back = np.argsort(permutation)
        runs.append((p.x[back], p.v[back], p.potential[back], simulation.info.potential_energy))
    for run in runs[1:]:
        for a, b in zip(runs[0], run):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("change,text", [
    ({"opening_angle": 1.0}, "opening_angle must be in"),
    ({"opening_angle": -0.5}, "opening_angle must be in"),
    ({"softening": "fixed", "softening_length": 0.0}, "softening_length > 0"),
    ({"softening_length": -1.0}, "softening_length must be >= 0"),
    ({"gravitational_constant": 0.0}, "gravitational_constant must be positive"),
    ({"ndim": 2}, "self_gravity needs ndim = 3"),
    ({"boundary": ("periodic", "open", "open")}, "open boundaries"),
    ({"volume": "pressure"}, "volume = mass"),
    ({"free_fall_factor": 0.0}, "free_fall_factor"),
    ({"self_gravity": "fmm"}, "unknown self_gravity"),
    ({"softening": "plummer"}, "unknown softening"),
])
def test_bad_settings_are_errors_naming_them(change, text):
    with pytest.raises(SphInputError, match=text):
        _options(**change).configure()


def test_relativistic_physics_refuses_gravity():
    with pytest.raises(SphInputError, match="does not support Newtonian gravity"):
        Options(ndim=3, physics="special-relativistic", self_gravity="tree").configure()


def test_velocity_signal_conducts_no_heat_at_rest():
    """cond_signal = velocity (|v_ab . e_ab|; PHANTOM's with self-gravity):
    particles at rest with a gradient of u, as in a star in hydrostatic
    equilibrium, exchange no heat; Price's (2008) pressure signal moves it."""
    x, _ = _cloud()
    u = 0.1 + np.sum(x**2, axis=1)
    rates = {}
    for signal in ("velocity", "price2008"):
        particles = Particles.create(x, np.zeros((N, 3)), mass=1.0 / N, u=u, rho=1.0, eta=1.2)
        Simulation(particles, _options(cond_signal=signal, opening_angle=0.5))
        rates[signal] = particles.dudt.copy()
    assert np.all(rates["velocity"] == 0.0)
    assert np.max(np.abs(rates["price2008"])) > 1e-3
