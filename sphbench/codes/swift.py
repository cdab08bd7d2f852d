"""The SWIFT adapter (SWIFT, Schaller et al. 2024, MNRAS 530, 2378): the
case's own particles in SWIFT's initial-conditions format, a YAML parameter
file, ``swift --hydro``, and the final snapshot scored.

SWIFT is run with its own hydrodynamics scheme, kernel and neighbour number
(compile-time and parameter choices of the build, e.g. SPHENIX with the
cubic spline, resolution_eta 1.2348 as in its examples): the comparison is
of the codes as their users run them, on the same particles and the same
analysis.  What had to be mapped:

- Box: SWIFT is periodic on every axis or on none, and its particles live
  in [0, BoxSize).  A case periodic across and open along an axis (a shock
  tube with frozen walls) becomes a periodic box whose open axes are twice
  the particles' extent, so that the empty half keeps the two ends from
  seeing each other, as they do not in the open case.  Positions are
  shifted into the box for SWIFT and back before scoring.
- Boundary particles: the case's frozen particles get the smallest ids
  and SWIFT's boundary-particle forcing (``--with-forcing=boundary-particles``)
  keeps them at rest; unlike the core's frozen particles their internal
  energy still evolves.  Cases whose frozen particles move need their
  velocity kept, which that forcing does not do: not offered.
- The gas: an ideal gas with SWIFT's compiled adiabatic index (5/3 by
  default); cases with another gamma, gravity, point masses, mirror walls
  or special relativity are not offered.  SWIFT's hydro dimension is a
  compile-time choice: ``$SWIFT_DIMENSION`` (default 3) says the build's.
- Units: code units (every cgs factor 1), as the catalogue's problems are
  dimensionless.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import h5py
import numpy as np

from sphbench.cases import Case
from sphbench.codes import peers

NAME = "swift"
#: Environment variables: the executable, and the hydro dimension it was built for.
ENVIRONMENT = "SWIFT"
DIMENSION_ENVIRONMENT = "SWIFT_DIMENSION"
#: SWIFT's default adiabatic index (configure --with-adiabatic-index).
GAMMA = 5.0 / 3.0
#: Problem families whose set-ups SWIFT can express (hydrodynamics only).
FAMILIES = ("shock_tube", "sedov", "noh", "gresho")
#: Target smoothing length in mean spacings (48 neighbours of the cubic
#: spline in 3D), SWIFT's examples' value, and their Courant factor.
RESOLUTION_ETA = 1.2348
CFL = 0.1
#: Kernel support over h of SWIFT's default cubic spline (Dehnen & Aly 2012,
#: table 1: H / h = 1.825742 in 3D).
SUPPORT_OVER_H = 1.825742
#: SWIFT's top-level cells are this much wider than the largest support
#: (``space_stretch`` in its src/space.h).
CELL_STRETCH = 1.10
SNAPSHOT_BASENAME = "snapshot"


def find_executable(path: str | None = None) -> Path:
    """``path``, else $SWIFT, else ``swift`` on PATH."""
    return peers.find_executable("SWIFT", path, ENVIRONMENT, "swift",
                                 "build SWIFT with --with-forcing=boundary-particles")


def build_dimension() -> int:
    return peers.build_dimension(DIMENSION_ENVIRONMENT)


def unsupported(case: Case, dim: int) -> str | None:
    """Why SWIFT's run of the case cannot be made or scored, or None."""
    reason = peers.hydro_only(case, dim, "SWIFT", FAMILIES, DIMENSION_ENVIRONMENT)
    if reason:
        return reason
    gamma = float(case.parameters.get("gamma", GAMMA))
    if abs(gamma - GAMMA) > 1e-12:
        return f"gamma = {gamma:g}, but SWIFT is built for 5/3"
    return None


def _domain(options, x: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """SWIFT's box [0, L), the shift into it and whether it is periodic (SWIFT
    is periodic on every axis or none): open axes twice the particles'
    extent (at least ten h), unused axes of a 1D or 2D case of length 1."""
    ndim = x.shape[1]
    lower, upper = peers.periodic_box(options, x, 10.0 * float(h.max()))
    shift = np.zeros(3)
    shift[:ndim] = -lower[:ndim]
    box = np.ones(3)
    box[:ndim] = upper[:ndim] - lower[:ndim]
    return box, shift, any(b == "periodic" for b in options.boundary[:ndim])


def _check_cells(case: Case, ic, box: np.ndarray, periodic: bool) -> None:
    """SWIFT needs three top-level cells, each wider than the kernel support,
    across every side of a periodic box: a narrower box (e.g. the catalogue's
    3D shock tubes, as narrow as the core's kernel allows) is an error naming
    the widths, before SWIFT is started."""
    from sphbench.codes import CodeError

    if not periodic:
        return
    spacing = float(np.max((ic.particles.mass / ic.particles.rho) ** (1.0 / ic.dim)))
    needed = 3.0 * CELL_STRETCH * SUPPORT_OVER_H * RESOLUTION_ETA * spacing
    if not all(b == "periodic" for b in ic.options.boundary[:ic.dim]):
        # At a free surface (the outer face of a wall) a particle has half
        # its neighbours, so its h grows by 2^(1/D) to keep their number.
        needed *= 2.0 ** (1.0 / ic.dim)
    narrow = [axis for axis in range(ic.dim) if box[axis] < needed]
    if narrow:
        hint = (" (widen the tube: --set h_growth=2)" if case.family == "shock_tube" else "")
        raise CodeError(f"case {case.name!r}: the box is {box[narrow[0]]:.4g} wide along axis "
                        f"{narrow[0]}, SWIFT needs at least {needed:.4g} (three cells of its "
                        f"kernel support at the sparsest spacing {spacing:.4g}){hint}")


def _write_initial_conditions(path: Path, particles, box: np.ndarray, shift: np.ndarray) -> int:
    """SWIFT's initial conditions; returns the number of boundary particles,
    which come first (ids 1..N_b)."""
    order = np.argsort(particles.frozen == 0, kind="stable")   # frozen first
    n, ndim = particles.x.shape

    def padded(values):
        out = np.zeros((n, 3))
        out[:, :ndim] = values[order]
        return out

    with h5py.File(path, "w") as f:
        header = f.create_group("Header")
        header.attrs["BoxSize"] = box
        header.attrs["NumPart_Total"] = np.array([n, 0, 0, 0, 0, 0], dtype=np.uint32)
        header.attrs["NumPart_Total_HighWord"] = np.zeros(6, dtype=np.uint32)
        header.attrs["NumPart_ThisFile"] = np.array([n, 0, 0, 0, 0, 0], dtype=np.uint32)
        header.attrs["MassTable"] = np.zeros(6)
        header.attrs["Time"] = 0.0
        header.attrs["Flag_Entropy_ICs"] = 0
        header.attrs["NumFilesPerSnapshot"] = 1
        header.attrs["Dimension"] = ndim
        units = f.create_group("Units")
        for key in ("Unit mass in cgs (U_M)", "Unit length in cgs (U_L)",
                    "Unit time in cgs (U_t)", "Unit current in cgs (U_I)",
                    "Unit temperature in cgs (U_T)"):
            units.attrs[key] = 1.0
        gas = f.create_group("PartType0")
        gas.create_dataset("Coordinates", data=padded(particles.x) + shift)
        gas.create_dataset("Velocities", data=padded(particles.v))
        gas.create_dataset("Masses", data=particles.mass[order])
        gas.create_dataset("InternalEnergy", data=particles.u[order])
        gas.create_dataset("SmoothingLength", data=particles.h[order])
        gas.create_dataset("ParticleIDs", data=np.arange(1, n + 1, dtype=np.uint64))
    return int(np.count_nonzero(particles.frozen))


def _parameters(ic_file: str, t_end: float, periodic: bool, boundary_max_id: int,
                box: np.ndarray, ndim: int) -> str:
    # SWIFT wants at least three top-level cells across the narrowest side.
    top_level_cells = max(12, int(np.ceil(3.0 * box[:ndim].max() / box[:ndim].min())) + 1)
    return f"""# Written by sphbench's SWIFT adapter (sphbench/codes/swift.py).
InternalUnitSystem:
  UnitMass_in_cgs: 1
  UnitLength_in_cgs: 1
  UnitVelocity_in_cgs: 1
  UnitCurrent_in_cgs: 1
  UnitTemp_in_cgs: 1
TimeIntegration:
  time_begin: 0.
  time_end: {t_end!r}
  dt_min: 1e-12
  dt_max: {t_end / 10.0!r}
Snapshots:
  basename: {SNAPSHOT_BASENAME}
  time_first: 0.
  delta_time: {t_end!r}
Statistics:
  delta_time: {t_end!r}
SPH:
  resolution_eta: {RESOLUTION_ETA}
  CFL_condition: {CFL}
InitialConditions:
  file_name: {ic_file}
  periodic: {int(periodic)}
BoundaryParticles:
  boundary_particle_max_id: {boundary_max_id}
  enable_fixed_position: 1
Scheduler:
  max_top_level_cells: {top_level_cells}
"""


def _translate(snapshot: Path, out: Path, shift: np.ndarray, boundary_max_id: int) -> Path:
    """SWIFT's final snapshot with the positions shifted back into the
    case's frame and the boundary particles flagged (``IsBoundary``)."""
    shutil.copyfile(snapshot, out)
    with h5py.File(out, "r+") as f:
        gas = f["PartType0"]
        gas["Coordinates"][...] = gas["Coordinates"][...] - shift
        ids = gas["ParticleIDs"][...]
        gas.create_dataset("IsBoundary", data=(ids <= boundary_max_id).astype(np.int32))
    return out


def run(case: Case, dim: int, resolution: int, overrides: dict, work: Path, executable: Path,
        threads: int | None):
    from sphbench.codes import CodeRun, CodeRunError
    from sphbench.ic_export import set_up

    ic = set_up(case, dim, resolution, overrides)
    frozen = ic.particles.frozen != 0
    if np.any(ic.particles.v[frozen] != 0.0):
        from sphbench.codes import CodeError
        raise CodeError(f"case {case.name!r}: its boundary particles move, which SWIFT's "
                        f"boundary particles (kept at rest) cannot")
    box, shift, periodic = _domain(ic.options, ic.particles.x, ic.particles.h)
    _check_cells(case, ic, box, periodic)
    boundary = _write_initial_conditions(work / "ic.hdf5", ic.particles, box, shift)
    (work / "params.yml").write_text(_parameters("ic.hdf5", ic.t_end, periodic, boundary, box,
                                                   dim))
    command = [str(executable), "--hydro", f"--threads={int(threads or os.cpu_count() or 1)}",
               "params.yml"]
    done = subprocess.run(command, cwd=work, capture_output=True, text=True)
    (work / "swift.log").write_text(done.stdout + done.stderr)
    if done.returncode != 0:
        last = (done.stdout + done.stderr).strip().splitlines() or ["(no message)"]
        raise CodeRunError(f"SWIFT exited with status {done.returncode}: {last[-1].strip()} "
                           f"(log: {work / 'swift.log'})")
    snapshots = sorted(work.glob(f"{SNAPSHOT_BASENAME}_*.hdf5"))
    if not snapshots:
        raise CodeRunError(f"SWIFT wrote no snapshot in {work}")
    steps = re.findall(r"^\s*(\d+)\s+[0-9.e+-]+\s+[0-9.e+-]+\s+[0-9.e+-]+", done.stdout, re.M)
    scored = _translate(snapshots[-1], work / "final_scored.hdf5", shift, boundary)
    return CodeRun(scored, int(steps[-1]) if steps else None)


def version(executable: Path) -> str:
    """SWIFT's version and git revision, from its banner."""
    done = subprocess.run([str(executable), "--help"], capture_output=True, text=True)
    text = done.stdout + done.stderr
    found = re.search(r"Version\s*:\s*(\S+)", text)
    revision = re.search(r"Revision\s*:\s*(\S+)", text)
    if found:
        return found.group(1) + (f" ({revision.group(1).rstrip(',')})" if revision else "")
    return "unknown"
