"""sphcore with physics = 'special-relativistic' (fortran/sr_step.f90 in the
production executable): the same particle data as the Python path bit for
bit, restart from any snapshot bit for bit, the evolved variables S and
epsilon in every snapshot, and bad relativistic input as a clear error.

Small runs (1D, about a hundred particles, a few hundred steps at most).
"""

from __future__ import annotations

import csv
from pathlib import Path

import h5py
import numpy as np
import pytest

from sphbench.cli import main as sphbench_main
from sphbench.core import Simulation
from sphbench.ic_export import namelist_text, set_up
from sphbench.snapshot import read_snapshot
from test_sphcore import SPHCORE, restart_snapshots, run_sphcore

pytestmark = pytest.mark.skipif(SPHCORE is None, reason="sphcore is not built")

#: What a relativistic snapshot holds that a restart needs (the Newtonian
#: state fields plus the evolved variables S and epsilon).
SR_STATE_FIELDS = ("Coordinates", "Velocities", "Masses", "InternalEnergy", "SmoothingLength",
                   "Density", "Pressure", "ViscosityAlpha", "ConductivityAlpha", "Acceleration",
                   "InternalEnergyRate", "VelocityDivergence", "GradHTerm", "SoundSpeed",
                   "CanonicalMomentum", "CanonicalEnergy", "ParticleIDs", "IsBoundary")

#: Small relativistic runs: the shock tube (constant dissipation, frozen
#: ends, a shock forming), the same with the Cullen & Dehnen and Price
#: switches (alpha, alpha_u and the div v history evolve), and the sine
#: advection (periodic, Morris & Monaghan switch).
SR_RUNS = {
    "sr_shock_tube_1": dict(resolution=200, t_end=0.05, interval=0.0125, every=7),
    "sr_shock_tube_1-switches": dict(
        case="sr_shock_tube_1", resolution=200, t_end=0.05, interval=0.0125, every=7,
        sets=dict(av_switch="cullen-dehnen", cond_switch="price2008", alpha_min=0.05)),
    "sr_sine_advection": dict(resolution=100, t_end=0.1, interval=0.025, every=9),
}


@pytest.fixture
def one_thread():
    from sphbench.core import max_threads, set_threads
    previous = max_threads()
    yield 1
    set_threads(previous)


def export(tmp_path: Path, name: str, resolution: int, t_end: float, sets: dict | None = None,
           relativity: str = "special-relativistic", **extra) -> Path:
    """`sphbench ic` of a case (parameters ``sets`` changed) whose physics is
    ``relativity``; returns its namelist with ``extra`` added."""
    changes = [f"--set={key}={value}" for key, value in (sets or {}).items()]
    argv = ["ic", name, "--resolution", str(resolution), "--set", f"t_end={t_end}", *changes,
            "--out", str(tmp_path / "ic.h5"), "--namelist", str(tmp_path / "params.nml")]
    assert sphbench_main(argv) == 0
    text = (tmp_path / "params.nml").read_text()
    assert f"physics = '{relativity}'" in text
    lines = "".join(f"  {line}\n" for line in namelist_text(extra).splitlines()[1:-1])
    (tmp_path / "params.nml").write_text(text.replace("\n/\n", "\n" + lines + "/\n"))
    return tmp_path / "params.nml"


def with_entries(source: Path, target: Path, **entries) -> Path:
    """A copy of namelist ``source`` with keys replaced or added."""
    kept = [line for line in source.read_text().splitlines()
            if line.split("=")[0].strip() not in entries and line.strip() != "/"]
    extra = [f"  {line}" for line in namelist_text(entries).splitlines()[1:-1]]
    target.write_text("\n".join(kept + extra + ["/"]) + "\n")
    return target


def check(result):
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr
    return result


def state(path: Path) -> dict:
    with h5py.File(path, "r") as f:
        out = {name: f["PartType0"][name][...] for name in SR_STATE_FIELDS}
        out["Time"] = f["Header"].attrs["Time"][0]
        out.update({key: f["RestartData"].attrs[key] for key in f["RestartData"].attrs})
    return out


def assert_same_state(got: dict, expected: dict) -> None:
    assert got["Time"] == expected["Time"]
    assert got["Step"] == expected["Step"]
    for key in ("TimeStepCourant", "TimeStepForce", "NextOutputIndex", "NextSnapshotNumber",
                "InitialEnergy"):
        assert got[key] == expected[key], key
    for name in SR_STATE_FIELDS:
        if not np.array_equal(got[name], expected[name]):
            worst = np.max(np.abs(got[name] - expected[name]))
            pytest.fail(f"{name} differs from the uninterrupted run (max |diff| {worst:.3e})")


@pytest.mark.parametrize("name", list(SR_RUNS))
def test_sr_sphcore_matches_python_bit_for_bit_at_every_snapshot(tmp_path, one_thread, name):
    """`sphbench ic` + sphcore = Simulation(physics='special-relativistic').run
    with the output times as stop_times: every field, S and epsilon included."""
    spec = SR_RUNS[name]
    interval, t_end = spec["interval"], spec["t_end"]
    case, sets = spec.get("case", name), spec.get("sets", {})
    params = export(tmp_path, case, spec["resolution"], t_end, sets,
                    snapshot_interval=interval, log_every=0)
    check(run_sphcore(params))

    ic = set_up(case, None, spec["resolution"], {"t_end": t_end, **sets})
    assert ic.options.physics == "special-relativistic"
    states = {}

    def keep(sim: Simulation) -> None:
        p = sim.particles
        states[sim.time] = dict(
            Coordinates=p.x.copy(), Velocities=p.v.copy(), InternalEnergy=p.u.copy(),
            SmoothingLength=p.h.copy(), Density=p.rho.copy(), Pressure=p.pressure.copy(),
            ViscosityAlpha=p.alpha.copy(), ConductivityAlpha=p.alpha_u.copy(),
            Masses=p.mass.copy(),
            CanonicalMomentum=p.momentum.copy(), CanonicalEnergy=p.energy.copy(),
            Acceleration=p.acc.copy(), InternalEnergyRate=p.dudt.copy(), steps=sim.steps)

    sim = Simulation(ic.particles, ic.options, threads=one_thread)
    keep(sim)
    count = round(t_end / interval)
    sim.run(t_end, callback=keep, stop_times=tuple(k * interval for k in range(1, count)))
    assert sim.steps > 10
    if sets:  # the switches acted
        gas = sim.particles.gas
        assert np.ptp(sim.particles.alpha[gas]) > 0.1
        assert np.ptp(sim.particles.alpha_u[gas]) > 0.1
    for number in range(count + 1):
        t = number * interval
        data = read_snapshot(tmp_path / f"snapshot_{number:04d}.hdf5")
        assert data["Time"] == t
        expected = states[t]
        assert int(data["Parameters"]["steps"]) == expected["steps"]
        for field, values in expected.items():
            if field == "steps":
                continue
            assert data[field].shape == values.shape, (number, field)
            if not np.array_equal(data[field], values):
                worst = np.max(np.abs(data[field] - values))
                pytest.fail(f"snapshot {number}: {field} differs between sphcore and Python "
                            f"(max |diff| {worst:.3e})")
    final = read_snapshot(tmp_path / "ic_final.hdf5")
    assert final["Time"] == sim.time
    assert np.array_equal(final["CanonicalMomentum"], sim.particles.momentum)


@pytest.mark.parametrize("name", list(SR_RUNS))
def test_sr_restart_from_any_snapshot_is_bit_for_bit(tmp_path, name):
    spec = SR_RUNS[name]
    t_end = spec["t_end"]
    params = export(tmp_path, spec.get("case", name), spec["resolution"], t_end,
                    spec.get("sets"), snapshot_interval=spec["interval"],
                    snapshot_every_steps=spec["every"], log_every=0)
    check(run_sphcore(with_entries(params, tmp_path / "a.nml", output_file="a_final.hdf5",
                                   snapshot_prefix="a")))
    reference = state(tmp_path / "a_final.hdf5")
    numbered = sorted(tmp_path.glob("a_[0-9][0-9][0-9][0-9].hdf5"))
    assert len(numbered) >= 6

    # Stopped half way (an output time), continued on two threads.
    t_mid = 2 * spec["interval"]
    check(run_sphcore(with_entries(params, tmp_path / "b.nml", output_file="b_final.hdf5",
                                   snapshot_prefix="b", t_end=t_mid)))
    continued = check(run_sphcore(with_entries(
        params, tmp_path / "c.nml", ic_file="b_final.hdf5", output_file="c_final.hdf5",
        snapshot_prefix="c", restart=True), threads=2))
    assert "restart at step" in continued.stdout and "warning" not in continued.stderr
    assert_same_state(state(tmp_path / "c_final.hdf5"), reference)

    # From the initial snapshot, one written at a set time and one written
    # by step count between set times.
    picks = restart_snapshots(numbered, spec["interval"], spec["every"])
    for label, path in picks.items():
        check(run_sphcore(with_entries(
            params, tmp_path / f"r_{label}.nml", ic_file=path.name,
            output_file=f"r_{label}.hdf5", snapshot_prefix=f"r_{label}", restart=True)))
        assert_same_state(state(tmp_path / f"r_{label}.hdf5"), reference)
        last = numbered[-1]
        assert_same_state(state(tmp_path / last.name.replace("a_", f"r_{label}_")), state(last))


def test_sr_snapshot_is_readable_by_h5py_and_consistent(tmp_path):
    """The evolved variables are where the README says, with the primitives
    they define: S = Gamma w v, epsilon = Gamma w - P / N with
    w = 1 + u + P / n, n = N / Gamma (Rosswog 2010), to round-off."""
    params = export(tmp_path, "sr_shock_tube_1", 200, 0.05, log_every=1, log_file="log.csv")
    check(run_sphcore(params))
    gamma_gas = 5.0 / 3.0
    with h5py.File(tmp_path / "ic_final.hdf5", "r") as f:
        gas = f["PartType0"]
        n = gas["Masses"].shape[0]
        for name in ("CanonicalMomentum", "Coordinates", "Velocities", "Acceleration"):
            assert gas[name].shape == (n, 3), name
        assert gas["CanonicalEnergy"].shape == (n,)
        assert b"Canonical momentum per baryon" in gas["CanonicalMomentum"].attrs["Description"]
        assert f["Parameters"].attrs["physics"] == b"special-relativistic"
        assert b"physics=special-relativistic" in f["RestartData"].attrs["RunSignature"]
        v = gas["Velocities"][:, 0]
        s = gas["CanonicalMomentum"][...]
        eps = gas["CanonicalEnergy"][...]
        u, big_n, p = gas["InternalEnergy"][...], gas["Density"][...], gas["Pressure"][...]
        nu = gas["Masses"][...]
        moving = gas["IsBoundary"][...] == 0
    assert np.all(s[:, 1:] == 0.0)
    lorentz = 1.0 / np.sqrt(1.0 - v**2)
    rest = big_n / lorentz
    np.testing.assert_allclose(p, (gamma_gas - 1.0) * rest * u, rtol=1e-13)
    w = 1.0 + u + p / rest
    np.testing.assert_allclose(s[moving, 0], (lorentz * w * v)[moving], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(eps[moving], (lorentz * w - p / big_n)[moving], rtol=1e-9)
    # The log's energy is sum nu epsilon, conserved to round-off.
    with open(tmp_path / "log.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert float(rows[-1]["energy"]) == pytest.approx(np.sum(nu * eps), rel=1e-14)
    assert float(rows[-1]["momentum_x"]) == pytest.approx(np.sum(nu * s[:, 0]), rel=1e-12)
    assert max(abs(float(r["energy_change"])) for r in rows) < 1e-13


def _edit_ic(path: Path, edit) -> None:
    with h5py.File(path, "r+") as f:
        edit(f["PartType0"])


@pytest.mark.parametrize("edit, expected", [
    (lambda gas: gas["Velocities"].__setitem__((5, 0), 1.0),
     "particle 6: |v| must be below the speed of light"),
    (lambda gas: gas["Velocities"].__setitem__((7, 0), -1.5),
     "particle 8: |v| must be below the speed of light"),
    (lambda gas: gas.__delitem__("InternalEnergy"), "no dataset PartType0/InternalEnergy"),
    (lambda gas: gas["Masses"].__setitem__(3, -1.0), "particle 4: mass must be positive"),
])
def test_bad_sr_initial_conditions_are_named(tmp_path, edit, expected):
    params = export(tmp_path, "sr_shock_tube_1", 200, 0.01, log_every=0)
    _edit_ic(tmp_path / "ic.h5", edit)
    result = run_sphcore(params)
    assert result.returncode == 2, result.stdout + result.stderr
    assert "sphcore: error:" in result.stderr and expected in result.stderr
    assert "Traceback" not in result.stderr and "Backtrace" not in result.stderr
    assert not (tmp_path / "ic_final.hdf5").exists()


def test_restarts_across_physics_and_incomplete_sr_snapshots_are_refused(tmp_path):
    params = export(tmp_path, "sr_shock_tube_1", 200, 0.01, log_every=0)
    check(run_sphcore(params))
    snapshot = tmp_path / "ic_final.hdf5"

    # A relativistic snapshot restarted as a Newtonian run.
    result = run_sphcore(with_entries(params, tmp_path / "newton.nml", ic_file=snapshot.name,
                                      output_file="n.hdf5", t_end=0.02, restart=True,
                                      physics="newtonian"))
    assert result.returncode == 2
    assert "is a relativistic snapshot" in result.stderr

    # Without epsilon the snapshot cannot be read as a relativistic state.
    with h5py.File(snapshot, "r+") as f:
        del f["PartType0/CanonicalEnergy"]
    result = run_sphcore(with_entries(params, tmp_path / "again.nml", ic_file=snapshot.name,
                                      output_file="r.hdf5", t_end=0.02, restart=True))
    assert result.returncode == 2
    assert "CanonicalMomentum without PartType0/CanonicalEnergy" in result.stderr

    # Neither S nor epsilon: a Newtonian-looking snapshot, refused for a restart.
    with h5py.File(snapshot, "r+") as f:
        del f["PartType0/CanonicalMomentum"]
    result = run_sphcore(with_entries(params, tmp_path / "again.nml", ic_file=snapshot.name,
                                      output_file="r.hdf5", t_end=0.02, restart=True))
    assert result.returncode == 2
    assert "holds no PartType0/CanonicalMomentum and PartType0/CanonicalEnergy" in result.stderr
    assert not (tmp_path / "r.hdf5").exists() and not (tmp_path / "n.hdf5").exists()


@pytest.mark.parametrize("entries, expected", [
    (dict(physics="relativistic"), "unknown physics 'relativistic'"),
    (dict(gamma=2.5), "invalid options: relativistic physics needs gamma <= 2"),
    (dict(gradient="matrix"), "does not support matrix gradients"),
])
def test_bad_sr_options_are_named(tmp_path, entries, expected):
    params = export(tmp_path, "sr_shock_tube_1", 200, 0.01, log_every=0)
    result = run_sphcore(with_entries(params, tmp_path / "bad.nml", **entries))
    assert result.returncode == 2
    assert expected in result.stderr


def test_python_snapshots_of_sr_runs_hold_the_evolved_variables(tmp_path, one_thread):
    """`sphbench run` (runner.run_case) writes S and epsilon as sphcore does;
    a Newtonian run writes neither."""
    from sphbench.cases import load_case
    from sphbench.runner import run_case
    result = run_case(load_case("sr_shock_tube_1"), 1, resolution=100, threads=one_thread,
                      overrides={"t_end": 0.01}, out_dir=tmp_path / "sr")
    data = read_snapshot(tmp_path / "sr" / "snapshot_final.h5")
    p = result["simulation"].particles
    assert np.array_equal(data["CanonicalMomentum"], p.momentum)
    assert np.array_equal(data["CanonicalEnergy"], p.energy)
    run_case(load_case("sod"), 1, resolution=100, threads=one_thread,
             overrides={"t_end": 0.01}, out_dir=tmp_path / "newton")
    data = read_snapshot(tmp_path / "newton" / "snapshot_final.h5")
    assert "CanonicalMomentum" not in data and "CanonicalEnergy" not in data
