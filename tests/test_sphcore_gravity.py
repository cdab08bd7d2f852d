"""sphcore with gravity: self-gravity, an external potential and sinks with
accretion give the Python path's particle and sink data bit for bit, a
restart continues them bit for bit (PartType5 holds the sinks' whole
state), a run of point masses alone works, and bad gravity input is an
error naming it."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from sphbench.core import Options, Particles, PointMasses, Simulation
from sphbench.ic_export import namelist_text
from sphbench.snapshot import write_snapshot
from test_sphcore import SPHCORE, option_entries, run_sphcore

pytestmark = pytest.mark.skipif(SPHCORE is None, reason="sphcore is not built")

GAS_FIELDS = ("Coordinates", "Velocities", "Masses", "InternalEnergy", "SmoothingLength",
              "Density", "Acceleration", "Potentials")
SINK_FIELDS = ("Coordinates", "Velocities", "Acceleration", "Masses", "AngularMomenta",
               "PendingTorques", "Potentials")


def _cloud_and_sinks(n=500, seed=4):
    """A rotating cloud falling onto two sinks, in the field of a third mass."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 3)) * 0.25
    v = np.cross([0.0, 0.0, 1.0], x) + rng.normal(size=(n, 3)) * 0.05
    particles = Particles.create(x, v, mass=0.1 / n, u=0.01, rho=1.0, eta=1.2)
    sinks = PointMasses.create([[0.02, 0, 0], [-0.3, 0.1, 0]], [[0, 0.05, 0], [0, -0.2, 0]],
                               [1.0, 0.2], radius=[0.08, 0.03], softening=[0.04, 0.02])
    options = Options(ndim=3, self_gravity="tree", opening_angle=0.6, av_switch="cullen-dehnen",
                      external_potential="point-mass", potential_mass=0.5,
                      potential_centre=(3.0, 0.0, 0.0))
    return particles, sinks, options


def _write(tmp_path: Path, particles, sinks, options, t_end, name="run.nml", **extra) -> Path:
    """ic.hdf5 and a parameter file `name` with every option and `extra`."""
    write_snapshot(tmp_path / "ic.hdf5", particles, 0.0, {"case": "gravity"}, sinks=sinks)
    entries = dict(option_entries(options), ic_file="ic.hdf5", output_file="final.hdf5",
                   t_end=t_end, log_every=0)
    entries.update(extra)
    path = tmp_path / name
    path.write_text(namelist_text(entries))
    return path


def _state(path: Path) -> dict:
    with h5py.File(path, "r") as f:
        gas = f["PartType0"]
        order = np.argsort(gas["ParticleIDs"][...], kind="stable")
        state = {f"gas/{k}": gas[k][...][order] for k in GAS_FIELDS}
        state["gas/ParticleIDs"] = gas["ParticleIDs"][...][order]
        if "PartType5" in f:
            state.update({f"sink/{k}": f["PartType5"][k][...] for k in SINK_FIELDS})
        state["Time"] = f["Header"].attrs["Time"][0]
    return state


def _check(result):
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr
    return result


@pytest.mark.parametrize("symmetric_steps", [0, 1])
def test_python_and_sphcore_agree_bit_for_bit_with_gravity_and_accretion(tmp_path,
                                                                           symmetric_steps):
    """With time-symmetric steps too: sphcore's trial steps are Python's."""
    particles, sinks, options = _cloud_and_sinks()
    options = options.with_(symmetric_steps=symmetric_steps)
    t_end = 0.15
    _check(run_sphcore(_write(tmp_path, particles, sinks, options, t_end), threads=2))
    got = _state(tmp_path / "final.hdf5")

    simulation = Simulation(particles, options, sinks=sinks, threads=1)
    simulation.run(t_end)
    p = simulation.particles
    order = np.argsort(simulation.original_index)
    assert len(simulation.accretions) > 20            # accretion happened
    np.testing.assert_array_equal(got["gas/ParticleIDs"], simulation.original_index[order] + 1)
    pad = lambda a: np.pad(a, ((0, 0), (0, 3 - a.shape[1])))   # noqa: E731
    expected = {"gas/Coordinates": pad(p.x)[order], "gas/Velocities": pad(p.v)[order],
                "gas/Masses": p.mass[order], "gas/InternalEnergy": p.u[order],
                "gas/SmoothingLength": p.h[order], "gas/Density": p.rho[order],
                "gas/Acceleration": pad(p.acc)[order], "gas/Potentials": p.potential[order],
                "sink/Coordinates": simulation.sinks.x, "sink/Velocities": simulation.sinks.v,
                "sink/Acceleration": simulation.sinks.acc, "sink/Masses": simulation.sinks.mass,
                "sink/AngularMomenta": simulation.sinks.spin,
                "sink/PendingTorques": simulation.sinks.torque,
                "sink/Potentials": simulation.sinks.potential}
    for key, value in expected.items():
        np.testing.assert_array_equal(got[key], value, err_msg=key)


@pytest.mark.parametrize("symmetric_steps", [0, 1])
def test_restart_with_sinks_is_bit_for_bit(tmp_path, symmetric_steps):
    particles, sinks, options = _cloud_and_sinks(n=300, seed=9)
    options = options.with_(symmetric_steps=symmetric_steps)
    common = dict(snapshot_interval=0.05)
    _check(run_sphcore(_write(tmp_path, particles, sinks, options, 0.15, name="a.nml",
                              output_file="a.hdf5", snapshot_prefix="a", **common)))
    _check(run_sphcore(_write(tmp_path, particles, sinks, options, 0.1, name="b.nml",
                              output_file="b.hdf5", snapshot_prefix="b", **common)))
    restarted = _check(run_sphcore(_write(tmp_path, particles, sinks, options, 0.15,
                                          name="c.nml", ic_file="b.hdf5", output_file="c.hdf5",
                                          snapshot_prefix="c", restart=True, **common),
                                   threads=2))
    assert "restart at step" in restarted.stdout and "warning" not in restarted.stderr
    reference, again = _state(tmp_path / "a.hdf5"), _state(tmp_path / "c.hdf5")
    assert set(reference) == set(again)
    for key in reference:
        np.testing.assert_array_equal(again[key], reference[key], err_msg=key)


def test_point_masses_alone(tmp_path):
    """A Kepler binary with no gas: the snapshots hold an empty PartType0."""
    sinks = PointMasses.create([[-0.5, 0, 0], [0.5, 0, 0]], [[0, -0.5, 0], [0, 0.5, 0]],
                               [0.5, 0.5])
    options = Options(ndim=3, orbit_factor=0.01)
    result = _check(run_sphcore(_write(tmp_path, Particles.empty(3), sinks, options, 6.0,
                                       log_every=10, log_file="log.csv")))
    # Every step is limited by the binary's orbit criterion.
    limited = result.stdout.split("steps limited by")[1]
    assert "courant 0, force 0, gravity " in limited
    assert int(limited.split("gravity ")[1].split(",")[0]) > 100
    simulation = Simulation(Particles.empty(3), options, sinks=sinks.copy())
    simulation.run(6.0)
    with h5py.File(tmp_path / "final.hdf5", "r") as f:
        assert f["PartType0/Coordinates"].shape == (0, 3)
        np.testing.assert_array_equal(f["PartType5/Coordinates"][...], simulation.sinks.x)
    log = (tmp_path / "log.csv").read_text().splitlines()
    assert log[0].endswith("dt_gravity,potential_energy,sinks,accreted")
    energies = [float(row.split(",")[16]) for row in log[1:]]
    assert max(abs(e / energies[0] - 1) for e in energies) < 1e-5


@pytest.mark.parametrize("entries,text", [
    (dict(self_gravity="fmm"), "unknown self_gravity 'fmm'; known: none, tree"),
    (dict(self_gravity="tree", opening_angle=1.5), "opening_angle must be in [0, 1)"),
    (dict(softening="fixed"), "softening = fixed needs softening_length > 0"),
    (dict(external_potential="paczynski-wiita"), "schwarzschild_radius > 0"),
    (dict(external_potential="kerr"), "unknown external_potential 'kerr'"),
])
def test_bad_gravity_keys_are_errors(tmp_path, entries, text):
    particles, sinks, options = _cloud_and_sinks(n=50)
    path = _write(tmp_path, particles, sinks, Options(ndim=3), 0.1, **entries)
    result = run_sphcore(path)
    assert result.returncode == 2
    assert text in result.stderr


def test_a_sink_inside_another_is_an_error(tmp_path):
    particles, _, options = _cloud_and_sinks(n=50)
    sinks = PointMasses.create([[0, 0, 0], [0.01, 0, 0]], np.zeros((2, 3)), [1.0, 1.0],
                               radius=[0.05, 0.05])
    result = run_sphcore(_write(tmp_path, particles, sinks, options, 0.1))
    assert result.returncode == 2
    assert "lies inside the accretion radius of sink" in result.stderr
