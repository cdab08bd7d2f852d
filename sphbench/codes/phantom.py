"""The PHANTOM adapter (Price et al. 2018, PASA 35, e031): the case's own
particles written as a PHANTOM dump by sarracen's writer, PHANTOM's own
input file with the run's times, ``phantom run.in``, and the final dump read
by sarracen, shifted back and scored.

PHANTOM is run with the scheme of its build and input file (its defaults:
the Cullen-Dehnen viscosity switch, conductivity, the kernel of the build;
the shock setup's build, ``make SETUP=shock``, is periodic with the quintic
spline): the codes are compared as their users run them, on the same
particles and by the same analysis.  What had to be mapped:

- Box: a PHANTOM build is periodic on all axes (``SETUP=shock``) within
  the dump's xmin..zmax; an open axis becomes a periodic one twice the
  particles' extent, as for SWIFT, and positions are shifted into the box
  and back.
- Boundary particles: the case's frozen particles are PHANTOM's boundary
  particles (type 3), which keep their velocity (here zero) and do not
  evolve.
- Smoothing length: PHANTOM's h = hfact (m / rho)^(1/D) is the core's
  (hfact = the case's eta), with its kernel's own support.
- Only equal-mass particles (PHANTOM's mass is per particle type), an ideal
  gas (ieos 2) with the case's gamma, no gravity, no point masses, no
  mirror walls, and the build's dimension ($PHANTOM_DIMENSION, default 3).
- Units: code units (udist = umass = utime = 1).
"""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import numpy as np

from sphbench.cases import Case
from sphbench.codes import peers

NAME = "phantom"
ENVIRONMENT = "PHANTOM"
DIMENSION_ENVIRONMENT = "PHANTOM_DIMENSION"
FAMILIES = ("shock_tube", "sedov", "noh", "gresho")
#: PHANTOM's particle types (src/main/part.F90).
GAS, BOUNDARY = 1, 3
NTYPES = 8
PREFIX = "ic"


def find_executable(path: str | None = None) -> Path:
    """``path``, else $PHANTOM, else ``phantom`` on PATH."""
    return peers.find_executable("PHANTOM", path, ENVIRONMENT, "phantom",
                                 "build it with `make SETUP=shock phantom`")


def build_dimension() -> int:
    return peers.build_dimension(DIMENSION_ENVIRONMENT)


def unsupported(case: Case, dim: int) -> str | None:
    """Why PHANTOM's run of the case cannot be made or scored, or None."""
    return peers.hydro_only(case, dim, "PHANTOM", FAMILIES, DIMENSION_ENVIRONMENT)


def _domain(options, x: np.ndarray, h: np.ndarray, support: float):
    """PHANTOM's periodic box (lower and upper corners): open axes twice the
    particles' extent, at least ten kernel supports (PHANTOM takes any
    xmin..xmax, so positions need no shift)."""
    return peers.periodic_box(options, x, 10.0 * support * float(h.max()))


def _write_dump(path: Path, ic, lower: np.ndarray, upper: np.ndarray,
                time: float = 0.0) -> int:
    """The particles as a PHANTOM dump at ``time`` (sarracen's writer);
    returns the number of boundary particles."""
    import sarracen
    from sphbench.codes import CodeError

    particles = ic.particles
    mass = float(particles.mass[0])
    if not np.all(particles.mass == mass):
        raise CodeError(f"case {ic.case.name!r}: PHANTOM needs equal-mass particles "
                        f"(its masses are per particle type)")
    n, ndim = particles.x.shape
    frozen = particles.frozen != 0
    if np.any(particles.v[frozen] != 0.0):
        raise CodeError(f"case {ic.case.name!r}: its boundary particles move; PHANTOM's "
                        f"boundary particles are mapped only at rest")
    columns = {}
    for axis, name in enumerate("xyz"):
        columns[name] = particles.x[:, axis] if axis < ndim else np.zeros(n)
        columns[f"v{name}"] = particles.v[:, axis] if axis < ndim else np.zeros(n)
    columns["h"] = particles.h
    columns["u"] = particles.u
    columns["itype"] = np.where(frozen, BOUNDARY, GAS).astype(np.int8)
    n_boundary = int(frozen.sum())
    params = {"time": float(time), "udist": 1.0, "umass": 1.0, "utime": 1.0, "umagfd": 1.0,
              "hfact": float(ic.options.eta), "gamma": float(ic.options.gamma), "ieos": 2,
              "ntypes": NTYPES, "nparttot": n,
              "xmin": lower[0], "xmax": upper[0], "ymin": lower[1], "ymax": upper[1],
              "zmin": lower[2], "zmax": upper[2]}
    # Per-type counts and masses, as the header stores them: the default
    # integers (npartoftype, npartoftype_2 ...) and their 64-bit copies
    # (npartoftype_9 ... for 8 types), masses massoftype, massoftype_2 ...
    for kind in range(1, NTYPES + 1):
        count = {GAS: n - n_boundary, BOUNDARY: n_boundary}.get(kind, 0)
        suffix = "" if kind == 1 else f"_{kind}"
        params[f"npartoftype{suffix}"] = np.int32(count)
        params[f"npartoftype_{NTYPES + kind}"] = np.int64(count)
        params[f"massoftype{suffix}"] = mass if kind in (GAS, BOUNDARY) else 0.0
    frame = sarracen.SarracenDataFrame(columns, params=params)
    sarracen.write_phantom(str(path), frame)
    return n_boundary


def _input_file(template: str, t_end: float, hfact: float) -> str:
    """PHANTOM's own input file (the one it writes when none exists) with
    the run's start dump, end time, output times and hfact."""
    settings = {"logfile": f"{PREFIX}01.log", "dumpfile": f"{PREFIX}_00000.tmp",
                "tmax": repr(float(t_end)), "dtmax": repr(float(t_end)), "nfulldump": "1",
                "hfact": repr(float(hfact))}
    return set_input_values(template, settings)


def set_input_values(text: str, settings: dict[str, str]) -> str:
    """PHANTOM's input file ``text`` with each ``key = value`` line's value replaced;
    a key without its line is an error."""
    for key, value in settings.items():
        text, count = re.subn(rf"^(\s*{key}\s*=\s*)\S+", lambda m, v=value: m.group(1) + v,
                              text, count=1, flags=re.M)
        if count != 1:
            from sphbench.codes import CodeRunError
            raise CodeRunError(f"PHANTOM's input file has no {key!r} line to set")
    return text


def read_dump(path: str | os.PathLike, ndim: int, gamma: float):
    """The gas of a PHANTOM dump (sarracen's reader) as core particles, in
    their original order (PHANTOM's ``iorig``), and the dump's time.  Its
    density is PHANTOM's, from h: rho = m (hfact / h)^D; its pressure the
    ideal gas's, (gamma - 1) rho u; boundary particles (type 3) are frozen."""
    import sarracen
    from sphbench.core import Particles

    frame = sarracen.read_phantom(str(path))
    if isinstance(frame, tuple):            # (gas, sinks): the sinks are not mapped
        frame = frame[0]
    order = np.argsort(frame["iorig"].to_numpy()) if "iorig" in frame.columns \
        else np.arange(len(frame))
    x = frame[["x", "y", "z"][:ndim]].to_numpy()[order]
    v = frame[["vx", "vy", "vz"][:ndim]].to_numpy()[order]
    h = frame["h"].to_numpy()[order]
    # One particle type only: sarracen keeps its mass in params, not a column.
    mass = (frame["mass"].to_numpy()[order] if "mass" in frame.columns
            else np.full(len(frame), float(frame.params["mass"])))
    u = frame["u"].to_numpy()[order]
    # PHANTOM's density is its smoothing length's: rho = m (hfact / h)^D.
    rho = mass * (float(frame.params["hfact"]) / h) ** ndim
    # The dump's units (udist, umass, utime in cgs) to the case's (cgs).
    from sphbench.score import unit_factors
    units = [float(frame.params.get(key, 1.0)) for key in ("udist", "umass", "utime")]
    factors = unit_factors(*units, ndim)
    x, h, v = x * factors["Coordinates"], h * factors["SmoothingLength"], v * factors["Velocities"]
    mass, u, rho = mass * factors["Masses"], u * factors["InternalEnergy"], rho * factors["Density"]
    itype = frame["itype"].to_numpy()[order] if "itype" in frame.columns \
        else np.full(len(frame), GAS)
    particles = Particles.create(x, v, mass, u, rho, h=h,
                                 frozen=(itype == BOUNDARY).astype(np.intc))
    particles.pressure = (gamma - 1.0) * rho * u
    return particles, float(frame.params["time"]) * units[2]


def _read_dump(path: Path, out: Path, ic) -> Path:
    """PHANTOM's dump as a snapshot in our layout (``sphbench.snapshot``)."""
    from sphbench.snapshot import write_snapshot

    particles, time = read_dump(path, ic.dim, ic.options.gamma)
    box = tuple(float(hi - lo) for lo, hi in zip(ic.options.lower, ic.options.upper,
                                                    strict=True))
    return write_snapshot(out, particles, time,
                          dict(ic.parameters, code=NAME), box, lower=ic.options.lower,
                          boundary=ic.options.boundary)


def run(case: Case, dim: int, resolution: int, overrides: dict, work: Path, executable: Path,
        threads: int | None):
    from sphbench.codes import CodeRun, CodeRunError
    from sphbench.ic_export import set_up

    ic = set_up(case, dim, resolution, overrides)
    lower, upper = _domain(ic.options, ic.particles.x, ic.particles.h,
                           ic.options.support_radius)
    _write_dump(work / f"{PREFIX}_00000.tmp", ic, lower, upper)
    env = dict(os.environ)
    if threads is not None:
        env["OMP_NUM_THREADS"] = str(int(threads))
    # PHANTOM writes its default input file when the one named is missing.
    (work / "run.in").unlink(missing_ok=True)
    subprocess.run([str(executable), "run.in"], cwd=work, env=env, capture_output=True,
                   text=True)
    if not (work / "run.in").is_file():
        raise CodeRunError("PHANTOM wrote no default input file (run.in)")
    (work / "run.in").write_text(_input_file((work / "run.in").read_text(), ic.t_end,
                                             ic.options.eta))
    done = subprocess.run([str(executable), "run.in"], cwd=work, env=env,
                          capture_output=True, text=True)
    (work / "phantom.log").write_text(done.stdout + done.stderr)
    if done.returncode != 0 or "Run finished" not in done.stdout:
        lines = [line for line in (done.stdout + done.stderr).splitlines() if "ERROR" in line]
        last = (lines or (done.stdout + done.stderr).strip().splitlines() or ["(no message)"])
        raise CodeRunError(f"PHANTOM did not finish (status {done.returncode}): "
                           f"{last[-1].strip()} (log: {work / 'phantom.log'})")
    dumps = sorted(p for p in work.glob(f"{PREFIX}_[0-9][0-9][0-9][0-9][0-9]")
                   if p.name != f"{PREFIX}_00000")
    if not dumps:
        raise CodeRunError(f"PHANTOM wrote no dump after the start in {work}")
    steps = re.findall(r"Since code start:\s*(\d+) timesteps", done.stdout)
    scored = _read_dump(dumps[-1], work / "final_scored.hdf5", ic)
    return CodeRun(scored, int(steps[-1]) if steps else None)


def version(executable: Path) -> str:
    """PHANTOM's version, from the line it prints when run without arguments
    ("Phantom v2026.0.1 (c) ...")."""
    done = subprocess.run([str(executable)], capture_output=True, text=True)
    found = re.search(r"Phantom v(\S+)", done.stdout + done.stderr)
    return found.group(1) if found else "unknown"
