"""Snapshots in the SWIFT/GADGET HDF5 layout (DESIGN.md).

``/Header`` carries the usual attributes (BoxSize, NumPart_ThisFile, Time,
Dimension ...; Time, Redshift, Scale-factor and Dimension as one-element
arrays, as SWIFT writes them), ``/Units`` the unit system (code units, 1 in
cgs), ``/Cosmology`` a non-cosmological run, ``/Parameters`` every
parameter of the run, ``/PartType0`` the particle fields, each with
SWIFT's unit attributes (``U_L exponent`` ...), and ``/PartType5`` the sinks
(point masses) when there are any.  Coordinates and velocities
always have three columns, zero-padded in 1D and 2D, as SWIFT writes them,
so that h5py, swiftsimio, yt or sarracen read the files unchanged.  A file
is written under a temporary name and renamed, so a killed run never leaves
a truncated snapshot under the final name.  ``fortran/io_hdf5.f90`` writes
the same layout for sphcore.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy as np

from sphbench.core import Particles, PointMasses


def _pad3(array: np.ndarray) -> np.ndarray:
    out = np.zeros((array.shape[0], 3))
    out[:, : array.shape[1]] = array
    return out


def _attribute(value):
    if isinstance(value, (list, tuple)):
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            return np.asarray(value, dtype=np.float64)
        return json.dumps(value)
    if isinstance(value, dict):
        return json.dumps(value)
    return value


def _unit_exponents(name: str, ndim: int) -> tuple[float, float, float]:
    """Exponents of (length, mass, time) of a field in ``ndim`` dimensions: a
    density is mass per length^D, a pressure energy per length^D."""
    table = {
        "Coordinates": (1, 0, 0), "Velocities": (1, 0, -1), "Masses": (0, 1, 0),
        "Density": (-ndim, 1, 0), "InternalEnergy": (2, 0, -2),
        "SmoothingLength": (1, 0, 0), "Pressure": (2 - ndim, 1, -2),
        "Potentials": (2, 0, -2), "Acceleration": (1, 0, -2), "AccretionRadii": (1, 0, 0),
        "Softenings": (1, 0, 0), "AngularMomenta": (2, 1, -1), "PendingTorques": (2, 1, -2),
    }
    return tuple(float(e) for e in table.get(name, (0, 0, 0)))


def _set_units(dataset, ndim: int) -> None:
    """SWIFT's per-field unit attributes, read by swiftsimio."""
    length, mass, time = _unit_exponents(dataset.name.rsplit("/", 1)[-1], ndim)
    for key, value in (("U_L exponent", length), ("U_M exponent", mass),
                       ("U_t exponent", time), ("U_I exponent", 0.0), ("U_T exponent", 0.0),
                       ("a-scale exponent", 0.0), ("h-scale exponent", 0.0),
                       ("Conversion factor to CGS (not including cosmological corrections)",
                        1.0),
                       ("Conversion factor to physical CGS (including cosmological "
                        "corrections)", 1.0)):
        dataset.attrs[key] = np.array([value])


def _scalar(value):
    """A header value that SWIFT stores as a one-element array (or scalar)."""
    return np.asarray(value).reshape(-1)[0]


def write_snapshot(path: str | os.PathLike, particles: Particles, time: float,
                   parameters: dict, box_size=(1.0, 1.0, 1.0),
                   relativistic: bool = False, sinks: PointMasses | None = None,
                   lower=(0.0, 0.0, 0.0), boundary=("open", "open", "open")) -> Path:
    """Write one snapshot atomically; returns the final path.

    The domain, from ``lower`` to ``lower + box_size`` with ``boundary``
    ("open", "periodic", "wall" per axis), is recorded in ``/Parameters`` as
    ``lower``, ``upper`` and ``boundary``, the keys under which sphcore
    records it, so that a reader (e.g. the yt frontend, ``sphbench.yt_frontend``)
    can place the particles in their box.

    ``relativistic``: also the evolved variables of the special-relativistic
    core, ``CanonicalMomentum`` (S, three columns) and ``CanonicalEnergy``
    (epsilon), as sphcore writes them (initial conditions need only the
    primitives).  ``sinks``: point masses, in PartType5 (sphcore reads them
    from the initial conditions)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.tmp{os.getpid()}")
    n = particles.n
    ns = 0 if sinks is None else sinks.n
    try:
        with h5py.File(temporary, "w") as f:
            header = f.create_group("Header")
            header.attrs["BoxSize"] = np.asarray(box_size, dtype=np.float64)
            header.attrs["NumPart_ThisFile"] = np.array([n, 0, 0, 0, 0, ns], dtype=np.uint64)
            header.attrs["NumPart_Total"] = np.array([n, 0, 0, 0, 0, ns], dtype=np.uint64)
            header.attrs["NumPart_Total_HighWord"] = np.zeros(6, dtype=np.uint64)
            header.attrs["MassTable"] = np.zeros(6)
            header.attrs["Time"] = np.array([float(time)])
            header.attrs["Redshift"] = np.array([0.0])
            header.attrs["Scale-factor"] = np.array([1.0])
            header.attrs["Dimension"] = np.array([particles.ndim], dtype=np.int32)
            header.attrs["NumFilesPerSnapshot"] = 1
            header.attrs["Flag_Entropy_ICs"] = 0
            header.attrs["OutputType"] = "FullVolume"
            units = f.create_group("Units")
            for key in ("Unit mass in cgs (U_M)", "Unit length in cgs (U_L)",
                        "Unit time in cgs (U_t)", "Unit current in cgs (U_I)",
                        "Unit temperature in cgs (U_T)"):
                units.attrs[key] = np.array([1.0])
            f.create_group("Cosmology").attrs["Cosmological run"] = np.array([0],
                                                                             dtype=np.int32)
            f.create_group("Code").attrs["Code"] = "sphbench"
            group = f.create_group("Parameters")
            domain = {"lower": [float(v) for v in lower],
                      "upper": [float(v) + float(w) for v, w in zip(lower, box_size, strict=True)],
                      "boundary": [str(b) for b in boundary]}
            for key, value in sorted({**parameters, **domain}.items()):
                group.attrs[key] = _attribute(value)
            gas = f.create_group("PartType0")
            gas.create_dataset("Coordinates", data=_pad3(particles.x))
            gas.create_dataset("Velocities", data=_pad3(particles.v))
            gas.create_dataset("Masses", data=particles.mass)
            gas.create_dataset("Density", data=particles.rho)
            gas.create_dataset("InternalEnergy", data=particles.u)
            gas.create_dataset("SmoothingLength", data=particles.h)
            gas.create_dataset("Pressure", data=particles.pressure)
            gas.create_dataset("ViscosityAlpha", data=particles.alpha)
            gas.create_dataset("ParticleIDs", data=np.arange(1, n + 1, dtype=np.uint64))
            gas.create_dataset("IsBoundary", data=particles.frozen.astype(np.int32))
            gas.create_dataset("Potentials", data=particles.potential)
            if relativistic:
                gas.create_dataset("CanonicalMomentum", data=_pad3(particles.momentum))
                gas.create_dataset("CanonicalEnergy", data=particles.energy)
            for dataset in gas.values():
                _set_units(dataset, particles.ndim)
            if ns > 0:
                group = f.create_group("PartType5")
                group.create_dataset("Coordinates", data=_pad3(sinks.x))
                group.create_dataset("Velocities", data=_pad3(sinks.v))
                group.create_dataset("Acceleration", data=_pad3(sinks.acc))
                group.create_dataset("Masses", data=sinks.mass)
                group.create_dataset("AccretionRadii", data=sinks.radius)
                group.create_dataset("Softenings", data=sinks.softening)
                group.create_dataset("AngularMomenta", data=sinks.spin)
                group.create_dataset("PendingTorques", data=sinks.torque)
                group.create_dataset("Potentials", data=sinks.potential)
                group.create_dataset("ParticleIDs", data=sinks.ids.astype(np.uint64))
                for dataset in group.values():
                    _set_units(dataset, particles.ndim)
        os.replace(temporary, path)
    finally:
        if temporary.exists():
            temporary.unlink()
    return path


def read_snapshot(path: str | os.PathLike) -> dict:
    """Fields of a snapshot as numpy arrays (trimmed to its dimension)."""
    with h5py.File(path, "r") as f:
        ndim = int(_scalar(f["Header"].attrs["Dimension"]))
        gas = f["PartType0"]
        out = {name: gas[name][...] for name in gas}
        for name in ("Coordinates", "Velocities", "Acceleration", "CanonicalMomentum"):
            if name in out:
                out[name] = out[name][:, :ndim]
        out["Time"] = float(_scalar(f["Header"].attrs["Time"]))
        out["Dimension"] = ndim
        out["Parameters"] = dict(f["Parameters"].attrs)
        if "PartType5" in f:
            sinks = {name: f["PartType5"][name][...] for name in f["PartType5"]}
            for name in ("Coordinates", "Velocities", "Acceleration"):
                if name in sinks:
                    sinks[name] = sinks[name][:, :ndim]
            out["PartType5"] = sinks
    return out
