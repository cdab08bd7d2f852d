"""General-relativistic SPH on a fixed metric (physics = general-relativistic;
fortran/gr_primitives.f90 and the GR branches of fortran/sr_step.f90):
primitive recovery against the conversion it inverts and against the SR
recovery in flat space, the SR core reproduced by the Minkowski metric, the
symplectic step's conservation, bitwise identity for any thread count and
memory order, the accretion boundary's bookkeeping, sphcore bit for bit
with Python and across a restart, and bad input as a clear error."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sphbench.cases import load_case
from sphbench.core import (Options, Particles, SphError, SphInputError, Simulation, gr_conserved,
                           gr_primitives, gr_primitives_at_entropy, metric_values,
                           sr_primitives)
from sphbench.problems import geodesic, family
from sphbench.runner import gate_results, run_case, setup_problem

GAMMA = 5.0 / 3.0
#: |sum nu epsilon| drift with the entropy variable (the integrator's error, not
#: round-off): measured 9.5e-10 on the cold ring's 20 steps and 1.1e-6 on Bondi
#: to t = 1 (6 steps; 0 with epsilon), with a factor 10 of margin.
ENTROPY_RING_ENERGY_DRIFT = 1e-8
ENTROPY_BONDI_ENERGY_DRIFT = 1e-5


def _random_states(seed: int, n: int, metric: str, spin: float):
    """Positions outside the horizon, velocities timelike there, u over 6 decades."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 3))
    x *= (rng.uniform(2.5, 30.0, n) / np.linalg.norm(x, axis=1))[:, None]
    u = 10.0 ** rng.uniform(-4, 2, n)
    density = 10.0 ** rng.uniform(-3, 3, n)
    v = np.zeros((n, 3))
    for k in range(n):
        # Shrink a random direction until it is timelike in the metric.
        trial = rng.normal(size=3) * rng.uniform(0.0, 0.9)
        while True:
            try:
                gr_conserved([x[k]], [trial], u[k], density[k], GAMMA, metric, 1.0, spin)
                break
            except SphError:
                trial *= 0.8
        v[k] = trial
    return x, v, u, density


@pytest.mark.parametrize("metric,spin", [("schwarzschild", 0.0), ("kerr", 0.9), ("kerr", -0.99)])
def test_recovery_inverts_the_conversion(metric, spin):
    x, v, u, density = _random_states(3, 200, metric, spin)
    momentum, energy, theta = gr_conserved(x, v, u, density, GAMMA, metric, 1.0, spin)
    v_back, u_back, pressure, theta_back, iterations = gr_primitives(
        x, momentum, energy, density, GAMMA, metric, 1.0, spin)
    np.testing.assert_allclose(v_back, v, rtol=0, atol=1e-9)
    np.testing.assert_allclose(u_back, u, rtol=1e-8)
    np.testing.assert_allclose(theta_back, theta, rtol=1e-10)
    np.testing.assert_allclose(pressure, (GAMMA - 1.0) * density / theta * u, rtol=1e-8)
    assert iterations.max() < 60


@pytest.mark.parametrize("metric,spin", [("schwarzschild", 0.0), ("kerr", 0.9), ("kerr", -0.99)])
def test_recovery_at_the_entropy_inverts_the_conversion(metric, spin):
    """gr_recover_entropy (the state the accretion boundary leaves): from S_i,
    K = P / n^Gamma and N* of the conversion, from a first guess Theta = 1, back
    to v, u, Theta and epsilon on 200 random hot and fast states."""
    x, v, u, density = _random_states(4, 200, metric, spin)
    momentum, energy, theta = gr_conserved(x, v, u, density, GAMMA, metric, 1.0, spin)
    entropy = (GAMMA - 1.0) * u / (density / theta) ** (GAMMA - 1.0)
    v_back, u_back, pressure, theta_back, energy_back = gr_primitives_at_entropy(
        x, momentum, entropy, density, GAMMA, metric, 1.0, spin)
    np.testing.assert_allclose(v_back, v, rtol=0, atol=1e-12)
    np.testing.assert_allclose(u_back, u, rtol=1e-12)
    np.testing.assert_allclose(theta_back, theta, rtol=1e-13)
    np.testing.assert_allclose(energy_back, energy, rtol=1e-13)
    np.testing.assert_allclose(pressure, entropy * (density / theta) ** GAMMA, rtol=1e-12)


def test_flat_recovery_is_the_sr_recovery():
    rng = np.random.default_rng(5)
    n = 300
    x = rng.normal(size=(n, 3))
    v = rng.normal(size=(n, 3))
    v *= (rng.uniform(0, 0.9999, n) / np.linalg.norm(v, axis=1))[:, None]
    u = 10.0 ** rng.uniform(-5, 3, n)
    density = 10.0 ** rng.uniform(-2, 2, n)
    momentum, energy, theta = gr_conserved(x, v, u, density, GAMMA, "minkowski")
    gr = gr_primitives(x, momentum, energy, density, GAMMA, "minkowski")
    sr = sr_primitives(momentum, energy, density, GAMMA)
    for got, expected, tolerance in zip(gr[:4], sr[:4], (1e-12, 1e-9, 1e-9, 1e-12)):
        np.testing.assert_allclose(got, expected, rtol=tolerance, atol=1e-14)
    np.testing.assert_allclose(theta, 1.0 / np.sqrt(1.0 - np.sum(v**2, axis=1)), rtol=1e-12)


#: The SR catalogue's cases at their default resolutions, as the GR core with
#: the Minkowski metric runs them; the shock tube also with the Cullen & Dehnen
#: and Price switches (the sine advection has Morris & Monaghan's).
SR_CASES = {
    "sr_shock_tube_1": {}, "sr_blast_wave": {}, "sr_wall_shock": {}, "sr_sine_advection": {},
    "sr_shock_tube_1-switches": {"av_switch": "cullen-dehnen", "cond_switch": "price2008",
                                 "alpha_min": 0.05},
}


@pytest.mark.parametrize("name", list(SR_CASES))
def test_minkowski_reproduces_the_sr_core_and_its_gates(name):
    """Same set-up, physics = special- vs general-relativistic: after three steps
    the canonical momenta agree to a few ulp, and at t_end to round-off as the
    SR core defines it, its own response to a one-ulp change of every u
    (measured: GR - SR 1.9e-13, 1.7e-13, 3.0e-13, 1.3e-12 of max |S| against
    2.4e-13, 1.5e-13, 0, 2.0e-12; with the Cullen & Dehnen and Price switches,
    whose thresholds turn ulps into 1e-6, 9.1e-7 against 9.1e-7), in the same
    number of steps; the GR run passes the case's gates."""
    changes = SR_CASES[name]
    case = load_case(name.removesuffix("-switches"))
    dim = min(case.dims)
    results = {}
    for label, physics in (("sr", "special-relativistic"), ("gr", "general-relativistic"),
                           ("sr-ulp", "special-relativistic")):
        params = case.with_overrides({"physics": physics, **changes})
        options = case.options(params, dim)
        particles, options, _ = setup_problem(family(case.family), params, options,
                                              case.default_resolution(dim))
        assert options.physics == physics
        if label == "sr-ulp":
            particles.u[:] = np.nextafter(particles.u, np.inf)
        sim = Simulation(particles, options)
        for _ in range(3):
            sim.step()
        early = sim.particles.momentum.copy()
        sim.run(params["t_end"])
        results[label] = (sim, early, family(case.family).analyze(sim, params))
    (sr, sr_early, sr_metrics), (gr, gr_early, metrics) = results["sr"], results["gr"]
    scale = np.abs(sr.particles.momentum).max()
    sensitivity = max(np.abs(results["sr-ulp"][0].particles.momentum
                             - sr.particles.momentum).max(), 1e-13 * scale)
    assert gr.steps == sr.steps
    assert np.abs(gr_early - sr_early).max() <= 1e-14 * np.abs(sr_early).max()
    assert np.abs(gr.particles.momentum - sr.particles.momentum).max() <= 10.0 * sensitivity
    if changes:   # the switches acted, as they do in SR
        assert np.ptp(gr.particles.alpha[gr.particles.gas]) > 0.1
    else:         # the case as catalogued: its gates hold, its metrics are the SR ones
        assert np.abs(gr.particles.x - sr.particles.x).max() < 1e-12
        gates = gate_results(case, dim, metrics, {})
        checked = [g for g in gates if not g["metric"].startswith("conservation_")]
        assert checked and all(g["passed"] for g in checked), checked
        for key, value in sr_metrics.items():
            assert metrics[key] == pytest.approx(value, rel=1e-9), key


def _gas_ball(n_side: int = 6, radius: float = 20.0):
    """A small warm ball of gas on a circular orbit about a Schwarzschild hole."""
    spacing = 0.25
    grid = (np.arange(n_side) - 0.5 * (n_side - 1)) * spacing
    offsets = np.stack(np.meshgrid(grid, grid, grid, indexing="ij"), axis=-1).reshape(-1, 3)
    x = offsets + np.array([radius, 0.0, 0.0])
    omega = 1.0 / radius**1.5
    v = omega * np.stack([-x[:, 1], x[:, 0], np.zeros(len(x))], axis=1)
    particles = Particles.create(x, v, mass=1e-3 * spacing**3, u=1e-3, rho=1e-3,
                                 h=1.3 * spacing)
    options = Options(ndim=3, physics="general-relativistic", metric="schwarzschild",
                      kernel="M6", eta=1.0, pairs_per_thread=0.0)
    return particles, options


def _runs_by_threads_and_order(particles, options, steps: int) -> dict:
    """The same run on 1 and 2 threads and on 2 threads in reversed memory order,
    each as (simulation, order): stored particle i is particle order[i], and
    order is its own inverse."""
    runs = {}
    identity, reverse = np.arange(particles.n), np.arange(particles.n)[::-1]
    for label, threads, order in (("1", 1, identity), ("2", 2, identity),
                                  ("reversed", 2, reverse)):
        sim = Simulation(particles.reordered(order), options, threads=threads)
        for _ in range(steps):
            sim.step()
        runs[label] = (sim, order)
    return runs


def _assert_same_bits(runs: dict, names) -> None:
    sim = runs["1"][0]
    for label in ("2", "reversed"):
        other, back = runs[label]
        for name in names:
            assert np.array_equal(getattr(other.particles, name)[back],
                                  getattr(sim.particles, name)), (label, name)


def test_gas_in_curved_space_conserves_energy_and_is_thread_and_order_independent():
    particles, options = _gas_ball()
    runs = _runs_by_threads_and_order(particles, options, 40)
    sim = runs["1"][0]
    first = sim.initial
    # sum nu epsilon: the pair terms are antisymmetric and the metric is static.
    assert abs(sim.conserved()["energy"] - first["energy"]) < 1e-14 * abs(first["energy"])
    assert sim.time > 10.0 and np.abs(sim.particles.u - 1e-3).max() > 1e-7   # gas did act
    _assert_same_bits(runs, ("x", "v", "momentum", "energy", "u", "rho", "h", "acc"))


def test_gas_in_flat_space_conserves_momentum_and_in_curved_space_angular_momentum():
    """In the Minkowski metric the pair terms alone act: sum nu S is conserved to
    round-off.  About the hole the pair forces are central and the metric's
    source keeps U_phi of each particle, so sum nu (x S_y - y S_x) changes only
    by the step's error, at second order (measured to t = 5: 6.4e-10, 1.7e-10
    of itself at courant 0.3, 0.15)."""
    particles, options = _gas_ball()
    flat = Simulation(particles.reordered(np.arange(particles.n)), options.with_(
        metric="minkowski"))
    for _ in range(40):
        flat.step()
    start, end = flat.initial, flat.conserved()
    scale = np.sum(flat.particles.mass * np.linalg.norm(flat.particles.momentum, axis=1))
    for axis in "xyz":
        assert abs(end[f"momentum_{axis}"] - start[f"momentum_{axis}"]) < 1e-14 * scale
    drifts = []
    for courant in (0.3, 0.15):
        curved = Simulation(particles.reordered(np.arange(particles.n)),
                            options.with_(courant=courant))
        curved.run(5.0)
        drifts.append(abs(curved.conserved()["angular_momentum_z"]
                          / curved.initial["angular_momentum_z"] - 1.0))
    assert drifts[0] < 7.7e-10   # measured 6.4e-10, +20 %
    assert drifts[0] / drifts[1] == pytest.approx(4.0, rel=0.25)


def _geodesic_simulation(name: str, resolution: int, threads=None):
    case = load_case(name)
    particles, options = geodesic.setup(case.parameters, case.options(case.parameters, 3),
                                        resolution)
    return Simulation(particles, options.with_(pairs_per_thread=0.0), threads=threads)


def test_test_particles_are_thread_and_order_independent_and_interleave():
    """Two simulations stepped in turn in one process give the bits each gives
    alone (nothing of a step is kept in the core between calls)."""
    alone = _geodesic_simulation("geodesic_plunge", 50, threads=1)
    for _ in range(600):
        alone.step()
    assert alone.absorbed_indices == [0]
    a = _geodesic_simulation("geodesic_plunge", 50, threads=2)
    b = _geodesic_simulation("geodesic_kerr", 50, threads=2)
    for _ in range(600):
        a.step()
        b.step()
    for name in ("x", "v", "momentum", "energy"):
        assert np.array_equal(getattr(a.particles, name), getattr(alone.particles, name)), name
    assert a.time == alone.time and a.absorbed == alone.absorbed


def test_absorbed_particles_keep_the_totals():
    """The particle that falls through the horizon leaves the run but its
    baryon number, energy and angular momentum stay in the totals: mass and
    angular momentum exactly, the energy to the step's error of the plunge
    (measured 9.5e-6, 2.3e-6, 5.8e-7 at resolutions 50, 100, 200)."""
    sim = _geodesic_simulation("geodesic_plunge", 200)
    before = sim.conserved()
    while not sim.absorbed_indices:
        sim.step()
    after = sim.conserved()
    assert sim.particles.n == 2 and sim.absorbed["mass"] == 1.0
    assert after["mass"] == before["mass"]
    assert after["energy"] == pytest.approx(before["energy"], rel=1e-6)
    assert after["angular_momentum_z"] == pytest.approx(before["angular_momentum_z"], rel=1e-13)
    result = run_case(load_case("geodesic_plunge"), 3, resolution=50,
                      overrides={"t_end": 60.0})
    assert result["conservation"]["mass_relative"] == 0.0
    assert "momentum_x" not in result["conservation"]   # the metric exerts a net force


def test_circular_orbit_keeps_its_radius_to_second_order():
    """The symplectic step: a circular orbit's radius error is O(dt^2) and does
    not grow over the orbits (bounded, not secular)."""
    spreads = []
    for resolution in (200, 400):
        sim = _geodesic_simulation("geodesic_schwarzschild", resolution)
        radii = []
        sim.run(1000.0, callback=lambda s: radii.append(np.linalg.norm(s.particles.x[0])))
        radii = np.array(radii)
        spreads.append(np.abs(radii - 10.0).max())
        half = len(radii) // 2
        assert np.abs(radii[half:] - 10.0).max() < 1.5 * np.abs(radii[:half] - 10.0).max()
    assert spreads[0] / spreads[1] == pytest.approx(4.0, rel=0.1)


@pytest.mark.parametrize("change,text", [
    (dict(metric="kerr", black_hole_spin=1.2), "black_hole_spin"),
    (dict(metric="schwarzschild", black_hole_spin=0.5), "no spin"),
    (dict(metric="schwarzschild", ndim=2), "needs ndim = 3"),
    (dict(metric="schwarzschild", black_hole_mass=0.0), "black_hole_mass must be positive"),
    (dict(metric="schwarzschild", boundary=("periodic",) * 3), "open boundaries"),
    (dict(physics="special-relativistic", metric="kerr"), "need physics = general-relativistic"),
    (dict(physics="special-relativistic", test_particles=True), "need physics = general"),
    (dict(physics="special-relativistic", accretion_radius=1.0), "accretion_radius needs"),
    (dict(accretion_radius=-1.0), "accretion_radius must be >= 0"),
    (dict(metric="wormhole"), "unknown metric"),
    (dict(metric="kerr", frame_velocity=(0.5, 0.0, 0.0)), "frame_velocity needs metric = moving"),
    (dict(metric="moving-frame", frame_velocity=(0.8, 0.7, 0.0)), "frame_velocity must have"),
])
def test_bad_gr_options_are_errors_naming_them(change, text):
    settings = dict(ndim=3, physics="general-relativistic")
    settings.update(change)
    with pytest.raises(SphInputError, match=text):
        Options(**settings).configure()


@pytest.mark.parametrize("edit,text", [
    (lambda x, v, u: v.__setitem__(0, [0.0, 1.5, 0.0]), "not timelike"),
    (lambda x, v, u: u.__setitem__(0, 1.0), "test particles are dust and need u = 0"),
    (lambda x, v, u: x.__setitem__(0, [np.nan, 0.0, 0.0]), "particle 1"),
])
def test_bad_test_particles_are_named(edit, text):
    x = np.array([[10.0, 0.0, 0.0], [12.0, 0.0, 0.0]])
    v = np.zeros((2, 3))
    u = np.zeros(2)
    edit(x, v, u)
    particles = Particles.create(x, v, mass=1.0, u=u, rho=1.0, h=1.0)
    options = Options(ndim=3, physics="general-relativistic", metric="schwarzschild",
                      test_particles=True)
    with pytest.raises(SphInputError, match=text):
        Simulation(particles, options)


def _export_gr(tmp_path, t_end: float, case: str = "geodesic_plunge", resolution: int = 100,
               **extra):
    from test_sphcore_sr import export
    return export(tmp_path, case, resolution, t_end, relativity="general-relativistic", **extra)


def test_sphcore_runs_the_plunge_as_python_does_and_restarts_bit_for_bit(tmp_path):
    """sphcore with physics = 'general-relativistic', test particles and the
    accretion radius: the particle data of every output and the absorbed totals
    are Python's bits; a restart after the absorption continues bit for bit."""
    import h5py
    from sphbench.ic_export import set_up
    from sphbench.snapshot import read_snapshot
    from test_sphcore import SPHCORE, run_sphcore
    from test_sphcore_sr import assert_same_state, check, state, with_entries
    if SPHCORE is None:
        pytest.skip("sphcore is not built")
    interval, t_end = 20.0, 100.0
    params = _export_gr(tmp_path, t_end, snapshot_interval=interval, log_every=0)
    check(run_sphcore(params, threads=2))

    ic = set_up("geodesic_plunge", None, 100, {"t_end": t_end})
    sim = Simulation(ic.particles, ic.options, threads=1)
    states = {}
    sim.run(t_end, stop_times=tuple(k * interval for k in range(1, 5)),
            callback=lambda s: states.__setitem__(s.time, (s.particles.x.copy(),
                                                           s.particles.momentum.copy())))
    assert sim.absorbed_indices == [0]
    for number in range(1, 6):
        data = read_snapshot(tmp_path / f"snapshot_{number:04d}.hdf5")
        x, momentum = states[number * interval]
        assert np.array_equal(data["Coordinates"], x)
        assert np.array_equal(data["CanonicalMomentum"], momentum)
    with h5py.File(tmp_path / "ic_final.hdf5", "r") as f:
        absorbed = f["RestartData"].attrs["AbsorbedTotals"]
        assert f["Parameters"].attrs["metric"] == b"schwarzschild"
    assert absorbed[0] == sim.absorbed["mass"] and absorbed[1] == sim.absorbed["energy"]

    # Stopped at t = 60 (after the absorption at t ~ 40) and continued.
    check(run_sphcore(with_entries(params, tmp_path / "b.nml", output_file="b_final.hdf5",
                                   snapshot_prefix="b", t_end=60.0)))
    check(run_sphcore(with_entries(params, tmp_path / "c.nml", ic_file="b_final.hdf5",
                                   output_file="c_final.hdf5", snapshot_prefix="c",
                                   restart=True)))
    assert_same_state(state(tmp_path / "c_final.hdf5"), state(tmp_path / "ic_final.hdf5"))
    with h5py.File(tmp_path / "c_final.hdf5", "r") as f:
        assert np.array_equal(f["RestartData"].attrs["AbsorbedTotals"], absorbed)


def test_moving_frame_energy_is_the_lab_energy_minus_v_times_momentum():
    """In coordinates x' = x - V t the canonical energy is epsilon' = epsilon - V S_x
    (p'_0 = p_0 + V p_x), and S_x is the lab's.  The lab frame's static walls do no
    work, so sum nu epsilon' changes by exactly -V times the change of sum nu S_x
    (the walls' push): the moving-frame run is the lab's physics to round-off in
    its totals, however its dissipation differs."""
    result = run_case(load_case("sr_shock_tube_moving"), 1, resolution=200,
                      overrides={"t_end": 0.1})
    sim = result["simulation"]
    start, end = sim.initial, sim.conserved()
    change_e = end["energy"] - start["energy"]
    change_p = end["momentum_x"] - start["momentum_x"]
    assert abs(change_p) > 0.05   # the walls pushed
    assert change_e == pytest.approx(-0.5 * change_p, rel=1e-11)
    assert sim.options.metric == "moving-frame" and sim.options.frame_velocity[0] == 0.5


def test_coordinate_speeds_beyond_light_are_refused():
    """Coordinates moving at -0.5 c give the shocked gas dx'/dt > 1, which the
    SR-form dissipation cannot take: a clear error, not a collapse."""
    with pytest.raises(SphError, match="coordinate speed"):
        run_case(load_case("sr_shock_tube_moving"), 1, resolution=200,
                 overrides={"frame_velocity": -0.5})


def test_sphcore_runs_the_moving_frame_tube_as_python_does(tmp_path):
    from sphbench.ic_export import set_up
    from sphbench.snapshot import read_snapshot
    from test_sphcore import SPHCORE, run_sphcore
    from test_sphcore_sr import check
    if SPHCORE is None:
        pytest.skip("sphcore is not built")
    params = _export_gr(tmp_path, 0.1, case="sr_shock_tube_moving", resolution=200,
                        log_every=0)
    assert "frame_velocity = 0.5, 0.0, 0.0" in params.read_text()
    check(run_sphcore(params, threads=2))
    ic = set_up("sr_shock_tube_moving", None, 200, {"t_end": 0.1})
    sim = Simulation(ic.particles, ic.options, threads=1)
    sim.run(0.1)
    final = read_snapshot(tmp_path / "ic_final.hdf5")
    assert final["Parameters"]["metric"] == b"moving-frame"
    for name, values in (("Coordinates", sim.particles.x), ("CanonicalMomentum",
                                                            sim.particles.momentum),
                         ("CanonicalEnergy", sim.particles.energy)):
        assert np.array_equal(final[name], values), name


def test_absorbing_gas_keeps_the_totals_to_round_off():
    """Gas falling through the accretion radius (the Bondi set-up, 2.7k particles):
    it leaves the run at the step's drift, before the evaluation there, so no
    pair term with it enters the second half kick, and sum nu epsilon plus what
    was absorbed stays the same to round-off (with the stale rates of a removal
    after the step it drifted by 1e-4 in 30 steps)."""
    from sphbench.problems import bondi
    case = load_case("bondi")
    particles, options = bondi.setup(case.parameters, case.options(case.parameters, 3), 9)
    sim = Simulation(particles, options)
    for _ in range(30):
        sim.step()
    assert len(sim.absorbed_indices) > 50
    start, end = sim.initial, sim.conserved()
    assert end["mass"] == pytest.approx(start["mass"], rel=1e-14)
    assert end["energy"] == pytest.approx(start["energy"], rel=1e-13)


def _still_gas_with_a_hole(energy_variable: str = "energy"):
    """A cubic lattice of gas at rest in a periodic box, flat space (the GR core
    with the Minkowski metric), the particle at the origin inside the accretion
    radius: nothing moves, so in a short step only the boundary changes anything."""
    spacing = 0.25
    axis = np.arange(-1.0, 1.0, spacing)
    x = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
    particles = Particles.create(x, np.zeros_like(x), mass=spacing**3, u=1.0, rho=1.0,
                                 eta=1.2)
    options = Options(ndim=3, physics="general-relativistic", metric="minkowski",
                      kernel="M6", eta=1.2, alpha=0.0, alpha_min=0.0, alpha_max=0.0,
                      beta=0.0, alpha_u=0.0, boundary=("periodic",) * 3,
                      lower=(-1.0,) * 3, upper=(1.0,) * 3, accretion_radius=0.1,
                      energy_variable=energy_variable)
    return particles, options


def test_absorption_keeps_the_entropy_of_the_gas_left():
    """The accretion boundary within the step: the gas whose kernel reached the
    particle absorbed at the drift keeps the entropy K = P / n^Gamma it had at
    the start of the step while its N* falls with the lost neighbour (with
    epsilon kept instead its u stayed and K rose by (Gamma - 1) dN*/N*); the
    absorbed particle takes S and epsilon of the half step, and the energy the
    gas gives up (info.energy_released > 0: the thinned gas cooled
    adiabatically) counts as absorbed, so the totals close to round-off."""
    particles, options = _still_gas_with_a_hole()
    sim = Simulation(particles, options)

    def entropy(p):                                # K in flat space
        n = p.rho * np.sqrt(1.0 - np.sum(p.v**2, axis=1))
        return (options.gamma - 1.0) * p.u / n ** (options.gamma - 1.0)

    before = sim.particles
    k_before, n_before = entropy(before), before.rho.copy()
    hole = np.flatnonzero(np.all(before.x == 0.0, axis=1))
    removed_energy = float(np.sum(before.mass[hole] * before.energy[hole]))
    sim.step(1e-9)
    assert sim.absorbed_indices == [int(hole[0])] and sim.info.absorbed == 1
    left = np.setdiff1d(np.arange(before.n), hole)
    after = sim.particles
    thinned = after.rho / n_before[left] - 1.0
    assert (thinned < -1e-3).sum() >= 26          # the hole's neighbours lost its weight
    np.testing.assert_allclose(entropy(after), k_before[left], rtol=1e-8, equal_nan=False)
    assert after.u.min() < 1.0 - 1e-4             # so their u fell
    assert sim.info.energy_released > 0.0
    assert sim.absorbed["energy"] == pytest.approx(removed_energy + sim.info.energy_released,
                                                   rel=1e-14)
    start, end = sim.initial, sim.conserved()
    assert end["energy"] == pytest.approx(start["energy"], rel=1e-14)
    for axis in range(3):
        assert abs(end[f"momentum_{'xyz'[axis]}"]) < 1e-14


def _cold_ring(tube_spacing: float = 1.0 / 3.0, u: float = 1e-6):
    """A cold torus of gas (tube radius 1) on circular orbits at r = 10 about a
    Schwarzschild hole (Kerr-Schild coordinates: the circular geodesic's
    dr/dt = 0 and dphi/dt = r^-3/2 are the Schwarzschild ones)."""
    radius = 10.0
    grid = np.arange(-radius - 1.0, radius + 1.0 + tube_spacing / 2, tube_spacing)
    height = np.arange(-1.0, 1.0 + tube_spacing / 2, tube_spacing)
    x = np.stack(np.meshgrid(grid, grid, height, indexing="ij"), axis=-1).reshape(-1, 3)
    cylindrical = np.hypot(x[:, 0], x[:, 1])
    x = x[(cylindrical - radius) ** 2 + x[:, 2] ** 2 < 1.0]
    omega = np.linalg.norm(x, axis=1) ** -1.5
    v = omega[:, None] * np.stack([-x[:, 1], x[:, 0], np.zeros(len(x))], axis=1)
    particles = Particles.create(x, v, mass=tube_spacing**3, u=u, rho=1.0, eta=1.0)
    options = Options(ndim=3, physics="general-relativistic", metric="schwarzschild",
                      kernel="M6", eta=1.0, alpha=0.0, beta=0.0, alpha_u=0.0)
    return particles, options


def _entropy(p, gamma):
    from sphbench.problems.bondi import lorentz_factor
    n = p.rho / lorentz_factor(p.x, p.v)
    return (gamma - 1.0) * p.u / n ** (gamma - 1.0)


def test_entropy_variable_lets_cold_gas_orbit_at_the_courant_step():
    """Cold gas (u = 1e-6) on circular orbits at r = 10: with epsilon the half kick
    at fixed x (which in Kerr-Schild coordinates moves S off the orbit's shell by
    O(dt Omega S_r)) must keep epsilon^2 - S^2 above 1, which holds the step to
    below 1e-3 of the Courant one (measured 6.1e-5 against 0.30 at spacing 1/3);
    with energy_variable = entropy the Courant step holds, each particle's K
    stays what it was to round-off, and the ring stays at its radius."""
    particles, options = _cold_ring()
    held = Simulation(particles.reordered(np.arange(particles.n)), options)
    assert held.info.dt_force < 1e-3 * held.info.dt_courant
    sim = Simulation(particles, options.with_(energy_variable="entropy"))
    assert sim.info.dt_force >= sim.info.dt_courant
    k_start = _entropy(sim.particles, options.gamma)
    radius_start = np.hypot(sim.particles.x[:, 0], sim.particles.x[:, 1])
    for _ in range(20):
        sim.step()
    assert sim.time > 20 * 0.9 * held.info.dt_courant
    np.testing.assert_allclose(_entropy(sim.particles, options.gamma), k_start, rtol=1e-11)
    radius = np.hypot(sim.particles.x[:, 0], sim.particles.x[:, 1])
    assert abs(np.mean(radius) / np.mean(radius_start) - 1.0) < 1e-3
    start, end = sim.initial, sim.conserved()
    assert abs(end["energy"] / start["energy"] - 1.0) < ENTROPY_RING_ENERGY_DRIFT
    assert abs(end["angular_momentum_z"] / start["angular_momentum_z"] - 1.0) < 1e-6


def test_entropy_variable_is_thread_and_order_independent():
    """The warm ball on its orbit (alpha = 1: its shear heats it, through the
    entropy variable's heat) with energy_variable = entropy: the same bits on 1
    and 2 threads and in reversed memory order."""
    particles, options = _gas_ball()
    runs = _runs_by_threads_and_order(particles, options.with_(energy_variable="entropy"), 20)
    assert np.abs(runs["1"][0].particles.u - 1e-3).max() > 1e-7    # the gas did act
    _assert_same_bits(runs, ("x", "v", "momentum", "energy", "u", "rho", "h", "acc", "dudt"))


def _sr_case_with_entropy(name: str):
    """An SR catalogue case at its default resolution as the GR core runs it
    (Minkowski metric) with energy_variable = entropy: (case, dim, params, sim)."""
    case = load_case(name)
    dim = min(case.dims)
    params = case.with_overrides({"physics": "general-relativistic"})
    options = case.options(params, dim).with_(energy_variable="entropy")
    particles, options, _ = setup_problem(family(case.family), params, options,
                                          case.default_resolution(dim))
    return case, dim, params, Simulation(particles, options)


def test_entropy_variable_with_dissipation_keeps_the_sr_shock_tube_gates():
    """The entropy variable's heat, dq/dt = Theta (deps/dt - v.dS/dt - P (dN/dt)/N^2)
    from the pair sums: Marti & Mueller's problem 1 by the GR core in the
    Minkowski metric with energy_variable = entropy (its shock heats through that
    heat alone) passes the SR case's L1 gates."""
    case, dim, params, sim = _sr_case_with_entropy("sr_shock_tube_1")
    sim.run(params["t_end"])
    metrics = family(case.family).analyze(sim, params)
    gates = gate_results(case, dim, metrics, {})
    checked = [g for g in gates if not g["metric"].startswith("conservation_")]
    assert checked and all(g["passed"] for g in checked), checked


@pytest.mark.parametrize("change,text", [
    ({"physics": "special-relativistic", "metric": "minkowski"}, "energy_variable = entropy"),
    ({"test_particles": True}, "energy_variable = entropy is for gas"),
    ({"energy_variable": "enthalpy"}, "energy_variable"),
])
def test_bad_energy_variables_are_named(change, text):
    particles, options = _gas_ball()
    if change.get("physics") == "special-relativistic":
        particles.v[:] = 0.0
    options = options.with_(energy_variable="entropy").with_(**change)
    with pytest.raises(SphInputError, match=text):
        Simulation(particles, options)


def _sphcore_runs_bondi_as_python(tmp_path, sim, t_end: float, sets: dict) -> None:
    """sphcore on the Bondi set-up at resolution 9 to t_end (a snapshot half-way,
    2 threads) gives `sim`'s bits and absorbed totals, and a restart from the
    half-way snapshot continues bit for bit."""
    import h5py
    from test_sphcore import SPHCORE, run_sphcore
    from test_sphcore_sr import assert_same_state, check, state, with_entries
    if SPHCORE is None:
        pytest.skip("sphcore is not built")
    params = _export_gr(tmp_path, t_end, case="bondi", resolution=9, sets=sets, log_every=0,
                        snapshot_interval=0.5 * t_end)
    check(run_sphcore(params, threads=2))
    final = state(tmp_path / "ic_final.hdf5")
    for name, values in (("Coordinates", sim.particles.x),
                         ("CanonicalMomentum", sim.particles.momentum),
                         ("CanonicalEnergy", sim.particles.energy)):
        assert np.array_equal(final[name], values), name
    with h5py.File(tmp_path / "ic_final.hdf5", "r") as f:
        variable = sets.get("energy_variable", "energy").encode()
        assert f["Parameters"].attrs["energy_variable"] == variable
        # Summed in another order (numpy's pairwise sums here).
        np.testing.assert_allclose(f["RestartData"].attrs["AbsorbedTotals"][:2],
                                   [sim.absorbed["mass"], sim.absorbed["energy"]], rtol=1e-13)
    check(run_sphcore(with_entries(params, tmp_path / "b.nml", output_file="b_final.hdf5",
                                   snapshot_prefix="b", t_end=0.5 * t_end)))
    check(run_sphcore(with_entries(params, tmp_path / "c.nml", ic_file="b_final.hdf5",
                                   output_file="c_final.hdf5", snapshot_prefix="c",
                                   restart=True)))
    assert_same_state(state(tmp_path / "c_final.hdf5"), final)


def test_entropy_variable_on_bondi_keeps_k_and_sphcore_runs_it_bit_for_bit(tmp_path):
    """Bondi (2976 particles) with energy_variable = entropy, t = 1: every particle
    left keeps K = P / n^Gamma to round-off through the steps and the absorptions
    (no dissipation), the totals with the absorbed close to the integrator's error;
    sphcore gives Python's bits and a restart continues bit for bit."""
    from sphbench.ic_export import set_up
    t_end = 1.0
    sets = {"energy_variable": "entropy"}
    ic = set_up("bondi", 3, 9, {"t_end": t_end, **sets})
    assert ic.options.energy_variable == "entropy"
    sim = Simulation(ic.particles, ic.options, threads=1)
    k_start = _entropy(sim.particles, ic.options.gamma)
    sim.run(t_end, stop_times=(0.5 * t_end,))       # sphcore's snapshot_interval
    assert len(sim.absorbed_indices) > 20
    left = np.setdiff1d(np.arange(ic.particles.n), sim.absorbed_indices)
    np.testing.assert_allclose(_entropy(sim.particles, ic.options.gamma),
                               k_start[sim.original_index], rtol=1e-11)
    assert np.array_equal(np.sort(sim.original_index), left)
    start, end = sim.initial, sim.conserved()
    assert end["mass"] == pytest.approx(start["mass"], rel=1e-14)
    assert abs(end["energy"] / start["energy"] - 1.0) < ENTROPY_BONDI_ENERGY_DRIFT

    _sphcore_runs_bondi_as_python(tmp_path, sim, t_end, sets)


def test_bondi_absorbs_within_the_step_and_sphcore_runs_it_bit_for_bit(tmp_path):
    """Bondi (2976 particles, epsilon the energy variable), t = 1: the gas that
    leaves within the steps gives the same bits on 1 and 2 threads and in any
    memory order, the totals with the absorbed close to round-off, sphcore gives
    Python's bits and the absorbed totals, and a restart continues bit for bit."""
    from sphbench.ic_export import set_up
    t_end = 1.0
    ic = set_up("bondi", 3, 9, {"t_end": t_end})
    assert ic.options.energy_variable == "energy"
    runs = {}
    permutation = np.random.default_rng(5).permutation(ic.particles.n)
    # Each simulation steps its particles in place: each its own copy.
    same = np.arange(ic.particles.n)
    for label, particles, threads in (("1", ic.particles.reordered(same), 1),
                                      ("2", ic.particles.reordered(same), 2),
                                      ("shuffled", ic.particles.reordered(permutation), 2)):
        sim = Simulation(particles, ic.options.with_(pairs_per_thread=0.0), threads=threads)
        sim.run(t_end, stop_times=(0.5 * t_end,))      # sphcore's snapshot_interval
        runs[label] = sim
    sim = runs["1"]
    assert len(sim.absorbed_indices) > 20
    restore = np.argsort(permutation[runs["shuffled"].original_index])
    for name in ("x", "momentum", "energy", "rho", "h"):
        assert np.array_equal(getattr(runs["2"].particles, name),
                              getattr(sim.particles, name)), name
        assert np.array_equal(getattr(runs["shuffled"].particles, name)[restore],
                              getattr(sim.particles, name)), name
    assert runs["2"].absorbed == sim.absorbed
    start, end = sim.initial, sim.conserved()
    assert end["mass"] == pytest.approx(start["mass"], rel=1e-14)
    assert end["energy"] == pytest.approx(start["energy"], rel=1e-13)

    _sphcore_runs_bondi_as_python(tmp_path, sim, t_end, {})


@pytest.mark.xfail(strict=True, raises=SphError, reason=(
    "the entropy variable in a strong relativistic blast wave (Marti & Mueller's "
    "problem 2): measured, K of the particles at the initial jump runs away (u 1e14 by "
    "step 9) and the run stops (coordinate speed >= 1); with a limit of force_factor K "
    "on its change per kick it runs, but with 19 % energy error and L1 of v, P 0.142, "
    "74 against the gates 0.060, 9.8.  Our reading: the heat Theta (deps/dt - v.dS/dt "
    "- P (dN/dt)/N^2) is the energy variable's only to first order in the kick, and "
    "the S*-jump viscosity that a hot neighbour (w ~ 250) puts on a cold particle kicks "
    "it far in one step.  The energy variable conserves energy exactly and runs the "
    "case within its gates; use entropy for smooth and cold flows"))
def test_entropy_variable_in_the_sr_blast_wave():
    _, _, params, sim = _sr_case_with_entropy("sr_blast_wave")
    sim.run(params["t_end"])
