"""`sphbench score`: a snapshot scored by the case's own analysis gives the
metrics and gates of the run that wrote it, whichever code wrote it (here
`sphbench run` and sphcore), and a snapshot that cannot be scored is an
error naming what is missing."""

import json
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest

from sphbench.cases import load_case
from sphbench.runner import run_case
from sphbench.score import SnapshotError, score
from test_sphcore import SPHCORE


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "sphbench", *args], capture_output=True,
                          text=True, timeout=300, cwd=cwd)


@pytest.mark.parametrize("name,dim,resolution,overrides", [
    ("sod", 1, None, {}),
    ("gresho", 2, 16, {"t_end": 0.1}),
    ("sedov_3d", 3, 12, {"t_end": 0.02}),
    ("sr_shock_tube_1", 1, 200, {"t_end": 0.1}),
    ("sr_square", 2, 40, {"t_end": 0.01}),
])
def test_score_of_a_run_snapshot_reproduces_the_run(tmp_path, name, dim, resolution, overrides):
    case = load_case(name)
    run = run_case(case, dim, resolution=resolution, overrides=overrides, out_dir=tmp_path,
                   threads=1)
    scored = score(case, tmp_path / "snapshot_final.h5", dim, resolution=resolution,
                   overrides=overrides, out_dir=tmp_path / "score")
    assert scored["metrics"] == run["metrics"]
    assert scored["gates"] == run["gates"] and scored["gated"] == run["gated"]
    assert scored["t_end"] == run["t_end"]
    for key, change in run["conservation"].items():
        assert scored["conservation"][key] == pytest.approx(change, rel=1e-12, abs=1e-15)
    written = json.loads((tmp_path / "score" / "result.json").read_text())
    assert written["metrics"] == pytest.approx(run["metrics"], rel=0, abs=0)


@pytest.mark.skipif(SPHCORE is None, reason="sphcore is not built")
def test_score_of_a_sphcore_snapshot_equals_the_python_run(tmp_path):
    """sphcore's final snapshot of the catalogue's 1D Sod, scored: the same
    metrics, bit for bit, as the Python run (the same core), and the gates hold."""
    assert _cli("ic", "sod", "--dim", "1", "--out", "ic.hdf5", "--namelist", "run.nml",
                cwd=tmp_path).returncode == 0
    ran = subprocess.run([str(SPHCORE), "run.nml"], capture_output=True, text=True,
                         cwd=tmp_path, timeout=300)
    assert ran.returncode == 0, ran.stderr
    result = _cli("score", "sod", "ic_final.hdf5", "--dim", "1", "--out", "scored",
                  cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    scored = json.loads((tmp_path / "scored" / "result.json").read_text())
    python = run_case(load_case("sod"), 1, threads=1)
    assert scored["metrics"] == python["metrics"]
    assert scored["passed"] and len(scored["gates"]) == 3


def test_rows_in_another_order_score_the_same(tmp_path):
    """The rows are taken in ParticleID order, so a file whose rows are
    permuted (sphcore on several ranks writes them rank by rank) scores to
    the same metrics, bit for bit."""
    case = load_case("sedov_3d")
    run = run_case(case, 3, resolution=12, overrides={"t_end": 0.02}, out_dir=tmp_path,
                   threads=1)
    permuted = tmp_path / "permuted.h5"
    shutil.copy(tmp_path / "snapshot_final.h5", permuted)
    with h5py.File(permuted, "a") as f:
        gas = f["PartType0"]
        order = np.random.default_rng(5).permutation(len(gas["ParticleIDs"]))
        for name in gas:
            gas[name][...] = gas[name][...][order]
    scored = score(case, permuted, 3, resolution=12, overrides={"t_end": 0.02})
    assert scored["metrics"] == run["metrics"]


def test_units_are_taken_from_the_file(tmp_path):
    """A snapshot in other units (/Units as SWIFT writes them) scores as the
    same run in the case's: here lengths in units of 2 cm, masses of 3 g,
    times of 0.5 s, every field and the time divided accordingly."""
    case = load_case("sod")
    run = run_case(case, 1, resolution=160, overrides={"t_end": 0.05}, out_dir=tmp_path)
    original = tmp_path / "snapshot_final.h5"
    scaled = tmp_path / "scaled.h5"
    shutil.copy(original, scaled)
    from sphbench.score import unit_factors
    length, mass, clock = 2.0, 3.0, 0.5
    factors = unit_factors(length, mass, clock, 1)
    with h5py.File(scaled, "a") as f:
        for key, value in (("Unit length in cgs (U_L)", length), ("Unit mass in cgs (U_M)", mass),
                           ("Unit time in cgs (U_t)", clock)):
            f["Units"].attrs[key] = np.array([value])
        for name, factor in factors.items():
            if name in f["PartType0"]:
                f["PartType0"][name][...] = f["PartType0"][name][...] / factor
        f["Header"].attrs["Time"] = f["Header"].attrs["Time"] / clock
    scored = score(case, scaled, 1, resolution=160, overrides={"t_end": 0.05})
    assert scored["t_end"] == pytest.approx(run["t_end"], rel=1e-15)
    for metric, value in run["metrics"].items():
        assert scored["metrics"][metric] == pytest.approx(value, rel=1e-12), metric
    with h5py.File(scaled, "a") as f:
        f["Units"].attrs["Unit time in cgs (U_t)"] = np.array([-1.0])
    with pytest.raises(SnapshotError, match="is not a positive number"):
        score(case, scaled, 1, resolution=160)


def test_snapshots_that_cannot_be_scored(tmp_path):
    case = load_case("sod")
    run_case(case, 1, resolution=160, overrides={"t_end": 0.01}, out_dir=tmp_path)
    snapshot = tmp_path / "snapshot_final.h5"
    with pytest.raises(SnapshotError, match="is 1-D, the case was asked in 2-D"):
        score(case, snapshot, 2, resolution=100)
    # A Newtonian snapshot is not a special-relativistic run, nor the reverse.
    with pytest.raises(SnapshotError, match="needs PartType0/CanonicalMomentum, "
                                            "CanonicalEnergy, which the file lacks"):
        score(load_case("sr_shock_tube_1"), snapshot, 1, resolution=200)
    relativistic = tmp_path / "relativistic.h5"
    shutil.copy(snapshot, relativistic)
    with h5py.File(relativistic, "a") as f:
        f["PartType0/CanonicalEnergy"] = f["PartType0/InternalEnergy"][...]
    with pytest.raises(SnapshotError, match="holds special-relativistic variables "
                                            r"\(CanonicalEnergy\), but the case is Newtonian"):
        score(case, relativistic, 1, resolution=160)
    broken = tmp_path / "no_density.h5"
    shutil.copy(snapshot, broken)
    with h5py.File(broken, "a") as f:
        del f["PartType0/Density"]
        del f["Header"].attrs["Time"]
    with pytest.raises(SnapshotError, match="attribute 'Time'"):
        score(case, broken, 1, resolution=160)
    with h5py.File(broken, "a") as f:
        f["Header"].attrs["Time"] = 0.01
    with pytest.raises(SnapshotError, match="needs PartType0/Density, which the file lacks"):
        score(case, broken, 1, resolution=160)
    with pytest.raises(SnapshotError, match="time series"):
        score(load_case("kh_triggered"), snapshot, 2)
    text = tmp_path / "text.h5"
    text.write_text("not HDF5\n")
    result = _cli("score", "sod", str(text), "--dim", "1")
    assert result.returncode == 2 and "is neither an HDF5 snapshot" in result.stderr
    assert "nor a PHANTOM dump" in result.stderr
    assert "Traceback" not in result.stderr
