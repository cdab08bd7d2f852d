"""Tests of ``sphcore``, the standalone executable built from the same Fortran core.

sphcore reads a namelist parameter file and HDF5 initial conditions in the
SWIFT/GADGET layout, evolves them exactly as ``Simulation.run`` does and
writes the final snapshot.  The central check: for the same initial
conditions and options, sphcore and the Python package give the same
particle data bit for bit.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import h5py
import numpy as np
import pytest

from sphbench.cases import load_case
from sphbench.codes import CodeError
from sphbench.codes.sphcore import find_executable
from sphbench.core import Options, Simulation, max_threads, set_threads
from sphbench.ic_export import _namelist_value  # the writer `sphbench ic` uses
from sphbench.problems import shock_tube
from sphbench.snapshot import read_snapshot, write_snapshot

TIMEOUT = 600


def find_sphcore() -> Path | None:
    """The sphcore executable as its adapter finds it ($SPHCORE, else the
    newest meson build directory, which importing sphbench rebuilds in an
    editable install, else PATH), or None."""
    try:
        return find_executable()
    except CodeError:
        return None


SPHCORE = find_sphcore()
pytestmark = pytest.mark.skipif(
    SPHCORE is None,
    reason="sphcore is not built: no $SPHCORE, no build/*/sphcore under the repository "
           "and none on PATH (build with `pip install --no-build-isolation -e .`)")


@pytest.fixture
def one_thread():
    """Run the Python side on one thread (fast on a loaded machine), then restore."""
    previous = max_threads()
    yield 1
    set_threads(previous)


def write_namelist(path: Path, entries: dict) -> Path:
    lines = ["&sphcore"] + [f"  {key} = {_namelist_value(value)}" for key, value in entries.items()]
    path.write_text("\n".join(lines) + "\n/\n")
    return path


def run_sphcore(param_file: Path, threads: int = 1) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    return subprocess.run([str(SPHCORE), str(param_file)], capture_output=True, text=True,
                          env=env, cwd=param_file.parent, timeout=TIMEOUT)


def sod_setup(dim: int, resolution: int, options: Options | None = None, **params):
    """Particles and options of the catalogue's Sod tube (optionally changed)."""
    case = load_case("sod")
    parameters = dict(case.parameters, **params)
    if options is None:
        options = case.options(parameters, dim)
    return shock_tube.setup(parameters, options, resolution)


def option_entries(options: Options) -> dict:
    return {name: getattr(options, name) for name in Options.names()}


def prepare(tmp_path: Path, particles, options: Options, t_end: float,
            all_options: bool = True, **extra) -> Path:
    """Write the initial conditions and a parameter file; returns the latter."""
    box = tuple(float(u - l) for l, u in zip(options.lower, options.upper))
    write_snapshot(tmp_path / "ic.hdf5", particles, 0.0, {"case": "sod"}, box)
    entries = {"ic_file": "ic.hdf5", "output_file": "final.hdf5", "t_end": t_end}
    if all_options:
        entries.update(option_entries(options))
    entries.update(extra)
    return write_namelist(tmp_path / "run.nml", entries)



def restart_snapshots(numbered: list[Path], interval: float, every: int) -> dict[str, Path]:
    """Among a run's numbered snapshots, the first of each kind a restart must
    handle: the initial one (step 0), one written at a set time (a multiple of
    ``interval``) and one written by step count (every ``every`` steps) between
    two set times."""
    picks: dict[str, Path] = {}
    for path in numbered:
        with h5py.File(path, "r") as f:
            step = int(f["RestartData"].attrs["Step"])
            t = f["Header"].attrs["Time"][0]
        on_time = np.isclose(t / interval, round(t / interval))
        if step == 0:
            picks.setdefault("initial", path)
        elif on_time and step % every != 0:
            picks.setdefault("set_time", path)
        elif not on_time:
            picks.setdefault("step_count", path)
    assert set(picks) == {"initial", "set_time", "step_count"}, numbered
    return picks

def assert_bit_identical(snapshot: dict, particles, time: float) -> None:
    assert snapshot["Time"] == time
    pairs = {
        "Coordinates": particles.x, "Velocities": particles.v,
        "InternalEnergy": particles.u, "Density": particles.rho,
        "SmoothingLength": particles.h, "Pressure": particles.pressure,
        "ViscosityAlpha": particles.alpha, "Masses": particles.mass,
    }
    for name, expected in pairs.items():
        got = snapshot[name]
        assert got.shape == expected.shape, name
        if not np.array_equal(got, expected):
            worst = np.max(np.abs(got - expected))
            pytest.fail(f"{name} differs between sphcore and Python (max |diff| = {worst:.3e})")
    np.testing.assert_array_equal(snapshot["IsBoundary"], particles.frozen)


#: Option sets for the bit-for-bit comparison: the catalogue's Sod case and
#: variants that exercise every name-to-id translation and the boundaries.
VARIANTS = {
    "sod-1d": dict(dim=1, resolution=200, t_end=0.2),
    "switches-mirror-1d": dict(
        dim=1, resolution=200, t_end=0.1, wall="mirror",
        options=dict(formulation="vanilla", kernel="WendlandC4", av_switch="cullen-dehnen",
                     cond_switch="price2008", alpha=0.7, alpha_min=0.05, courant=0.2,
                     reconstruction="none")),
    "morris-monaghan-1d": dict(
        dim=1, resolution=200, t_end=0.1,
        options=dict(kernel="M5", av_switch="morris-monaghan", alpha_min=0.2, av_decay=0.2,
                     beta=1.5, alpha_u=0.5, eta=1.3, force_factor=0.3)),
    "entropy-noise-1d": dict(
        dim=1, resolution=200, t_end=0.1,
        options=dict(kernel="WendlandC6", eta=2.2, av_switch="entropy-noise", alpha_min=0.0,
                     cond_switch="price2008")),
    "rosswog2020-1d": dict(
        dim=1, resolution=200, t_end=0.1,
        options=dict(kernel="WendlandC6", eta=2.2, av_switch="rosswog2020", alpha_min=0.1,
                     reconstruction="van-leer")),
    "wendland-2d": dict(dim=2, resolution=24, t_end=0.05,
                        options=dict(kernel="WendlandC2", eta=1.3)),
    "m4-3d": dict(dim=3, resolution=12, t_end=0.03, options=dict(kernel="M4", eta=1.2)),
}


@pytest.mark.parametrize("name", list(VARIANTS))
def test_sphcore_matches_python_bit_for_bit(tmp_path, one_thread, name):
    variant = dict(VARIANTS[name])
    dim, t_end = variant["dim"], variant["t_end"]
    case = load_case("sod")
    parameters = dict(case.parameters, wall=variant.get("wall", "frozen"))
    options = case.options(parameters, dim).with_(**variant.get("options", {}))
    particles, options = shock_tube.setup(parameters, options, variant["resolution"])
    param_file = prepare(tmp_path, particles, options, t_end, log_every=10)

    sim = Simulation(particles, options, threads=one_thread)
    sim.run(t_end)
    assert sim.steps > 0

    result = run_sphcore(param_file)
    assert result.returncode == 0, result.stderr
    assert f"{sim.steps} steps" in result.stdout
    assert_bit_identical(read_snapshot(tmp_path / "final.hdf5"), particles, sim.time)


def test_defaults_are_those_of_python_options(tmp_path, one_thread):
    """A parameter file with only the run keys behaves like Options()."""
    options = Options(ndim=1)
    particles, options = sod_setup(1, 160, options)
    assert options == Options(ndim=1)  # the 1D tube with frozen walls needs no boundary
    param_file = prepare(tmp_path, particles, options, 0.05, all_options=False)
    assert "kernel" not in param_file.read_text()

    sim = Simulation(particles, options, threads=one_thread)
    sim.run(0.05)
    result = run_sphcore(param_file)
    assert result.returncode == 0, result.stderr
    assert_bit_identical(read_snapshot(tmp_path / "final.hdf5"), particles, sim.time)


def test_result_does_not_depend_on_thread_count(tmp_path):
    particles, options = sod_setup(1, 200)
    # pairs_per_thread = 0: a tube this small would otherwise step on one thread.
    param_file = prepare(tmp_path, particles, options.with_(pairs_per_thread=0.0), 0.05)
    snapshots = []
    for threads in (1, 2):
        result = run_sphcore(param_file, threads=threads)
        assert result.returncode == 0, result.stderr
        assert f"with {threads} OpenMP thread" in result.stdout
        snapshots.append(read_snapshot(tmp_path / "final.hdf5"))
    for name in ("Coordinates", "Velocities", "InternalEnergy", "Density", "SmoothingLength"):
        assert np.array_equal(snapshots[0][name], snapshots[1][name]), name


def test_snapshot_has_the_swift_layout(tmp_path):
    particles, options = sod_setup(1, 100)
    param_file = prepare(tmp_path, particles, options, 0.02)
    result = run_sphcore(param_file)
    assert result.returncode == 0, result.stderr
    assert "wrote final.hdf5" in result.stdout
    n = particles.n

    path = tmp_path / "final.hdf5"
    assert h5py.is_hdf5(path)
    with h5py.File(path, "r") as f:
        assert {"Header", "Parameters", "PartType0"} <= set(f)
        header = f["Header"].attrs
        # One-element arrays, as SWIFT writes them (swiftsimio reads item [0]).
        np.testing.assert_array_equal(header["Dimension"], [1])
        np.testing.assert_array_equal(header["Time"], [0.02])
        np.testing.assert_array_equal(header["Scale-factor"], [1.0])
        assert list(header["NumPart_ThisFile"]) == [n, 0, 0, 0, 0, 0]
        assert header["NumPart_ThisFile"].dtype == np.uint64
        assert list(header["NumPart_Total"]) == [n, 0, 0, 0, 0, 0]
        assert list(header["NumPart_Total_HighWord"]) == [0] * 6
        np.testing.assert_array_equal(header["BoxSize"], [1.0, 1.0, 1.0])
        np.testing.assert_array_equal(header["MassTable"], np.zeros(6))
        assert int(header["NumFilesPerSnapshot"]) == 1
        for key in ("Redshift", "Flag_Entropy_ICs"):
            assert key in header
        assert {"Units", "Cosmology", "Code"} <= set(f)
        assert f["Units"].attrs["Unit length in cgs (U_L)"][0] == 1.0
        assert f["Cosmology"].attrs["Cosmological run"][0] == 0

        gas = f["PartType0"]
        for name in ("Coordinates", "Velocities"):
            assert gas[name].shape == (n, 3)
            assert gas[name].dtype == np.float64
            assert np.all(gas[name][:, 1:] == 0.0)  # zero-padded in 1D
        for name in ("Masses", "Density", "InternalEnergy", "SmoothingLength", "Pressure",
                     "ViscosityAlpha", "InternalEnergyRate", "VelocityDivergence",
                     "GradHTerm", "SoundSpeed", "ConductivityAlpha"):
            assert gas[name].shape == (n,)
            assert gas[name].dtype == np.float64
        assert gas["Acceleration"].shape == (n, 3)
        # SWIFT's unit attributes: a 1D density is mass / length.
        assert gas["Density"].attrs["U_L exponent"][0] == -1.0
        assert gas["Density"].attrs["U_M exponent"][0] == 1.0
        assert gas["Velocities"].attrs["U_t exponent"][0] == -1.0
        assert gas["ParticleIDs"].dtype == np.uint64
        np.testing.assert_array_equal(gas["ParticleIDs"][...], np.arange(1, n + 1))
        assert gas["IsBoundary"].dtype == np.int32
        np.testing.assert_array_equal(gas["IsBoundary"][...], particles.frozen)

        parameters = f["Parameters"].attrs
        assert parameters["kernel"].decode() == options.kernel
        assert float(parameters["gamma"]) == options.gamma
        assert int(parameters["steps"]) > 0
        np.testing.assert_array_equal(parameters["upper"], options.upper)

    data = read_snapshot(path)  # the package's own reader
    assert data["Dimension"] == 1 and data["Coordinates"].shape == (n, 1)
    # Written under a temporary name and renamed: nothing else is left behind.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["final.hdf5", "ic.hdf5", "run.nml"]


def test_unknown_key_is_an_error_naming_it(tmp_path):
    particles, options = sod_setup(1, 100)
    param_file = prepare(tmp_path, particles, options, 0.02, courant_number=0.3)
    result = run_sphcore(param_file)
    assert result.returncode == 2
    assert "courant_number" in result.stderr
    assert "run.nml" in result.stderr
    assert not (tmp_path / "final.hdf5").exists()


def test_malformed_value_is_an_error_naming_the_key(tmp_path):
    param_file = tmp_path / "run.nml"
    param_file.write_text("&sphcore\n  ic_file = 'ic.hdf5'\n  eta = 1.2x\n/\n")
    result = run_sphcore(param_file)
    assert result.returncode == 2
    assert "eta" in result.stderr and "line 3" in result.stderr


@pytest.mark.parametrize("key, value, expected", [
    ("kernel", "M7", "unknown kernel 'M7'"),
    ("av_switch", "balsara", "unknown av_switch 'balsara'"),
    ("boundary", ("open", "closed", "open"), "unknown boundary 'closed'"),
    ("eta", -1.0, "eta must be positive"),
    ("ndim", 2, "Dimension = 1"),
    ("reorder_every", -1, "reorder_every must be >= 0"),
])
def test_invalid_option_is_an_input_error(tmp_path, key, value, expected):
    particles, options = sod_setup(1, 100)
    param_file = prepare(tmp_path, particles, options, 0.02, **{key: value})
    result = run_sphcore(param_file)
    assert result.returncode == 2
    assert expected in result.stderr


def test_missing_ic_file_is_a_clear_error(tmp_path):
    param_file = write_namelist(tmp_path / "run.nml", {
        "ic_file": "no_such_ic.hdf5", "output_file": "final.hdf5", "t_end": 0.1})
    result = run_sphcore(param_file)
    assert result.returncode == 2
    assert "initial conditions" in result.stderr
    assert "no_such_ic.hdf5" in result.stderr
    assert "Backtrace" not in result.stderr


def test_ic_file_that_is_not_hdf5_is_a_clear_error(tmp_path):
    (tmp_path / "ic.hdf5").write_text("not hdf5\n")
    param_file = write_namelist(tmp_path / "run.nml", {
        "ic_file": "ic.hdf5", "output_file": "final.hdf5", "t_end": 0.1})
    result = run_sphcore(param_file)
    assert result.returncode == 2
    assert "not an HDF5 file" in result.stderr


def test_usage_errors(tmp_path):
    no_arguments = subprocess.run([str(SPHCORE)], capture_output=True, text=True,
                                  timeout=TIMEOUT)
    assert no_arguments.returncode == 2
    assert "usage: sphcore PARAMFILE" in no_arguments.stderr
    missing = run_sphcore(tmp_path / "absent.nml")
    assert missing.returncode == 2
    assert "absent.nml" in missing.stderr
    empty = tmp_path / "empty.nml"
    empty.write_text("! no group here\n")
    result = run_sphcore(empty)
    assert result.returncode == 2
    assert "no &sphcore namelist group" in result.stderr


@pytest.mark.parametrize("key, value", [("output_file", "missing_dir/final.hdf5"),
                                        ("snapshot_prefix", "missing_dir/snapshot")])
def test_unwritable_output_is_an_input_error_before_the_run(tmp_path, key, value):
    particles, options = sod_setup(1, 100)
    param_file = prepare(tmp_path, particles, options, 0.01, snapshot_every_steps=1,
                         **{key: value})
    result = run_sphcore(param_file)
    assert result.returncode == 2
    assert f"{key} {value}: no directory missing_dir" in result.stderr
    assert "step" not in result.stdout  # refused before the first step
    assert not (tmp_path / "missing_dir").exists()
