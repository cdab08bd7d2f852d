"""Point masses (fortran/point_masses.f90): sinks on Kepler orbits, a test
mass in the point-mass and Paczynski-Wiita potentials, accretion, and the
errors a bad setting gives.  Gates are measured values (2026-12-17) with a
margin of 1.5; the time-step studies check the leapfrog's second order."""

import math

import numpy as np
import pytest

from sphbench import Options, Particles, PointMasses, Simulation
from sphbench.core import SphInputError
from sphbench.exact.orbits import kepler_period, pw_circular_period, pw_orbit

MARGIN = 1.5


def _binary(e=0.5, a=1.0, m1=0.5, m2=0.5):
    """Two point masses at apoapsis of a Kepler orbit, centre of mass at rest."""
    total = m1 + m2
    apo = a * (1 + e)
    speed = math.sqrt(total * (1 - e) / (a * (1 + e)))
    x = [[-m2 / total * apo, 0, 0], [m1 / total * apo, 0, 0]]
    v = [[0, -m2 / total * speed, 0], [0, m1 / total * speed, 0]]
    return PointMasses.create(x, v, [m1, m2])


def _periapsis_times_and_angles(times, positions):
    """Times of the minima of r (a parabola through the three nearest samples)
    and the polar angle there."""
    r = np.linalg.norm(positions, axis=1)
    angle = np.unwrap(np.arctan2(positions[:, 1], positions[:, 0]))
    minima = np.where((r[1:-1] < r[:-2]) & (r[1:-1] < r[2:]))[0] + 1
    out_t, out_angle = [], []
    for i in minima:
        fit = np.polyfit(times[i - 1:i + 2] - times[i], r[i - 1:i + 2], 2)
        t = times[i] - fit[1] / (2 * fit[0])
        out_t.append(t)
        out_angle.append(np.interp(t, times[i - 1:i + 2], angle[i - 1:i + 2]))
    return np.array(out_t), np.array(out_angle)


def _run(simulation, t_end, which=0, relative_to=None):
    times, positions = [], []

    def record(sim):
        x = sim.sinks.x[which] - (sim.sinks.x[relative_to] if relative_to is not None else 0.0)
        times.append(sim.time)
        positions.append(x.copy())
    simulation.run(t_end, callback=record)
    return np.array(times), np.array(positions)


def _binary_run(orbits, orbit_factor, symmetric_steps=0):
    options = Options(ndim=3, orbit_factor=orbit_factor, symmetric_steps=symmetric_steps)
    simulation = Simulation(Particles.empty(3), options, sinks=_binary())
    start = simulation.conserved()
    period = kepler_period(1.0, 1.0)
    times, positions = _run(simulation, orbits * period, which=1, relative_to=0)
    peri, _ = _periapsis_times_and_angles(times, positions)
    measured = np.polyfit(np.arange(len(peri)), peri, 1)[0]
    end = simulation.conserved()
    return {"period": measured / period - 1.0,
            "energy": (end["energy"] - start["energy"]) / abs(start["energy"]),
            "angular": (end["angular_momentum_z"] - start["angular_momentum_z"])
            / start["angular_momentum_z"],
            "momentum": max(abs(end[f"momentum_{k}"]) for k in "xyz"),
            "orbits": len(peri), "steps": simulation.steps}


def test_kepler_binary_over_100_orbits():
    """e = 0.5, equal masses, orbit_factor 0.02 (331 steps per orbit).
    Measured: period error -1.84e-4, energy -3.24e-4, angular momentum 3e-15."""
    result = _binary_run(100, 0.02)
    assert result["orbits"] == 100
    assert abs(result["period"]) < MARGIN * 1.84e-4
    assert abs(result["energy"]) < MARGIN * 3.24e-4
    assert abs(result["angular"]) < 1e-13
    assert result["momentum"] < 1e-15


@pytest.mark.nightly
def test_kepler_binary_over_1000_orbits():
    """Measured: period error -1.8e-4, energy -3.2e-3 (a drift linear in time:
    the variable step breaks the leapfrog's time symmetry), L 3e-14."""
    result = _binary_run(1000, 0.02)
    assert result["orbits"] == 1000
    assert abs(result["period"]) < MARGIN * 1.8e-4
    assert abs(result["energy"]) < MARGIN * 3.2e-3
    assert abs(result["angular"]) < 1e-12


def test_kepler_binary_errors_fall_with_the_step():
    """Halving orbit_factor: the energy error over 20 orbits falls more than
    fourfold (measured -6.5e-5 -> -8.1e-6).  (The period from 20 periapsis
    times is set by the parabola fit at 1e-5, not by the step.)"""
    coarse = _binary_run(20, 0.02)
    fine = _binary_run(20, 0.01)
    assert abs(fine["energy"]) < abs(coarse["energy"]) / 4


def test_symmetric_steps_stop_the_energy_drift():
    """Time-symmetric steps (Options.symmetric_steps, Hut, Makino & McMillan
    1995): over 20 orbits the binary's energy drifts by -6.5e-5 with the step
    of the start state and changes by 3.9e-10 with one iteration of
    dt = (tau(start) + tau(end)) / 2 (measured), in the same number of steps
    (6627); angular momentum stays at round-off either way."""
    plain = _binary_run(20, 0.02)
    symmetric = _binary_run(20, 0.02, symmetric_steps=1)
    assert abs(plain["energy"]) > 3e-5
    assert abs(symmetric["energy"]) < MARGIN * 3.9e-10
    assert abs(symmetric["angular"]) < 1e-13 and symmetric["momentum"] < 1e-15
    assert abs(symmetric["steps"] / plain["steps"] - 1) < 1e-3


def test_a_symmetric_step_is_a_plain_step_of_its_length():
    """The trial steps leave nothing behind: gas and sinks stepped with the
    symmetric step's dt are the same bits as a run that was given that dt."""
    rng = np.random.default_rng(3)
    x = rng.uniform(-1, 1, (400, 3))
    x = x[np.linalg.norm(x, axis=1) < 1]
    sinks = PointMasses.create([[0.0, 0.0, 1.5]], [[0.3, 0.0, 0.0]], [0.5], radius=[0.1])
    options = Options(ndim=3, self_gravity="tree", symmetric_steps=2)

    def simulation(options):
        gas = Particles.create(x, np.zeros_like(x), 1.0 / len(x), 0.05, 1.0, eta=1.2)
        return Simulation(gas, options, sinks=sinks.copy(), threads=1)
    symmetric = simulation(options)
    plain = simulation(options.with_(symmetric_steps=0))
    for _ in range(4):
        dt = symmetric._symmetric_dt(symmetric._landing(symmetric.dt_next, 1.0), 1.0)
        assert dt != symmetric.dt_next           # the iteration moved it
        symmetric.step(dt)
        plain.step(dt)
    for name in ("x", "v", "u", "h", "rho", "acc", "dudt", "potential"):
        assert np.array_equal(getattr(symmetric.particles, name),
                              getattr(plain.particles, name)), name
    assert np.array_equal(symmetric.sinks.x, plain.sinks.x)
    assert symmetric.dt_next == plain.dt_next


@pytest.mark.parametrize("value", [-1, 1.5, True, "1"])
def test_bad_symmetric_steps_is_an_error(value):
    with pytest.raises(SphInputError, match="symmetric_steps must be an integer >= 0"):
        Options(ndim=3, symmetric_steps=value).configure()


def _test_mass_run(rs, orbit_factor, radial_periods):
    """A point mass of 1e-12 between r = 1 and 2 about M = 1."""
    orbit = pw_orbit(1.0, 2.0, schwarzschild_radius=rs)
    sinks = PointMasses.create([[2.0, 0, 0]], [[0, orbit["angular_momentum"] / 2.0, 0]], [1e-12])
    options = Options(ndim=3, orbit_factor=orbit_factor, potential_mass=1.0,
                      external_potential="paczynski-wiita" if rs > 0 else "point-mass",
                      schwarzschild_radius=rs)
    simulation = Simulation(Particles.empty(3), options, sinks=sinks)
    start = simulation.conserved()
    times, positions = _run(simulation, radial_periods * orbit["radial_period"])
    peri, angle = _periapsis_times_and_angles(times, positions)
    end = simulation.conserved()
    return {"period": np.polyfit(np.arange(len(peri)), peri, 1)[0] / orbit["radial_period"] - 1,
            "precession": np.polyfit(np.arange(len(angle)), angle, 1)[0] - 2 * math.pi
            - orbit["precession"],
            "energy": (end["energy"] - start["energy"]) / abs(start["energy"]),
            "angular": (end["angular_momentum_z"] - start["angular_momentum_z"])
            / start["angular_momentum_z"]}


@pytest.mark.parametrize("rs,period,precession,energy", [
    (0.0, 4.62e-5, 2.96e-4, 1.87e-4),      # Kepler: no precession
    (0.1, 7.80e-5, 2.26e-4, 2.62e-4),      # Paczynski-Wiita: 0.58145 rad per orbit
])
def test_test_mass_orbit_period_and_periapsis_precession(rs, period, precession, energy):
    """100 radial periods at orbit_factor 0.02, against sphbench.exact.orbits."""
    result = _test_mass_run(rs, 0.02, 100)
    assert abs(result["period"]) < MARGIN * period
    assert abs(result["precession"]) < MARGIN * precession
    assert abs(result["energy"]) < MARGIN * energy
    assert abs(result["angular"]) < 1e-12      # a central force


def test_precession_error_is_second_order_in_the_step():
    """Measured: 2.26e-4 rad at orbit_factor 0.02, 5.65e-5 at 0.01 (ratio 4.0)."""
    coarse = _test_mass_run(0.1, 0.02, 30)
    fine = _test_mass_run(0.1, 0.01, 30)
    assert abs(coarse["precession"]) / abs(fine["precession"]) > 3.5


def _circular_run(orbit_factor, r=0.5, rs=0.1, periods=20):
    """A test mass started on the circular orbit at 5 r_s (ISCO at 3 r_s):
    the largest |r / r0 - 1| and the phase error after `periods` periods."""
    period = pw_circular_period(r, schwarzschild_radius=rs)
    sinks = PointMasses.create([[r, 0, 0]], [[0, 2 * math.pi * r / period, 0]], [1e-12])
    options = Options(ndim=3, external_potential="paczynski-wiita", schwarzschild_radius=rs,
                      orbit_factor=orbit_factor)
    simulation = Simulation(Particles.empty(3), options, sinks=sinks)
    _, positions = _run(simulation, periods * period)
    angle = np.unwrap(np.arctan2(positions[:, 1], positions[:, 0]))
    return (np.max(np.abs(np.linalg.norm(positions, axis=1) / r - 1)),
            abs(angle[-1] / (2 * math.pi * periods) - 1))


def test_circular_orbit_in_the_pseudo_newtonian_potential():
    """Period 2 pi sqrt(r (r - r_s)^2 / (G M)).  Measured at orbit_factor 0.01:
    radius within 1.56e-4 (the leapfrog's O(dt^2) eccentricity), phase error
    1.29e-4 after 20 periods; both fall fourfold at half the step."""
    radius, phase = _circular_run(0.01)
    assert radius < MARGIN * 1.56e-4
    assert phase < MARGIN * 1.29e-4
    radius_coarse, phase_coarse = _circular_run(0.02)
    assert radius_coarse / radius > 3.5 and phase_coarse / phase > 3.5


def test_accretion_conserves_mass_momentum_and_angular_momentum():
    """A rotating gas cloud (direct self-gravity, theta = 0) falling onto a
    sink with accretion radius 0.1: about half is accreted, and mass, momentum
    and angular momentum (orbital plus the sinks' spin) stay at their
    start to round-off."""
    rng = np.random.default_rng(4)
    n = 800
    x = rng.normal(size=(n, 3)) * 0.25
    v = np.cross([0.0, 0.0, 1.0], x) + rng.normal(size=(n, 3)) * 0.05
    particles = Particles.create(x, v, mass=0.1 / n, u=0.01, rho=1.0, eta=1.2)
    sinks = PointMasses.create([[0.02, 0, 0]], [[0, 0.05, 0]], [1.0], radius=0.1,
                               softening=0.05)
    options = Options(ndim=3, self_gravity="tree", opening_angle=0.0, av_switch="cullen-dehnen")
    simulation = Simulation(particles, options, sinks=sinks, threads=2)
    start = simulation.conserved()
    simulation.run(0.3)
    end = simulation.conserved()
    accreted = len(simulation.accretions)
    assert 200 < accreted < 600 and simulation.particles.n == n - accreted
    assert simulation.sinks.mass[0] == pytest.approx(1.0 + accreted * 0.1 / n, rel=1e-13)
    assert end["mass"] == pytest.approx(start["mass"], rel=1e-13)
    for key in ("momentum_x", "momentum_y", "momentum_z", "angular_momentum_x",
                "angular_momentum_y", "angular_momentum_z"):
        assert abs(end[key] - start[key]) < 1e-15, key
    # Each accreted particle is named once, by its index at the start.
    assert len({a for a, _, _ in simulation.accretions}) == accreted


def test_gas_and_sinks_give_the_same_bits_for_any_threads_and_memory_order():
    rng = np.random.default_rng(8)
    n = 300
    x = rng.normal(size=(n, 3)) * 0.3
    v = rng.normal(size=(n, 3)) * 0.1
    runs = []
    order = rng.permutation(n)
    for threads, permutation in ((1, np.arange(n)), (2, np.arange(n)), (2, order)):
        particles = Particles.create(x[permutation], v[permutation], mass=0.5 / n, u=0.05,
                                     rho=1.0, eta=1.2)
        sinks = PointMasses.create([[0.0, 0, 0], [0.5, 0, 0]], [[0, 0, 0], [0, 1.0, 0]],
                                   [1.0, 0.1], radius=[0.05, 0.02], softening=[0.02, 0.01])
        # pairs_per_thread = 0: 300 particles would otherwise run on one thread.
        options = Options(ndim=3, self_gravity="tree", opening_angle=0.5,
                          external_potential="point-mass", potential_mass=0.5,
                          potential_centre=(-2.0, 0.0, 0.0), pairs_per_thread=0.0)
        simulation = Simulation(particles, options, sinks=sinks, threads=threads)
        for _ in range(10):
            simulation.step()
        # Which particle each stored one is, whatever was accreted.
        identity = permutation[simulation.original_index]
        back = np.argsort(identity)
        p = simulation.particles
        runs.append((identity[back], p.x[back], p.v[back], p.u[back], sinks.x.copy(),
                     sinks.v.copy(), sinks.mass.copy(), sinks.spin.copy()))
    for run in runs[1:]:
        for a, b in zip(runs[0], run):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("sinks,text", [
    (dict(x=[[0, 0, 0], [0.05, 0, 0]], v=np.zeros((2, 3)), mass=[1, 1], radius=[0.1, 0.0]),
     "sink 2 lies inside the accretion radius of sink 1"),
    (dict(x=[[0, 0, 0]], v=[[0, 0, 0]], mass=[-1.0]), "sink 1: mass must be positive"),
    (dict(x=[[0, 0, 0]], v=[[0, 0, 0]], mass=[1.0], radius=[-0.1]),
     "accretion radius must be >= 0"),
    (dict(x=[[0, np.nan, 0]], v=[[0, 0, 0]], mass=[1.0]), "position or velocity is not finite"),
    (dict(x=[[0, 0, 0]], v=[[0, 0, 0]], mass=[1.0], softening=[-1.0]),
     "softening length must be >= 0"),
])
def test_bad_sinks_are_errors_naming_them(sinks, text):
    with pytest.raises(SphInputError, match=text):
        Simulation(Particles.empty(3), Options(ndim=3), sinks=PointMasses.create(**sinks))


def test_bad_potential_settings_are_errors():
    with pytest.raises(SphInputError, match="schwarzschild_radius > 0"):
        Options(ndim=3, external_potential="paczynski-wiita").configure()
    with pytest.raises(SphInputError, match="potential_mass must be positive"):
        Options(ndim=3, external_potential="point-mass", potential_mass=-1.0).configure()
    with pytest.raises(SphInputError, match="unknown external_potential"):
        Options(ndim=3, external_potential="hernquist").configure()
    with pytest.raises(SphInputError, match="within the Schwarzschild radius"):
        Simulation(Particles.empty(3), Options(ndim=3, external_potential="paczynski-wiita",
                                               schwarzschild_radius=1.0),
                   sinks=PointMasses.create([[0.5, 0, 0]], [[0, 0, 0]], [1.0]))
    with pytest.raises(SphInputError, match="at least one particle or sink"):
        Simulation(Particles.empty(3), Options(ndim=3))
