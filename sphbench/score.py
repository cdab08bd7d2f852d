"""Score a snapshot written by any code with a case's own analysis.

``sphbench score CASE SNAPSHOT`` reads a snapshot in the SWIFT/GADGET HDF5
layout (which SWIFT, GADGET-4, sphcore and ``sphbench run`` write), builds
the state a family's ``analyze`` reads (particles, options, time, sinks),
and applies the case's metrics and gates as ``sphbench run`` does, writing
the same ``result.json``.  Units come from the file (``/Units``, or a
PHANTOM dump's udist, umass, utime) and are converted to the case's, which
are cgs (our problems are dimensionless and our writers record 1 cgs per
code unit).  The options (box, boundaries, gamma, ...) are
those the case's own set-up makes at that resolution; the time is the
snapshot's; particle types: gas in PartType0 (boundary particles flagged by
``IsBoundary``), point masses in PartType5.  What the analysis needs and
the file lacks is an error naming the field.

A file that is not HDF5 is read as a PHANTOM dump (sarracen's reader;
``sphbench.codes.phantom.read_dump``: density from h, boundary particles
frozen).  Special-relativistic snapshots carry CanonicalMomentum and
CanonicalEnergy beside the primitives (Density is the computing-frame N).
Not yet: families whose analysis needs the run's time series
(a monitor), and the conservation figures of gravitating runs (the total
potential energy is not in a snapshot); each is an error or left out of
``conservation``, saying so.
"""

from __future__ import annotations

import os
from pathlib import Path

import h5py
import numpy as np

from sphbench.cases import Case
from sphbench.core import Particles, PointMasses, Simulation
from sphbench.problems import family
from sphbench.runner import (conservation_errors, gate_results, gravitating, setup_problem,
                             write_json_atomic)

#: Gas fields every analysis reads, by their names in the layout.
REQUIRED = ("Coordinates", "Velocities", "Masses", "Density", "InternalEnergy",
            "SmoothingLength")
#: The names SWIFT (since 0.8.3) gives the same fields.
SWIFT_NAMES = {"Density": "Densities", "InternalEnergy": "InternalEnergies",
               "SmoothingLength": "SmoothingLengths", "Pressure": "Pressures"}
#: The evolved variables of the special-relativistic core (S, epsilon), which
#: its snapshots hold beside the primitives.
RELATIVISTIC = ("CanonicalMomentum", "CanonicalEnergy")


class SnapshotError(ValueError):
    """A snapshot that cannot be scored (missing field, wrong dimension, ...)."""


class SnapshotState:
    """What a family's ``analyze`` reads from a Simulation, from a snapshot."""

    conserved = Simulation.conserved

    def __init__(self, particles: Particles, options, time: float, sinks: PointMasses):
        self.particles = particles
        self.options = options
        self.time = time
        self.sinks = sinks
        self.steps = 0
        #: What a GR accretion radius removed before the snapshot (not in the
        #: particle data; conserved() of a snapshot counts what it holds).
        self.absorbed: dict[str, float] = {}


def _attribute(group, name: str, path):
    if name not in group.attrs:
        raise SnapshotError(f"{path}: the analysis needs /{group.name.strip('/')} attribute "
                            f"{name!r}, which the file lacks")
    value = np.asarray(group.attrs[name]).ravel()
    return value[0] if value.size else value


def unit_factors(length: float, mass: float, time: float, ndim: int) -> dict[str, float]:
    """Factors that take each field from a file's units (its length, mass and
    time unit in cgs) to the case's, which are cgs: our problems are
    dimensionless and our writers record 1 cgs per code unit.  A density is
    mass per length^D, a pressure energy per length^D."""
    velocity = length / time
    return {"Coordinates": length, "SmoothingLength": length, "Velocities": velocity,
            "Masses": mass, "Density": mass / length**ndim, "InternalEnergy": velocity**2,
            "Pressure": mass * velocity**2 / length**ndim, "Potentials": velocity**2,
            "CanonicalMomentum": velocity, "CanonicalEnergy": velocity**2}


def _unit_system(f, path) -> tuple[float, float, float]:
    """The file's units of length, mass and time in cgs (``/Units``, as SWIFT
    writes them); a file without ``/Units`` is in code units (1)."""
    if "Units" not in f:
        return 1.0, 1.0, 1.0
    units = f["Units"].attrs
    values = []
    for key in ("Unit length in cgs (U_L)", "Unit mass in cgs (U_M)", "Unit time in cgs (U_t)"):
        if key not in units:
            raise SnapshotError(f"{path}: /Units lacks {key!r}")
        value = float(np.asarray(units[key]).reshape(-1)[0])
        if not (np.isfinite(value) and value > 0):
            raise SnapshotError(f"{path}: /Units {key!r} = {value!r} is not a positive number")
        values.append(value)
    return tuple(values)


def read_state(path: str | os.PathLike, options, dim: int) -> SnapshotState:
    """The gas (and point masses) of a snapshot as a :class:`SnapshotState`."""
    path = Path(path)
    if not path.is_file():
        raise SnapshotError(f"no snapshot {str(path)!r}")
    if not h5py.is_hdf5(path):
        return _read_phantom_state(path, options, dim)
    with h5py.File(path, "r") as f:
        for group in ("Header", "PartType0"):
            if group not in f:
                raise SnapshotError(f"{path}: no /{group} group: not the SWIFT/GADGET layout")
        header, gas = f["Header"], f["PartType0"]
        ndim = int(_attribute(header, "Dimension", path))
        if ndim != dim:
            raise SnapshotError(f"{path} is {ndim}-D, the case was asked in {dim}-D")
        time = float(_attribute(header, "Time", path))
        fields = {name: gas[name][...] for name in gas}
        # Rows in ParticleID order: a code may write them in any order (sphcore
        # on several ranks writes rank by rank, `reorder_every` reorders), and
        # the metrics' sums should not depend on it.
        if "ParticleIDs" in fields:
            order = np.argsort(fields["ParticleIDs"], kind="stable")
            fields = {name: values[order] if len(values) == len(order) else values
                      for name, values in fields.items()}
        for ours, swift in SWIFT_NAMES.items():
            if ours not in fields and swift in fields:
                fields[ours] = fields[swift]
        missing = [name for name in REQUIRED if name not in fields]
        if missing:
            raise SnapshotError(f"{path}: the analysis needs PartType0/{', '.join(missing)}, "
                                f"which the file lacks")
        length, mass, clock = _unit_system(f, path)
        time *= clock
        to_case = unit_factors(length, mass, clock, ndim)
        for name, factor in to_case.items():
            if name in fields and factor != 1.0:
                fields[name] = fields[name] * factor
        sinks = None
        if "PartType5" in f and "Masses" in f["PartType5"]:
            group = f["PartType5"]
            x = group["Coordinates"][:, :ndim] * to_case["Coordinates"]
            v = (group["Velocities"][:, :ndim] * to_case["Velocities"] if "Velocities" in group
                 else np.zeros_like(x))
            sinks = PointMasses.create(x, v, group["Masses"][...] * to_case["Masses"])
    relativistic = options.relativistic
    evolved = [name for name in RELATIVISTIC if name in fields]
    if evolved and not relativistic:
        raise SnapshotError(f"{path} holds special-relativistic variables "
                            f"({', '.join(evolved)}), but the case is Newtonian")
    if relativistic and len(evolved) < len(RELATIVISTIC):
        missing = [name for name in RELATIVISTIC if name not in fields]
        raise SnapshotError(f"{path}: a special-relativistic case needs PartType0/"
                            f"{', '.join(missing)}, which the file lacks")
    x = fields["Coordinates"][:, :ndim]
    frozen = fields.get("IsBoundary", np.zeros(len(x))).astype(np.intc)
    particles = Particles.create(x, fields["Velocities"][:, :ndim], fields["Masses"],
                                 fields["InternalEnergy"], fields["Density"],
                                 h=fields["SmoothingLength"], frozen=frozen)
    rho, u = particles.rho, particles.u
    if relativistic:
        # Density is the computing-frame N; the evolved S and epsilon are what
        # the conserved totals sum (Simulation.conserved).
        particles.momentum = fields["CanonicalMomentum"][:, :ndim].astype(np.float64)
        particles.energy = fields["CanonicalEnergy"].astype(np.float64)
        if "Pressure" not in fields:
            raise SnapshotError(f"{path}: a special-relativistic case needs "
                                f"PartType0/Pressure, which the file lacks")
    # Codes that do not write the pressure: the case's ideal gas, P = (gamma - 1) rho u.
    particles.pressure = (fields["Pressure"].astype(np.float64) if "Pressure" in fields
                          else (options.gamma - 1.0) * rho * u)
    particles.sound_speed = np.sqrt(options.gamma * particles.pressure / rho)
    if "Potentials" in fields:
        particles.potential = fields["Potentials"].astype(np.float64)
    return SnapshotState(particles, options, time, sinks or PointMasses.none(ndim))


def _read_phantom_state(path: Path, options, dim: int) -> SnapshotState:
    """A file that is not HDF5: a PHANTOM dump, read by sarracen."""
    from sphbench.codes.phantom import read_dump

    try:
        particles, time = read_dump(path, dim, options.gamma)
    except ImportError:
        raise SnapshotError(f"{path} is not an HDF5 file; PHANTOM dumps need sarracen "
                            f"(pip install sarracen scikit-learn)") from None
    except Exception as error:                  # sarracen's own message, kept
        raise SnapshotError(f"{path} is neither an HDF5 snapshot (SWIFT/GADGET layout) nor "
                            f"a PHANTOM dump sarracen can read ({type(error).__name__}: "
                            f"{error})") from None
    if options.relativistic:
        raise SnapshotError(f"{path}: a PHANTOM dump holds no special-relativistic variables")
    particles.sound_speed = np.sqrt(options.gamma * particles.pressure / particles.rho)
    return SnapshotState(particles, options, time, PointMasses.none(dim))


def unscorable(case: Case, dim: int) -> str | None:
    """Why no snapshot of ``case`` in ``dim`` can be scored, or None."""
    module = family(case.family)
    if hasattr(module, "monitor") or hasattr(module, "make_monitor"):
        return "its analysis needs the run's time series, which a snapshot does not hold"
    if dim not in case.dims:
        return f"it has no {dim}-D set-up (only {', '.join(f'{d}-D' for d in sorted(case.dims))})"
    return None


def score(case: Case, snapshot: str | os.PathLike, dim: int, resolution: int | None = None,
          overrides: dict | None = None, out_dir: str | os.PathLike | None = None,
          keep_state: bool = False) -> dict:
    """Metrics and gates of ``snapshot`` for ``case``; the result of ``run_case``
    without the run (steps 0, no wall time); with ``keep_state`` also the
    snapshot's state under "simulation", as ``run_case`` returns its run."""
    overrides = overrides or {}
    params = case.with_overrides(overrides, dim)
    module = family(case.family)
    reason = unscorable(case, dim)
    if reason:
        raise SnapshotError(f"case {case.name!r} cannot be scored in {dim}-D: {reason}")
    resolution = case.default_resolution(dim) if resolution is None else int(resolution)
    initial_particles, options, initial_sinks = setup_problem(
        module, params, case.options(params, dim), resolution)
    state = read_state(snapshot, options, dim)
    metrics = module.analyze(state, params)
    conservation = {}
    if not gravitating(options, initial_sinks):
        initial = Simulation(initial_particles, options, sinks=initial_sinks).initial
        conservation = conservation_errors(initial, state.conserved())
    gated = resolution == case.default_resolution(dim) and not overrides
    gates = gate_results(case, dim, metrics, conservation) if gated else []
    # Conservation gates of gravitating runs cannot be measured from a snapshot:
    # listed apart, neither passed nor failed.
    unmeasured = [g["metric"] for g in gates if g["value"] is None
                  and g["metric"].removeprefix("conservation_") not in conservation
                  and g["metric"].startswith("conservation_")]
    gates = [g for g in gates if g["metric"] not in unmeasured]
    result = {
        "case": case.name, "family": case.family, "dim": dim, "resolution": resolution,
        "snapshot": str(snapshot), "n_particles": int(state.particles.n),
        "n_gas": int(state.particles.gas.sum()), "steps": 0, "t_end": state.time,
        "metrics": metrics, "conservation": conservation, "gated": gated, "gates": gates,
        "gates_not_measured": unmeasured,
        "passed": all(g["passed"] for g in gates),
        "parameters": dict(params, case=case.name, dim=dim, resolution=resolution),
    }
    if out_dir is not None:
        write_json_atomic(Path(out_dir) / "result.json", result)
    if keep_state:
        result["simulation"] = state
    return result
