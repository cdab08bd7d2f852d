"""sphcore as a production code: snapshots at set intervals, restart, the
conserved-quantity log, atomic snapshots under kill -9, and ``sphbench ic``.

The central checks: a run restarted from any of its snapshots ends bit for
bit where the uninterrupted run ends, and for every catalogue case sphcore
(from ``sphbench ic``) and the Python path give the same particle data.
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from sphbench.cases import catalogue, load_case
from sphbench.cli import main as sphbench_main
from sphbench.core import Particles, Simulation
from sphbench.ic_export import namelist_text, set_up
from sphbench.problems import shock_tube
from sphbench.schemes import SCHEMES
from sphbench.snapshot import read_snapshot
from test_sphcore import (SPHCORE, TIMEOUT, option_entries, prepare, restart_snapshots,
                          run_sphcore)

pytestmark = pytest.mark.skipif(SPHCORE is None, reason="sphcore is not built")

#: The particle fields of a snapshot that make up the state.
STATE_FIELDS = ("Coordinates", "Velocities", "Masses", "InternalEnergy", "SmoothingLength",
                "Density", "Pressure", "ViscosityAlpha", "ConductivityAlpha", "Acceleration",
                "InternalEnergyRate", "VelocityDivergence", "GradHTerm", "SoundSpeed",
                "ParticleIDs", "IsBoundary")


def write_params(path: Path, entries: dict) -> Path:
    path.write_text(namelist_text(entries))
    return path


def ic_and_params(tmp_path: Path, particles, options, t_end: float, **extra) -> Path:
    """ic.hdf5 and run.nml with every option, the run keys and ``extra``."""
    prepare(tmp_path, particles, options, t_end)
    return write_params(tmp_path / "run.nml", dict(
        option_entries(options), ic_file="ic.hdf5", output_file="final.hdf5", t_end=t_end,
        **extra))


def sod(dim: int, resolution: int, **options):
    """The catalogue's Sod tube; options changed as given."""
    case = load_case("sod")
    parameters = dict(case.parameters)
    base = case.options(parameters, dim).with_(**options)
    return shock_tube.setup(parameters, base, resolution)


def snapshot_state(path: Path) -> dict:
    with h5py.File(path, "r") as f:
        state = {name: f["PartType0"][name][...] for name in STATE_FIELDS}
        state["Time"] = f["Header"].attrs["Time"][0]
        state.update({key: f["RestartData"].attrs[key] for key in f["RestartData"].attrs})
    return state


def assert_same_state(got: dict, expected: dict) -> None:
    assert got["Time"] == expected["Time"]
    assert got["Step"] == expected["Step"]
    for name in STATE_FIELDS:
        if not np.array_equal(got[name], expected[name]):
            worst = np.max(np.abs(got[name] - expected[name]))
            pytest.fail(f"{name} differs from the uninterrupted run (max |diff| {worst:.3e})")


def check(result: subprocess.CompletedProcess) -> subprocess.CompletedProcess:
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr
    return result


#: Restart set-ups: a 1D tube with both switches (alpha, alpha_u and the
#: divergence history all evolve) and a 2D tube.  The output times
#: k * interval are exact in binary, so the shorter run B ends exactly on one.
RESTART_CASES = {
    "1d-switches": dict(dim=1, resolution=200, interval=0.025, t_mid=0.05, t_end=0.1,
                        every=13, options=dict(av_switch="cullen-dehnen",
                                               cond_switch="price2008", alpha_min=0.05)),
    "2d": dict(dim=2, resolution=24, interval=0.03125, t_mid=0.0625, t_end=0.125, every=5,
               options=dict(kernel="WendlandC2", eta=1.3)),
    # Matrix gradients, pressure volumes (X from the previous pressure, which
    # the snapshot holds) and reconstruction from the velocity gradient.
    "2d-best": dict(dim=2, resolution=24, interval=0.03125, t_mid=0.0625, t_end=0.125, every=5,
                    options=SCHEMES["best"]),
}


@pytest.mark.parametrize("name", list(RESTART_CASES))
def test_restart_from_any_snapshot_is_bit_for_bit(tmp_path, name):
    spec = RESTART_CASES[name]
    particles, options = sod(spec["dim"], spec["resolution"], **spec["options"])
    prepare(tmp_path, particles, options, spec["t_end"])  # writes ic.hdf5
    common = dict(option_entries(options), snapshot_interval=spec["interval"],
                  snapshot_every_steps=spec["every"], log_every=0)

    # A: uninterrupted, with snapshots at set times and every few steps.
    check(run_sphcore(write_params(tmp_path / "a.nml", dict(
        common, ic_file="ic.hdf5", output_file="a_final.hdf5",
        t_end=spec["t_end"], snapshot_prefix="a"))))
    reference = snapshot_state(tmp_path / "a_final.hdf5")
    numbered = sorted(tmp_path.glob("a_[0-9][0-9][0-9][0-9].hdf5"))
    assert len(numbered) >= 6

    # B: stopped at t_mid (an output time), then C restarted from B's end
    # (on two threads: the gather loops make the thread count irrelevant).
    check(run_sphcore(write_params(tmp_path / "b.nml", dict(
        common, ic_file="ic.hdf5", output_file="b_final.hdf5", t_end=spec["t_mid"],
        snapshot_prefix="b"))))
    restarted = check(run_sphcore(write_params(tmp_path / "c.nml", dict(
        common, ic_file="b_final.hdf5", output_file="c_final.hdf5", t_end=spec["t_end"],
        snapshot_prefix="c", restart=True)), threads=2))
    assert "restart at step" in restarted.stdout
    assert "warning" not in restarted.stderr
    assert_same_state(snapshot_state(tmp_path / "c_final.hdf5"), reference)
    # B wrote its end (an output time) as a numbered snapshot too, so C's
    # snapshots carry A's numbers.
    assert_same_state(snapshot_state(tmp_path / numbered[-1].name.replace("a_", "c_")),
                      snapshot_state(numbered[-1]))

    # From A's own snapshots: one at a set time, one between two of them
    # (written by step count), and the very first (t = 0).
    picks = restart_snapshots(numbered, spec["interval"], spec["every"])
    for tag, path in picks.items():
        check(run_sphcore(write_params(tmp_path / f"r_{tag}.nml", dict(
            common, ic_file=path.name, output_file=f"r_{tag}.hdf5", t_end=spec["t_end"],
            snapshot_prefix=f"r_{tag}", restart=True))))
        assert_same_state(snapshot_state(tmp_path / f"r_{tag}.hdf5"), reference)
        # The restarted run writes the same later snapshots, numbered alike.
        last = numbered[-1]
        again = tmp_path / last.name.replace("a_", f"r_{tag}_")
        assert_same_state(snapshot_state(again), snapshot_state(last))


def _by_id(state: dict) -> dict:
    """The state's particle fields with the rows sorted by ParticleIDs."""
    order = np.argsort(state["ParticleIDs"], kind="stable")
    return {**state, **{name: state[name][order] for name in STATE_FIELDS}}


@pytest.mark.parametrize("name", ["1d-switches", "2d-best"])
def test_reorder_every_changes_no_particle_result(tmp_path, name):
    """reorder_every puts the particle arrays in Morton order every so many
    steps: the rows of the snapshots move, but each particle's data (by
    ParticleIDs) is the same bits as without reordering, also after a
    restart from a reordered snapshot, and the logged totals (exact sums) are
    the same numbers.  The particles start shuffled, so that the Morton order
    moves rows in 1D too."""
    spec = RESTART_CASES[name]
    particles, options = sod(spec["dim"], spec["resolution"], **spec["options"])
    particles = particles.reordered(np.random.default_rng(9).permutation(particles.n))
    prepare(tmp_path, particles, options, spec["t_end"])
    common = dict(option_entries(options), log_every=0, snapshot_interval=spec["interval"])
    check(run_sphcore(write_params(tmp_path / "plain.nml", dict(
        common, ic_file="ic.hdf5", output_file="plain.hdf5", t_end=spec["t_end"],
        snapshot_prefix="plain", log_every=1, log_file="plain.csv"))))
    check(run_sphcore(write_params(tmp_path / "mixed.nml", dict(
        common, ic_file="ic.hdf5", output_file="mixed.hdf5", t_end=spec["t_end"],
        snapshot_prefix="mixed", reorder_every=3, log_every=1, log_file="mixed.csv")),
        threads=2))
    assert (tmp_path / "mixed.csv").read_text() == (tmp_path / "plain.csv").read_text()
    plain = snapshot_state(tmp_path / "plain.hdf5")
    mixed = snapshot_state(tmp_path / "mixed.hdf5")
    assert not np.array_equal(mixed["ParticleIDs"], plain["ParticleIDs"]), "nothing reordered"
    assert_same_state(_by_id(mixed), _by_id(plain))
    # Restarted from a reordered snapshot at an output time, reordering on.
    middle = sorted(tmp_path.glob("mixed_[0-9][0-9][0-9][0-9].hdf5"))[1]
    check(run_sphcore(write_params(tmp_path / "again.nml", dict(
        common, ic_file=middle.name, output_file="again.hdf5", t_end=spec["t_end"],
        snapshot_prefix="again", restart=True, reorder_every=2))))
    assert_same_state(_by_id(snapshot_state(tmp_path / "again.hdf5")), _by_id(plain))


def test_restart_with_other_options_warns(tmp_path):
    """The snapshot records the options that shape the run; a restart that
    changes them is told which (it continues, but not the original run)."""
    particles, options = sod(1, 100)
    check(run_sphcore(ic_and_params(tmp_path, particles, options, 0.01, log_every=0)))
    with h5py.File(tmp_path / "final.hdf5", "r") as f:
        signature = f["RestartData"].attrs["RunSignature"].decode()
    assert ";courant=" in signature and ";kernel=M6;" in signature
    changed = dict(option_entries(options), courant=0.25, kernel="M4")
    result = check(run_sphcore(write_params(tmp_path / "restart.nml", dict(
        changed, ic_file="final.hdf5", output_file="later.hdf5", t_end=0.02, restart=True,
        log_every=0))))
    assert "warning" in result.stderr
    assert "other values of: kernel, courant;" in result.stderr


def test_snapshot_as_plain_initial_conditions_starts_afresh(tmp_path, one_thread):
    """Without restart, a sphcore snapshot is initial conditions like any
    other: the evolution starts from its particles and Header/Time."""
    particles, options = sod(1, 100, av_switch="morris-monaghan")
    check(run_sphcore(ic_and_params(tmp_path, particles, options, 0.01, log_every=0)))
    result = check(run_sphcore(write_params(tmp_path / "again.nml", dict(
        option_entries(options), ic_file="final.hdf5", output_file="again.hdf5", t_end=0.02,
        log_every=0))))
    assert "restart" not in result.stdout

    start = read_snapshot(tmp_path / "final.hdf5")
    fresh = Particles.create(start["Coordinates"], start["Velocities"], start["Masses"],
                             start["InternalEnergy"], start["Density"],
                             h=start["SmoothingLength"], frozen=start["IsBoundary"])
    sim = Simulation(fresh, options, threads=one_thread)
    sim.time = start["Time"]
    sim.run(0.02)
    data = read_snapshot(tmp_path / "again.hdf5")
    assert data["Time"] == sim.time
    for field, expected in (("Coordinates", fresh.x), ("InternalEnergy", fresh.u),
                            ("ViscosityAlpha", fresh.alpha)):
        assert np.array_equal(data[field], expected), field


def test_python_matches_sphcore_at_every_snapshot(tmp_path, one_thread):
    """Simulation.run with the output times as stop_times lands on the same states."""
    particles, options = sod(1, 200, av_switch="morris-monaghan")
    interval, t_end = 0.025, 0.1
    check(run_sphcore(ic_and_params(tmp_path, particles, options, t_end,
                                    snapshot_interval=interval, log_every=0)))

    states = {}

    def keep(sim: Simulation) -> None:
        states[sim.time] = {name: getattr(sim.particles, name).copy()
                            for name in ("x", "v", "u", "h", "rho", "alpha")}

    sim = Simulation(particles, options, threads=one_thread)
    keep(sim)
    sim.run(t_end, callback=keep, stop_times=tuple(k * interval for k in range(1, 4)))
    for number, t in enumerate(k * interval for k in range(4)):
        data = read_snapshot(tmp_path / f"snapshot_{number:04d}.hdf5")
        assert data["Time"] == t
        expected = states[t]
        for name, field in (("x", "Coordinates"), ("v", "Velocities"), ("u", "InternalEnergy"),
                            ("h", "SmoothingLength"), ("rho", "Density"),
                            ("alpha", "ViscosityAlpha")):
            assert np.array_equal(data[field], expected[name]), (number, field)


@pytest.fixture
def one_thread():
    from sphbench.core import max_threads, set_threads
    previous = max_threads()
    yield 1
    set_threads(previous)


def test_snapshot_is_read_by_swiftsimio_and_h5py(tmp_path):
    swiftsimio = pytest.importorskip("swiftsimio")
    particles, options = sod(2, 16)
    check(run_sphcore(ic_and_params(tmp_path, particles, options, 0.01,
                                    snapshot_interval=0.005, log_every=0)))
    path = tmp_path / "snapshot_0001.hdf5"
    with h5py.File(path, "r") as f:
        raw = {name: f["PartType0"][name][...] for name in f["PartType0"]}
        t = f["Header"].attrs["Time"][0]
    assert t == 0.005

    data = swiftsimio.load(str(path))
    assert float(data.metadata.time) == t
    assert int(data.metadata.dimension) == 2
    assert data.metadata.n_gas == particles.n
    np.testing.assert_array_equal(np.asarray(data.metadata.boxsize),
                                  np.subtract(options.upper, options.lower))
    gas = data.gas
    for attribute, name in (("coordinates", "Coordinates"), ("velocities", "Velocities"),
                            ("masses", "Masses"), ("density", "Density"),
                            ("internal_energy", "InternalEnergy"),
                            ("smoothing_length", "SmoothingLength"),
                            ("particle_ids", "ParticleIDs")):
        np.testing.assert_array_equal(np.asarray(getattr(gas, attribute)), raw[name])
    # Units from the unit exponents: a 2D density is mass / length^2.
    assert str(gas.density.units) == "g/cm**2"
    assert str(gas.velocities.units) == "cm/s"

    # The Python writer (here the initial conditions) has the same layout.
    ic = swiftsimio.load(str(tmp_path / "ic.hdf5"))
    assert float(ic.metadata.time) == 0.0 and ic.metadata.n_gas == particles.n
    np.testing.assert_array_equal(np.asarray(ic.gas.masses), particles.mass)


def test_conserved_quantity_log(tmp_path):
    particles, options = sod(1, 100)
    interval = 0.01
    param_file = ic_and_params(tmp_path, particles, options, 0.03,
                               snapshot_interval=interval, log_every=1, log_file="log.csv")
    result = check(run_sphcore(param_file))
    assert "steps limited by courant" in result.stdout
    with open(tmp_path / "log.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert list(rows[0])[:4] == ["step", "time", "dt", "limiter"]
    for key in ("mass", "momentum_x", "angular_momentum_z", "kinetic_energy",
                "thermal_energy", "energy", "energy_change", "dt_courant", "dt_force"):
        assert key in rows[0]
    steps = [int(r["step"]) for r in rows]
    assert steps == list(range(len(rows)))  # step 0 (initial state), then every step
    times = np.array([float(r["time"]) for r in rows])
    dts = np.array([float(r["dt"]) for r in rows])
    np.testing.assert_allclose(np.diff(times), dts[1:], rtol=1e-12)
    limiters = [r["limiter"] for r in rows]
    assert limiters[0] == "none" and set(limiters[1:]) <= {"courant", "force", "output", "t_end"}
    # Steps clipped to land on an output time end exactly on it.
    for r in rows:
        if r["limiter"] == "output":
            assert float(r["time"]) in (interval, 2 * interval)
    assert limiters.count("output") == 2 and limiters[-1] == "t_end"
    mass = {float(r["mass"]) for r in rows}
    assert len(mass) == 1 and mass.pop() == pytest.approx(np.sum(particles.mass), rel=1e-14)
    energy_change = np.array([float(r["energy_change"]) for r in rows])
    assert np.all(np.abs(energy_change) < 1e-3)
    final = read_snapshot(tmp_path / "final.hdf5")
    assert float(rows[-1]["energy"]) == pytest.approx(
        np.sum(final["Masses"] * (0.5 * final["Velocities"][:, 0] ** 2
                                  + final["InternalEnergy"])), rel=1e-14)


def _run_and_kill(directory: Path, param_file: Path, snapshots: int) -> None:
    """Start sphcore, kill -9 it once it has written ``snapshots`` snapshots."""
    env = dict(os.environ, OMP_NUM_THREADS="1")
    process = subprocess.Popen([str(SPHCORE), str(param_file)], cwd=directory, env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while len(list(directory.glob("snapshot_*.hdf5"))) < snapshots:
            assert process.poll() is None, "sphcore ended before it could be killed"
            assert time.monotonic() < deadline, "sphcore wrote no snapshots"
            time.sleep(0.002)
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=TIMEOUT)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == -signal.SIGKILL


def test_killed_run_leaves_only_complete_snapshots(tmp_path):
    """kill -9 mid-run: every file under a final name is complete, and a
    restart from the last one ends exactly where an uninterrupted run does.

    With a snapshot every step most of the run is spent writing (measured:
    13 of 15 kills left a temporary file), so a few tries make sure that at
    least one kill lands in the middle of a write."""
    particles, options = sod(1, 800)
    t_end = 0.02
    killed_mid_write = False
    for attempt in range(6):
        directory = tmp_path / f"attempt{attempt}"
        directory.mkdir()
        param_file = ic_and_params(directory, particles, options, t_end,
                                   snapshot_every_steps=1, log_every=0)
        _run_and_kill(directory, param_file, snapshots=3 + attempt)

        final_names = sorted(directory.glob("snapshot_*.hdf5"))
        assert not (directory / "final.hdf5").exists()
        for path in final_names:
            with h5py.File(path, "r") as f:
                for name in STATE_FIELDS:
                    assert f["PartType0"][name].shape[0] == particles.n, (path.name, name)
                    f["PartType0"][name][...]
                assert "Step" in f["RestartData"].attrs
        leftovers = {p.name for p in directory.iterdir()} - {p.name for p in final_names}
        leftovers -= {"ic.hdf5", "run.nml"}
        assert all(name.startswith(".snapshot_") and ".tmp" in name for name in leftovers), \
            leftovers
        killed_mid_write = killed_mid_write or bool(leftovers)
        if killed_mid_write:
            break
    assert killed_mid_write, "no kill landed while a snapshot was being written"

    last = final_names[-1]
    restart = write_params(directory / "restart.nml", dict(
        option_entries(options), ic_file=last.name, output_file="restarted.hdf5",
        t_end=t_end, restart=True, log_every=0))
    check(run_sphcore(restart))
    uninterrupted = write_params(directory / "whole.nml", dict(
        option_entries(options), ic_file="ic.hdf5", output_file="whole.hdf5", t_end=t_end,
        log_every=0))
    check(run_sphcore(uninterrupted))
    assert_same_state(snapshot_state(directory / "restarted.hdf5"),
                      snapshot_state(directory / "whole.hdf5"))


@pytest.mark.parametrize("entries, expected", [
    (dict(snapshot_interval=-0.1), "snapshot_interval must be >= 0"),
    (dict(snapshot_every_steps=-2), "snapshot_every_steps must be >= 0"),
    (dict(symmetric_steps=-1), "symmetric_steps must be >= 0"),
    (dict(snapshot_interval=0.1, snapshot_prefix=""), "snapshot_prefix is empty"),
    (dict(restart=True), "holds no restart data"),
    (dict(snapshot_intervall=0.1), "snapshot_intervall"),
    (dict(log_file="missing_dir/log.csv"), "cannot open log_file missing_dir/log.csv"),
])
def test_production_keys_are_checked(tmp_path, entries, expected):
    particles, options = sod(1, 100)
    result = run_sphcore(ic_and_params(tmp_path, particles, options, 0.01, **entries))
    assert result.returncode == 2
    assert expected in result.stderr
    assert not (tmp_path / "final.hdf5").exists()


def test_malformed_logical_names_the_key(tmp_path):
    param_file = tmp_path / "run.nml"
    param_file.write_text("&sphcore\n  ic_file = 'ic.hdf5'\n  restart = maybe\n/\n")
    result = run_sphcore(param_file)
    assert result.returncode == 2
    assert "restart" in result.stderr and "line 3" in result.stderr


def _catalogue_runs():
    for case in catalogue():  # the relativistic cases too
        for dim in sorted(case.dims):
            yield pytest.param(case.name, dim, {}, id=f"{case.name}-{dim}d")
    # The named schemes through the same path.
    for scheme in ("best", "best-stdgrad"):
        yield pytest.param("gresho", 2, {"scheme": scheme}, id=f"gresho-2d-{scheme}")


@pytest.mark.parametrize("name, dim, overrides", list(_catalogue_runs()))
def test_ic_command_gives_python_bit_for_bit(tmp_path, one_thread, name, dim, overrides):
    """`sphbench ic CASE --namelist` + sphcore = the Python path, for every case
    (a few steps each; 3D at half the default resolution)."""
    case = load_case(name)
    resolution = case.default_resolution(dim) // (2 if dim == 3 else 1)
    t_end = 2e-4
    sets = [f"--set={key}={value}" for key, value in overrides.items()]
    argv = ["ic", name, "--dim", str(dim), "--resolution", str(resolution),
            "--set", f"t_end={t_end}", *sets, "--out", str(tmp_path / "ic.h5"),
            "--namelist", str(tmp_path / "params.nml")]
    assert sphbench_main(argv) == 0
    text = (tmp_path / "params.nml").read_text()
    assert "ic_file = 'ic.h5'" in text and f"t_end = {t_end}" in text
    # log_every = 0 keeps stdout short.
    (tmp_path / "params.nml").write_text(text.replace("\n/\n", "\n  log_every = 0\n/\n"))
    check(run_sphcore(tmp_path / "params.nml"))

    ic = set_up(case, dim, resolution, {"t_end": t_end, **overrides})
    sim = Simulation(ic.particles, ic.options, threads=one_thread, sinks=ic.sinks)
    sim.run(t_end)
    data = read_snapshot(tmp_path / "ic_final.hdf5")
    assert data["Time"] == sim.time
    p = sim.particles
    for field, expected in (("Coordinates", p.x), ("Velocities", p.v), ("InternalEnergy", p.u),
                            ("SmoothingLength", p.h), ("Density", p.rho),
                            ("ViscosityAlpha", p.alpha), ("Masses", p.mass)):
        assert np.array_equal(data[field], expected), field
    if ic.options.relativistic:  # the evolved variables S and epsilon
        assert np.array_equal(data["CanonicalMomentum"], p.momentum)
        assert np.array_equal(data["CanonicalEnergy"], p.energy)
    else:
        assert "CanonicalMomentum" not in data and "CanonicalEnergy" not in data
    if sim.sinks.n:   # point masses (PartType5)
        sinks = data["PartType5"]
        for field, expected in (("Coordinates", sim.sinks.x), ("Velocities", sim.sinks.v),
                                ("Masses", sim.sinks.mass), ("AngularMomenta", sim.sinks.spin)):
            assert np.array_equal(sinks[field], expected), field
    else:
        assert "PartType5" not in data
    assert int(data["Parameters"]["steps"]) == sim.steps


@pytest.mark.parametrize("argv, expected", [
    (["ic", "no_such_case"], "no case 'no_such_case'"),
    (["ic", "sod", "--set", "etta=1.2"], "unknown parameter 'etta'"),
    (["ic", "sod", "--dim", "3", "--set", "t_end=0"], "t_end = 0"),
])
def test_ic_command_errors(tmp_path, capsys, argv, expected):
    out, namelist = tmp_path / "ic.h5", tmp_path / "params.nml"
    assert sphbench_main(argv + ["--out", str(out), "--namelist", str(namelist)]) == 2
    assert expected in capsys.readouterr().err
    assert not out.exists() and not namelist.exists()
