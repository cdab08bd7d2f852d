"""Initial conditions of a catalogue case for ``sphcore`` (``sphbench ic``).

The particles come from the case's own set-up function, exactly as
:func:`sphbench.runner.run_case` builds them, and are written in the
SWIFT/GADGET layout of :mod:`sphbench.snapshot`.  The optional namelist
holds every option of :class:`sphbench.core.Options` and the case's
``t_end``, so that ``sphcore params.nml`` evolves the case as the Python path
does, bit for bit.
"""

from __future__ import annotations

import math
import numbers
import os
from dataclasses import dataclass
from pathlib import Path

from sphbench.cases import Case, CaseError, load_case
from sphbench.core import Options, Particles, PointMasses
from sphbench.problems import family
from sphbench.runner import setup_problem
from sphbench.snapshot import write_snapshot


@dataclass
class InitialConditions:
    """A case set up at one dimension and resolution."""

    case: Case
    dim: int
    resolution: int
    parameters: dict
    particles: Particles
    options: Options
    sinks: PointMasses | None = None

    @property
    def t_end(self) -> float:
        return float(self.parameters["t_end"])

    @property
    def box_size(self) -> tuple[float, float, float]:
        return tuple(float(hi - lo) for lo, hi in
                     zip(self.options.lower, self.options.upper, strict=True))


def set_up(case: Case | str, dim: int | None = None, resolution: int | None = None,
           overrides: dict | None = None) -> InitialConditions:
    """The particles and options of a case (as ``run_case`` sets them up)."""
    if not isinstance(case, Case):
        case = load_case(case)
    dim = min(case.dims) if dim is None else int(dim)
    resolution = case.default_resolution(dim) if resolution is None else int(resolution)
    params = case.with_overrides(overrides or {}, dim)
    options = case.options(params, dim)
    particles, options, sinks = setup_problem(family(case.family), params, options, resolution)
    return InitialConditions(case, dim, resolution, params, particles, options, sinks)


def _namelist_value(value) -> str:
    """A value in Fortran namelist syntax (reals in shortest round-trip form)."""
    if isinstance(value, bool):
        return ".true." if value else ".false."
    if isinstance(value, str):
        return "'" + value.replace("'", "''") + "'"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        if not math.isfinite(value):
            raise CaseError(f"cannot write the non-finite value {value!r} to a namelist")
        return repr(float(value))
    if isinstance(value, (tuple, list)):
        return ", ".join(_namelist_value(v) for v in value)
    raise CaseError(f"cannot write {value!r} to a namelist")


def namelist_text(entries: dict, comment: str = "") -> str:
    """A ``&sphcore ... /`` group holding ``entries``."""
    lines = [f"! {line}" for line in comment.splitlines()]
    lines.append("&sphcore")
    lines += [f"  {key} = {_namelist_value(value)}" for key, value in entries.items()]
    lines.append("/")
    return "\n".join(lines) + "\n"


def namelist_entries(ic: InitialConditions, ic_file: str, output_file: str = "final.hdf5",
                     **extra) -> dict:
    """sphcore parameters that run ``ic`` to the case's t_end."""
    if not ic.t_end > 0.0:
        raise CaseError(f"case {ic.case.name!r} has t_end = {ic.t_end} (it analyses the "
                        "initial state): there is no sphcore run to write")
    entries = {"ic_file": ic_file, "output_file": output_file, "t_end": ic.t_end}
    entries.update({name: getattr(ic.options, name) for name in Options.names()})
    entries.update(extra)
    return entries


def _write_atomic(path: Path, text: str) -> None:
    temporary = path.with_name(f".{path.name}.tmp{os.getpid()}")
    temporary.write_text(text)
    os.replace(temporary, path)


def export(case: Case | str, out: str | os.PathLike, dim: int | None = None,
           resolution: int | None = None, overrides: dict | None = None,
           namelist: str | os.PathLike | None = None) -> InitialConditions:
    """Write the initial conditions of a case to ``out`` (and a namelist).

    File names in the namelist are relative to the namelist's directory:
    run sphcore there.
    """
    ic = set_up(case, dim, resolution, overrides)
    out = Path(out)
    text = None
    if namelist is not None:  # checked before anything is written
        namelist = Path(namelist)
        here = namelist.parent.resolve()
        final = (out.parent / f"{out.stem}_final.hdf5").resolve()
        entries = namelist_entries(ic, ic_file=os.path.relpath(out.resolve(), here),
                                   output_file=os.path.relpath(final, here))
        comment = (f"sphcore parameters of case {ic.case.name} ({ic.dim}D, resolution "
                   f"{ic.resolution}), written by `sphbench ic`.\n"
                   "Run `sphcore` in this directory; add e.g. snapshot_interval, "
                   "log_file (see README).")
        text = namelist_text(entries, comment)
    record = dict(ic.parameters, case=ic.case.name, dim=ic.dim, resolution=ic.resolution)
    write_snapshot(out, ic.particles, 0.0, record, ic.box_size, sinks=ic.sinks,
                   lower=ic.options.lower, boundary=ic.options.boundary)
    if text is not None:
        namelist.parent.mkdir(parents=True, exist_ok=True)
        _write_atomic(namelist, text)
    return ic
