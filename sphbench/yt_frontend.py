"""A yt frontend for the snapshots that sphbench and sphcore write.

Our files have SWIFT's layout (``sphbench.snapshot``), but yt's SWIFT frontend
accepts only files whose ``/Header`` says ``Code = "SWIFT"``, and its GADGET
frontend fails on the three-valued ``BoxSize``.  Rather than claim to be
SWIFT, this frontend recognises our own writers (``/Code`` attribute ``Code``
is ``sphbench`` or ``sphcore``) and reads the data with yt's SWIFT reader,
which the layout shares.  It is a subclass of yt's GADGET-HDF5 dataset (our
layout is a dialect of that one, as SWIFT's is), so that yt, which takes the
most specialised of the frontends that accept a file, picks it over the
generic GADGET one.  yt finds it through the ``yt.frontends`` entry point
(pyproject.toml), so ``yt.load(snapshot)`` works once sphbench is installed.

The domain comes from ``/Parameters`` ``lower``, ``upper`` and ``boundary``
(both writers record them): a periodic axis is the box itself, an open or
mirror axis is widened to hold every particle with its kernel support (yt
drops particles outside the domain; wall particles of a shock tube sit
outside the nominal box), and the unused axes of a 1D or 2D run are the
unit interval around the zero coordinate.

Not mapped: yt's SPH-kernel operations (slices, projections) take
``SmoothingLength`` as the radius of the kernel's support, whereas ours is h
with a support of 2h to 3h depending on the kernel; particle fields (positions,
density, ...) and the time are read as written.
"""

from __future__ import annotations

import json

import h5py
import numpy as np
from yt.frontends.gadget.data_structures import GadgetHDF5Dataset
from yt.frontends.sph.data_structures import SPHDataset, SPHParticleIndex
from yt.frontends.swift.data_structures import SwiftDataset, SwiftParticleFile
from yt.frontends.swift.fields import SwiftFieldInfo

WRITERS = ("sphbench", "sphcore")


def _text(value) -> str:
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.ndarray) and value.dtype.kind in "SO":
        return _text(value.reshape(-1)[0])
    return str(value)


def _scalar(value) -> float:
    return float(np.asarray(value).reshape(-1)[0])


def _writer(filename) -> str | None:
    """The writer named in ``/Code``, or None for a file that is not ours."""
    try:
        with h5py.File(filename, mode="r") as handle:
            if "Code" not in handle or "Header" not in handle:
                return None
            return _text(handle["Code"].attrs.get("Code", b""))
    except (OSError, KeyError, ValueError):
        return None


def domain(filename) -> tuple[np.ndarray, np.ndarray, list[bool]]:
    """Left and right edges (three values each) and periodicity of the box
    of a snapshot (see the module's docstring)."""
    with h5py.File(filename, mode="r") as handle:
        header = handle["Header"].attrs
        parameters = handle["Parameters"].attrs
        ndim = int(_scalar(header["Dimension"]))
        box = np.broadcast_to(np.asarray(header["BoxSize"], dtype=np.float64).reshape(-1),
                              (3,)).copy()
        lower = np.asarray(parameters.get("lower", np.zeros(3)), dtype=np.float64).reshape(-1)
        upper = np.asarray(parameters.get("upper", lower + box), dtype=np.float64).reshape(-1)
        # Both writers record it as JSON text (sphbench.snapshot, io_hdf5.f90).
        boundary = json.loads(_text(parameters.get("boundary", '["open", "open", "open"]')))
        gas = handle["PartType0"]
        positions = [gas["Coordinates"][...]]
        reach = float(np.max(gas["SmoothingLength"][...], initial=0.0))
        if "PartType5" in handle and "Coordinates" in handle["PartType5"]:
            sinks = handle["PartType5"]
            positions.append(sinks["Coordinates"][...])
            # A sink reaches as far as its accretion radius or softening.
            for name in ("AccretionRadii", "Softenings"):
                if name in sinks:
                    reach = max(reach, float(np.max(sinks[name][...], initial=0.0)))
    positions = np.concatenate(positions)
    left, right = lower.copy(), upper.copy()
    periodic = []
    for axis in range(3):
        if axis >= ndim:
            left[axis], right[axis] = -0.5, 0.5
            periodic.append(False)
        elif boundary[axis] == "periodic":
            periodic.append(True)
        else:
            # Kernel support of M6/C6 is up to 3h: keep every particle's
            # smoothing sphere inside the domain (and a point mass, which
            # has none, off its edge).
            margin = 3.0 * reach if reach > 0 else 1e-6 * max(float(np.ptp(
                positions[:, axis])) if positions.size else 0.0, 1.0)
            if positions.size:
                left[axis] = min(left[axis], positions[:, axis].min() - margin)
                right[axis] = max(right[axis], positions[:, axis].max() + margin)
            periodic.append(False)
    return left, right, periodic


class SphbenchDataset(GadgetHDF5Dataset):
    """A snapshot written by sphbench or sphcore, read as SWIFT's are."""

    _index_class = SPHParticleIndex
    _field_info_class = SwiftFieldInfo
    _file_class = SwiftParticleFile
    _particle_mass_name = "Masses"
    _particle_coordinates_name = "Coordinates"
    _particle_velocity_name = "Velocities"
    _sph_ptypes = ("PartType0",)
    _suffix = ".hdf5"

    _get_info_attributes = SwiftDataset._get_info_attributes

    def __init__(self, filename, dataset_type="swift", storage_filename=None,
                 units_override=None, unit_system="cgs", default_species_fields=None):
        # GADGET's constructor sets up its binary header and unit base, which
        # our files do not need: initialise as an SPH dataset, as SWIFT's does.
        SPHDataset.__init__(self, filename, dataset_type, units_override=units_override,
                            unit_system=unit_system,
                            default_species_fields=default_species_fields)
        self.storage_filename = storage_filename
        self.refine_by = 1

    @classmethod
    def _is_valid(cls, filename: str, *args, **kwargs) -> bool:
        if cls._missing_load_requirements():
            return False
        return _writer(filename) in WRITERS

    def _set_code_unit_attributes(self):
        # The unit system as SWIFT records it, one-element arrays (which
        # yt's SWIFT frontend cannot convert under numpy 2).
        units = {key: _scalar(value) for key, value in self._get_info_attributes("Units").items()}
        self.length_unit = self.quan(float(units["Unit length in cgs (U_L)"]), "cm")
        self.mass_unit = self.quan(float(units["Unit mass in cgs (U_M)"]), "g")
        self.time_unit = self.quan(float(units["Unit time in cgs (U_t)"]), "s")
        self.temperature_unit = self.quan(float(units["Unit temperature in cgs (U_T)"]), "K")

    def _parse_parameter_file(self):
        header = self._get_info_attributes("Header")
        parameters = self._get_info_attributes("Parameters")
        self.dimensionality = int(_scalar(header["Dimension"]))
        left, right, periodic = domain(self.parameter_filename)
        self.domain_left_edge, self.domain_right_edge = left, right
        self._periodicity = tuple(periodic)
        self.current_time = _scalar(header["Time"])
        # Non-cosmological runs only (the writers record no cosmology).
        self.cosmological_simulation = 0
        self.current_redshift = 0.0
        self.omega_lambda = self.omega_matter = self.hubble_constant = 0.0
        self.parameters = {"header": header, "parameters": parameters,
                           "code": _writer(self.parameter_filename)}
        self.file_count = 1
        self.filename_template = self.parameter_filename
