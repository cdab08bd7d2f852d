"""The field's readers load the snapshots that sphbench and sphcore write:
yt (through sphbench's frontend, found by its entry point) and swiftsimio,
in 1D, 2D and 3D; positions, density and time as written."""

import h5py
import numpy as np
import pytest

from sphbench.cases import load_case
from sphbench.codes import run_with_code
from sphbench.runner import run_case
from test_sphcore import SPHCORE

yt = pytest.importorskip("yt")
swiftsimio = pytest.importorskip("swiftsimio")

# (case, dimension, resolution, overrides): open walls in 1D, a periodic
# square in 2D, a tube periodic across and walled along in 3D.
RUNS = [
    ("sod", 1, 200, {"t_end": 0.05}),
    ("gresho", 2, 16, {"t_end": 0.05}),
    ("sod_cubic", 3, 16, {"t_end": 0.02}),
]


def _snapshot(writer, tmp_path, name, dim, resolution, overrides):
    case = load_case(name)
    if writer == "sphbench":
        result = run_case(case, dim, resolution=resolution, overrides=overrides,
                          out_dir=tmp_path, threads=1)
        return tmp_path / "snapshot_final.h5", result["simulation"].options
    if SPHCORE is None:
        pytest.skip("sphcore is not built")
    run_with_code(case, dim, "sphcore", resolution=resolution, overrides=overrides,
                  out_dir=tmp_path, threads=1, executable=str(SPHCORE))
    python = run_case(case, dim, resolution=resolution, overrides=overrides, threads=1)
    return tmp_path / "sphcore" / "ic_final.hdf5", python["simulation"].options


@pytest.mark.parametrize("writer", ["sphbench", "sphcore"])
@pytest.mark.parametrize("name,dim,resolution,overrides", RUNS,
                         ids=[f"{r[0]}-{r[1]}d" for r in RUNS])
def test_yt_and_swiftsimio_load_our_snapshots(tmp_path, writer, name, dim, resolution,
                                              overrides):
    path, options = _snapshot(writer, tmp_path, name, dim, resolution, overrides)
    with h5py.File(path, "r") as f:
        assert f["Code"].attrs["Code"] in (writer, writer.encode())
        positions = f["PartType0/Coordinates"][...]
        density = f["PartType0/Density"][...]
        time = float(f["Header"].attrs["Time"][0])
    assert time == pytest.approx(overrides["t_end"], rel=0, abs=1e-12)

    ds = yt.load(str(path))
    assert type(ds).__name__ == "SphbenchDataset"
    assert ds.dimensionality == dim
    assert float(ds.current_time.to("code_time")) == time
    data = ds.all_data()
    # yt reads the particles in its own order: compare them sorted by id.
    order = np.argsort(np.asarray(data["PartType0", "ParticleIDs"]))
    np.testing.assert_array_equal(
        np.asarray(data["PartType0", "Coordinates"].to("code_length"))[order], positions)
    np.testing.assert_array_equal(
        np.asarray(data["PartType0", "Density"])[order], density)
    # Every particle is inside yt's domain; a periodic axis is the box.
    assert np.all(positions >= np.asarray(ds.domain_left_edge)) and \
        np.all(positions <= np.asarray(ds.domain_right_edge))
    for axis in range(dim):
        periodic = options.boundary[axis] == "periodic"
        assert ds.periodicity[axis] == periodic
        if periodic:
            assert float(ds.domain_left_edge[axis]) == options.lower[axis]
            assert float(ds.domain_right_edge[axis]) == options.upper[axis]

    snapshot = swiftsimio.load(str(path))
    assert float(snapshot.metadata.time) == time
    assert int(snapshot.metadata.dimension) == dim
    np.testing.assert_array_equal(np.asarray(snapshot.gas.coordinates), positions)
    np.testing.assert_array_equal(np.asarray(snapshot.gas.density), density)


def test_yt_leaves_other_files_to_other_frontends(tmp_path):
    """A GADGET-layout file that is not ours is not claimed by our frontend."""
    from sphbench.yt_frontend import SphbenchDataset

    path = tmp_path / "other.hdf5"
    with h5py.File(path, "w") as f:
        f.create_group("Header").attrs["BoxSize"] = 1.0
        f.create_group("Code").attrs["Code"] = "SomeOtherCode"
    assert not SphbenchDataset._is_valid(str(path))
    (tmp_path / "text.hdf5").write_text("not HDF5")
    assert not SphbenchDataset._is_valid(str(tmp_path / "text.hdf5"))


def test_yt_loads_point_masses(tmp_path):
    """The sinks of PartType5 are inside yt's domain and read as written."""
    from sphbench.ic_export import export

    path = tmp_path / "ic.hdf5"
    export("kepler_binary", path)
    with h5py.File(path, "r") as f:
        sinks = f["PartType5/Coordinates"][...]
    ds = yt.load(str(path))
    data = ds.all_data()
    order = np.argsort(np.asarray(data["PartType5", "ParticleIDs"]))
    np.testing.assert_array_equal(np.asarray(data["PartType5", "Coordinates"])[order], sinks)
    assert np.all(sinks > np.asarray(ds.domain_left_edge))
    assert np.all(sinks < np.asarray(ds.domain_right_edge))
