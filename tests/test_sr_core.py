"""The special-relativistic core (fortran/sr_*.f90): primitive recovery alone,
bad input, conservation, thread independence and the Newtonian limit.

Units c = 1; energies per baryon in m0 c^2.  The conserved variables of a
test state are computed here with numpy from the definitions
(S = gamma w v, epsilon = gamma w - P/N, w = 1 + u + P/n, n = N/gamma), not
by the core.
"""

import re

import numpy as np
import pytest

from sphbench.cases import load_case
from sphbench.core import (Options, Particles, Simulation, SphError, SphInputError,
                           max_threads, set_threads, sr_primitives)
from sphbench.problems import shock_tube, sr_shock_tube

SR = "special-relativistic"
EPS = np.finfo(float).eps


def conserved_from_primitives(v, u, rest_density, gamma):
    """(S, epsilon, N, P) of an ideal gas from v (n, ndim), u, n (numpy)."""
    lorentz = 1.0 / np.sqrt(1.0 - np.sum(v**2, axis=1))
    pressure = (gamma - 1.0) * rest_density * u
    enthalpy = 1.0 + u + pressure / rest_density
    density = lorentz * rest_density
    momentum = (lorentz * enthalpy)[:, None] * v
    energy = lorentz * enthalpy - pressure / density
    return momentum, energy, density, pressure, lorentz


def random_states(rng, n, ndim, max_lorentz=1e5):
    lorentz = 10.0 ** rng.uniform(0.0, np.log10(max_lorentz), n)
    speed = np.sqrt((1.0 - 1.0 / lorentz) * (1.0 + 1.0 / lorentz))
    direction = rng.normal(size=(n, ndim))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    v = speed[:, None] * direction
    u = 10.0 ** rng.uniform(-4.0, 3.0, n)
    rest_density = 10.0 ** rng.uniform(-3.0, 3.0, n)
    return v, u, rest_density, lorentz


# --- primitive recovery alone ------------------------------------------------

@pytest.mark.parametrize("gamma", [4.0 / 3.0, 5.0 / 3.0])
@pytest.mark.parametrize("ndim", [1, 3])
def test_recovery_of_random_states_up_to_lorentz_factor_1e5(rng, gamma, ndim):
    v, u, n, lorentz = random_states(rng, 20000, ndim)
    momentum, energy, density, pressure, _ = conserved_from_primitives(v, u, n, gamma)
    v_r, u_r, p_r, lorentz_r, iterations = sr_primitives(momentum, energy, density, gamma)

    # Forward error, bounded by the conditioning of the map (S, eps) -> P:
    # the information on u sits in eps - |S| ~ (1 + u)/(2 gamma), so the
    # rounding of the inputs is amplified by ~gamma^2 (1 + 1/u).  Measured
    # on these 20000 states (ndim 1 and 3, gamma 4/3 and 5/3) the largest
    # |dP/P| / (eps gamma^2 (1 + 1/u)) is 15.9 and |du/u| / (...) 8.8,
    # |d gamma/gamma| / (eps gamma^2) 7.4 and |dv| 6.8 eps; bounds x3.
    condition = EPS * lorentz**2 * (1.0 + 1.0 / u)
    assert np.max(np.abs(p_r / pressure - 1.0) / condition) < 50
    assert np.max(np.abs(u_r / u - 1.0) / condition) < 30
    assert np.max(np.abs(lorentz_r / lorentz - 1.0) / (EPS * lorentz**2)) < 25
    assert np.max(np.linalg.norm(v_r - v, axis=1)) < 20 * EPS
    # Below gamma = 10 (and u >= 1e-4): measured max |dP/P| 1.9e-10, bound x5.
    mild = lorentz < 10
    assert np.max(np.abs(p_r[mild] / pressure[mild] - 1.0)) < 1e-9
    # Newton with bisection safeguard: measured at most 48 iterations.
    assert iterations.max() <= 80
    assert np.all(np.isfinite(v_r)) and np.all(u_r > 0)


def test_recovery_of_cold_gas_gives_zero_pressure():
    # u = 0 exactly: epsilon^2 - S^2 = 1, the root is P = 0.
    v = np.array([[0.0], [0.5], [0.999]])
    momentum, energy, density, _, _ = conserved_from_primitives(v, np.zeros(3), np.ones(3), 5 / 3)
    v_r, u_r, p_r, _, _ = sr_primitives(momentum, energy, density, 5 / 3)
    assert np.all(p_r >= 0) and np.max(p_r) < 1e-12
    np.testing.assert_allclose(v_r[:, 0], v[:, 0], rtol=1e-12)


@pytest.mark.parametrize("what, change, text", [
    ("superluminal", lambda s, e, d: (s.__setitem__((1, 0), e[1] * 1.01), e, d)[1:],
     "particle 2 has epsilon^2 - S^2 < 1"),
    ("negative u", lambda s, e, d: (e.__setitem__(2, 0.999 * np.sqrt(1 + s[2, 0]**2)), e, d)[1:],
     "particle 3 has epsilon^2 - S^2 < 1"),
    ("zero N", lambda s, e, d: (d.__setitem__(0, 0.0), e, d)[1:],
     "particle 1 has a non-positive computing-frame density"),
    ("NaN", lambda s, e, d: (s.__setitem__((2, 0), np.nan), e, d)[1:],
     "particle 3 has a non-finite"),
])
def test_recovery_names_the_particle_without_a_physical_state(what, change, text):
    v = np.array([[0.1], [0.9], [-0.5]])
    momentum, energy, density, _, _ = conserved_from_primitives(v, np.full(3, 0.3),
                                                                np.ones(3), 5 / 3)
    energy, density = change(momentum, energy, density)
    with pytest.raises(SphError, match=re.escape(text)):
        sr_primitives(momentum, energy, density, 5 / 3)


# --- bad input of a simulation --------------------------------------------------

def _periodic_particles(n=64, speed=0.5, u=1.0):
    x = (np.arange(n) + 0.5) / n
    return Particles.create(x, np.full(n, speed), mass=1.0 / n, u=u, rho=1.0, eta=1.0)


PERIODIC = Options(ndim=1, kernel="M6", eta=1.0, gamma=4 / 3, physics=SR,
                   boundary=("periodic", "open", "open"))


@pytest.mark.parametrize("speed, text", [(1.0, "below the speed of light"),
                                         (-1.5, "below the speed of light"),
                                         (np.nan, "velocity is not finite")])
def test_velocity_at_or_above_light_speed_is_an_input_error(speed, text):
    particles = _periodic_particles()
    particles.v[5, 0] = speed
    with pytest.raises(SphInputError, match=f"particle 6: .*{text}"):
        Simulation(particles, PERIODIC)


def test_non_positive_baryon_number_and_density_are_input_errors():
    particles = _periodic_particles()
    particles.mass[3] = 0.0
    with pytest.raises(SphInputError, match="particle 4: .*mass must be positive"):
        Simulation(particles, PERIODIC)
    particles = _periodic_particles()
    particles.rho[7] = -1.0
    with pytest.raises(SphInputError, match="particle 8: .*density must be positive"):
        Simulation(particles, PERIODIC)
    particles = _periodic_particles()
    particles.u[2] = np.nan
    with pytest.raises(SphInputError, match="particle 3: .*internal energy"):
        Simulation(particles, PERIODIC)


@pytest.mark.parametrize("change, text", [
    ({"gradient": "matrix"}, "matrix gradients"),
    ({"volume": "pressure"}, "pressure volumes"),
    ({"reconstruction": "van-leer"}, "reconstruction"),
    ({"gravity": (0.1, 0.0, 0.0)}, "gravity"),
    ({"formulation": "vanilla"}, "formulation = variational"),
    ({"gamma": 2.5}, "gamma <= 2"),
    ({"physics": "post-newtonian"}, "unknown physics"),
    ({"sr_dissipation": "chow-monaghan"}, "unknown sr_dissipation 'chow-monaghan'"),
    ({"cond_signal": "linear"}, "cond_signal = linear, velocity or approach-linear needs physics = newtonian"),
    ({"cond_signal": "velocity"}, "cond_signal = linear, velocity or approach-linear needs physics = newtonian"),
    ({"cond_signal": "approach-linear"}, "cond_signal = linear, velocity or approach-linear needs physics = newtonian"),
])
def test_incompatible_options_are_rejected(change, text):
    with pytest.raises(SphInputError, match=text):
        PERIODIC.with_(**change).configure()


def test_jump_dissipation_needs_relativistic_physics():
    with pytest.raises(SphInputError, match="sr_dissipation = jump needs relativistic physics"):
        Options(sr_dissipation="jump").configure()


def test_newtonian_entry_points_refuse_a_relativistic_configuration():
    from sphbench.core import PointMasses, _api
    particles = _periodic_particles()
    PERIODIC.configure()
    no_sinks = PointMasses.none(particles.ndim).fortran_views()
    status, message = _api.derivatives(particles.n, 0, *particles.fortran_views(),
                                       *no_sinks)[-2:]
    assert status == 1 and b"relativistic entry points" in message


def test_a_state_without_solution_during_a_run_is_an_error_naming_the_particle():
    # Marti & Mueller's blast wave with conductivity: in the first steps at
    # the 1e5 pressure jump the explicit step leaves a particle with
    # epsilon^2 - S^2 < 1 (measured: particle 106 at step 9, resolution 200).
    # The run stops with that message; nothing non-finite is passed on.
    case = load_case("sr_blast_wave")
    params = case.with_overrides({"alpha_u": 1.0})
    particles, options = sr_shock_tube.setup(params, case.options(params, 1), 200)
    sim = Simulation(particles, options)
    failure = r"primitive recovery: particle \d+ has epsilon\^2 - S\^2 < 1"
    with pytest.raises(SphError, match=failure):
        sim.run(0.35)
    assert sim.steps < 50
    for name in ("x", "v", "u", "pressure", "momentum", "energy"):
        assert np.all(np.isfinite(getattr(particles, name))), name


def test_courant_step_of_a_uniform_flow_uses_the_relativistic_signal_speed():
    # Uniform gas at v = 0.9 in a periodic box: no pair approaches, so
    # v_sig = lambda = (v + c)/(1 + v c) with c^2 = Gamma (Gamma - 1) u / (1 + Gamma u),
    # and dt = C h / v_sig exactly (independent computation here).
    gamma, u, speed = 4 / 3, 1.0, 0.9
    particles = _periodic_particles(n=64, speed=speed, u=u)
    sim = Simulation(particles, PERIODIC.with_(gamma=gamma))
    c = np.sqrt(gamma * (gamma - 1) * u / (1 + gamma * u))
    np.testing.assert_allclose(particles.sound_speed, c, rtol=1e-13)
    lam = (speed + c) / (1 + speed * c)
    np.testing.assert_allclose(sim.info.dt_courant, PERIODIC.courant * particles.h.min() / lam,
                               rtol=1e-13)
    # The summed N of the uniform lattice is the lattice density 1 (to the
    # summation error of the kernel), and P = (Gamma - 1) (N / gamma) u.
    np.testing.assert_allclose(particles.rho, 1.0, rtol=1e-6)
    np.testing.assert_allclose(particles.pressure, (gamma - 1) * u * particles.rho
                               * np.sqrt(1 - speed**2), rtol=1e-13)


# --- conservation and threads ---------------------------------------------------

def _colliding_flows(n, threads=None, ndim=1, steps=300, **changes):
    """Periodic 1D (or 2D, mirror walls in y) gas with v_x = 0.9 sin(2 pi x):
    two ultra-relativistic shocks form, with dissipation, conductivity and the
    Morris & Monaghan switch (or the options in ``changes``) all active."""
    if ndim == 1:
        x = ((np.arange(n) + 0.5) / n)[:, None]
        boundary = ("periodic", "open", "open")
        upper = (1.0, 1.0, 1.0)
    else:
        ny = 16
        gx, gy = np.meshgrid((np.arange(n) + 0.5) / n, (np.arange(ny) + 0.5) / n, indexing="ij")
        x = np.column_stack([gx.ravel(), gy.ravel()])
        boundary = ("periodic", "mirror", "open")
        upper = (1.0, ny / n, 1.0)
    v = np.zeros_like(x)
    v[:, 0] = 0.9 * np.sin(2 * np.pi * x[:, 0])
    if ndim == 2:
        v[:, 1] = 0.1 * np.cos(2 * np.pi * x[:, 0])
    rho = 1.0 / np.sqrt(1.0 - np.sum(v**2, axis=1))
    particles = Particles.create(x, v, mass=1.0 / n**ndim, u=0.1, rho=rho, eta=1.2)
    options = Options(ndim=ndim, kernel="M6", eta=1.2, gamma=5 / 3, physics=SR,
                      boundary=boundary, upper=upper, av_switch="morris-monaghan",
                      alpha=1.0, alpha_u=1.0).with_(**changes)
    sim = Simulation(particles, options, threads=threads)
    for _ in range(steps):
        sim.step()
    return sim


@pytest.mark.parametrize("dissipation", ["pressure", "jump"])
def test_canonical_momentum_and_energy_are_conserved_to_round_off(dissipation):
    sim = _colliding_flows(200, sr_dissipation=dissipation)
    p = sim.particles
    # Measured after 300 steps (t = 0.22): gamma up to 2.24, alpha from 0.1
    # to 0.57 (the switch acted), u from 0.1 up to 0.60 (shock heating).
    assert p.lorentz_factor().max() > 2.0
    assert p.alpha.max() > 0.4 and p.alpha.min() < 0.2
    assert p.u.max() > 0.3
    before, after = sim.initial, sim.conserved()
    # Momentum starts at zero: relative to the total |S| (measured 2.1e-16).
    scale = np.sum(p.mass * np.abs(p.momentum[:, 0]))
    assert abs(after["momentum_x"] - before["momentum_x"]) < 1e-14 * scale
    # Energy: measured 0.0 relative change; bound 1e-14 (round-off of the sums).
    assert abs(after["energy"] / before["energy"] - 1.0) < 1e-14


SWITCHES = {"av_switch": "cullen-dehnen", "cond_switch": "price2008", "alpha_min": 0.05}


@pytest.mark.parametrize("changes", [{}, SWITCHES, {"sr_dissipation": "jump"}],
                         ids=["morris-monaghan", "cd-price", "jump"])
def test_one_and_two_threads_agree_bit_for_bit(changes):
    previous = max_threads()
    try:
        # pairs_per_thread = 0: both threads whatever the size.
        one = _colliding_flows(48, threads=1, ndim=2, steps=40, pairs_per_thread=0.0,
                               **changes).particles
        two = _colliding_flows(48, threads=2, ndim=2, steps=40, pairs_per_thread=0.0,
                               **changes).particles
    finally:
        set_threads(previous)
    for name in ("x", "v", "u", "rho", "h", "omega", "pressure", "acc", "dudt", "alpha",
                 "alpha_u", "momentum", "energy"):
        assert np.array_equal(getattr(one, name), getattr(two, name)), name


def test_cullen_dehnen_and_price_switches_steer_the_relativistic_dissipation():
    """Marti & Mueller's tube with both switches: alpha rises at the shock
    and stays at alpha_min in the undisturbed left state (the rarefaction
    head is at x = -0.25 at t = 0.35), alpha_u vanishes where u is uniform and
    is on at the contact; epsilon stays conserved to round-off.  Measured at
    resolution 400: alpha = 0.05 and alpha_u <= 4.8e-5 at x < -0.35, alpha
    0.36 at the shock (x = 0.29) and up to 1.0 in the cold gas ahead of it
    (c = 1e-3 there: any compression saturates Cullen & Dehnen's alpha_loc,
    and h |lap u| / sqrt(u) Price's source), alpha_u 0.5 at the contact;
    L1(n) 0.091 at 800 against 0.107 with constant alpha = 1."""
    case = load_case("sr_shock_tube_1")
    params = case.with_overrides(SWITCHES)
    particles, options = sr_shock_tube.setup(params, case.options(params, 1), 400)
    sim = Simulation(particles, options, threads=1)
    sim.run(params["t_end"])
    p = sim.particles
    x, gas = p.x[:, 0], p.gas
    left = gas & (x < -0.35)
    assert np.all(p.alpha[left] < 0.05 + 1e-9)
    assert p.alpha_u[left].max() < 1e-3
    shock = gas & (np.abs(x - 0.29) < 0.01)
    assert p.alpha[shock].max() > 0.3
    contact = gas & (np.abs(x - 0.25) < 0.01)
    assert p.alpha_u[contact].max() > 0.3
    before, after = sim.initial, sim.conserved()
    assert abs(after["energy"] / before["energy"] - 1.0) < 1e-13


# --- the Newtonian limit ---------------------------------------------------------

def _scaled_sod(scale, physics="newtonian", resolution=320):
    """The catalogue's Sod with pressures scaled by scale^2 (velocities ~ scale,
    u ~ scale^2) and time by 1/scale: the same flow in Newtonian physics.  With
    the textbook dissipation the relativistic core has (no reconstruction,
    Price's conductivity at alpha_u = 1), not the case's shock scheme."""
    case = load_case("sod")
    params = dict(case.parameters, left=[1.0, 0.0, scale**2], right=[0.125, 0.0, 0.1 * scale**2],
                  t_end=0.2 / scale, reconstruction="none", cond_signal="price2008", alpha_u=1.0)
    options = case.options(params, 1).with_(physics=physics)
    particles, options = shock_tube.setup(params, options, resolution)
    return particles, options, params


def _replay(scale, courant_factor=1.0):
    """Newtonian and SR runs of the scaled Sod with the same time steps."""
    pn, on, params = _scaled_sod(scale)
    ps, os_, _ = _scaled_sod(scale, SR)
    newton, sr = Simulation(pn, on), Simulation(ps, os_)
    t_end = params["t_end"]
    while newton.time < t_end * (1 - 1e-14):
        dt = min(courant_factor * newton.dt_next, t_end - newton.time)
        newton._activate()
        newton.step(dt)
        sr._activate()
        sr.step(dt)
    return newton, sr


def _rate_difference(scale):
    """Relative difference of dS/dt and dv/dt for the same moving state (the
    Newtonian Sod at its end), and of deps/dt and d(u + v^2/2)/dt."""
    pn, on, params = _scaled_sod(scale)
    Simulation(pn, on).run(params["t_end"])

    def copy():
        return Particles.create(pn.x.copy(), pn.v.copy(), pn.mass.copy(), pn.u.copy(),
                                pn.rho.copy(), h=pn.h.copy(), frozen=pn.frozen.copy())
    # Both rates from the final state itself (the stored ones belong to the
    # leapfrog's predicted state).
    pn = Simulation(copy(), on).particles
    copy = Simulation(copy(), on.with_(physics=SR)).particles
    gas = pn.gas
    acc_diff = np.max(np.abs(copy.acc[gas, 0] - pn.acc[gas, 0])) / np.max(np.abs(pn.acc[gas, 0]))
    energy_rate = pn.dudt + pn.v[:, 0] * pn.acc[:, 0]
    energy_diff = (np.max(np.abs(copy.dudt[gas] - energy_rate[gas]))
                   / np.max(np.abs(energy_rate[gas])))
    return acc_diff, energy_diff


def test_rates_reduce_to_the_newtonian_ones_with_order_v_squared_corrections():
    small = _rate_difference(1e-3)
    large = _rate_difference(4e-3)
    # Measured at scale 1e-3: 1.24e-6 (momentum), 7.8e-7 (energy); margin x2.
    assert small[0] < 2.5e-6 and small[1] < 1.6e-6
    # O(v^2): four times the velocity gives 16 times the difference
    # (measured 16.0 and 16.0); the bounds exclude O(v) (4) and O(v^3) (64).
    for s, l in zip(small, large):
        assert 12 < l / s < 20


def test_sod_at_v_1e_3_reproduces_the_newtonian_run():
    newton, sr = _replay(1e-3)
    pn, ps = newton.particles, sr.particles
    gas = pn.gas
    scale = 1e-3
    dv = np.max(np.abs(ps.v[gas, 0] - pn.v[gas, 0])) / scale
    drho = np.max(np.abs(ps.rho[gas] - pn.rho[gas]))
    # Measured 4.1e-4 (v / scale) and 3.1e-4 (rho, of 1); margin x1.5.  This is
    # the difference of the time integrations (u leapfrogged in one, the
    # canonical energy in the other), O(dt^2): see the next test.
    assert dv < 6e-4 and drho < 5e-4
    # The relativistic run meets the exact Newtonian Sod as well as the
    # Newtonian run does (L1 of rho within 1 %; measured 0.15 %).
    exact = shock_tube.exact_profiles(
        dict(left=[1.0, 0.0, scale**2], right=[0.125, 0.0, 0.1 * scale**2], x0=0.0),
        newton.options.gamma, pn.x[gas, 0], newton.time)
    l1_n = np.mean(np.abs(pn.rho[gas] - exact["rho"]))
    exact_s = shock_tube.exact_profiles(
        dict(left=[1.0, 0.0, scale**2], right=[0.125, 0.0, 0.1 * scale**2], x0=0.0),
        newton.options.gamma, ps.x[gas, 0], sr.time)
    l1_s = np.mean(np.abs(ps.rho[gas] - exact_s["rho"]))
    assert abs(l1_s / l1_n - 1.0) < 0.01


def test_the_remaining_difference_is_of_the_time_integration():
    # Half the time step: the difference falls by ~4 (measured 3.6), so it is
    # O(dt^2) and not a difference of the spatial equations.
    full = _replay(1e-3)
    half = _replay(1e-3, courant_factor=0.5)
    diffs = []
    for newton, sr in (full, half):
        gas = newton.particles.gas
        diffs.append(np.max(np.abs(sr.particles.v[gas, 0] - newton.particles.v[gas, 0])))
    assert 2.8 < diffs[0] / diffs[1] < 5.0
