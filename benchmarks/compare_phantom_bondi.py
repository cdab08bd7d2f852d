"""Side by side with PHANTOM's general-relativistic SPH on Michel's Bondi flow.

The problem is the one PHANTOM's GR Bondi set-up ships with (``SETUP=grbondi``,
Liptai & Price 2019, MNRAS 485, 819): gamma = 5/3, sonic point at r = 8 M,
particles accreted inside r = 4 M (its set-up's value); here a shell from 4.5 to
12 M, t = 4 M, measured in 5 < r < 7.5 (supersonic, beyond the reach of both
edges by then).  Both codes start from the same lattice (sphbench's bondi
set-up at the given resolutions, so equal particle numbers exactly):
PHANTOM's Schwarzschild coordinates and sphbench's Kerr-Schild ones share r,
and every slice of the steady flow carries the same n(r) and U(r), but the
coordinate density N* = U^t n and velocity dr/dt = -U / U^t differ, with
U^t = sqrt(1 - 2/r + U^2) / (1 - 2/r) in Schwarzschild coordinates; so the
lattice is stretched to each code's N* (``bondi.stretched_shell``).  L1 of n
is mean |n / n_exact - 1| over the particles in the region (PHANTOM's ``dens
prim``, sphbench's N* / Theta), the same for v_r against each code's coordinate
velocity, for U = -u^r (the same in both coordinates) and for the entropy
K = P / n^Gamma (constant in the flow).

PHANTOM runs twice: with its defaults (alpha = 1, alphau = 0.1, constant) and
with no dissipation (alpha = alphau = 0: PHANTOM's GR viscosity scales its beta
term by alpha, so none is left; sphbench's case sets alpha, alpha_u and beta to
0).  Its energy
check stops a run whose gas leaves through the accretion radius, so the run
sets its own switch for that, I_WILL_NOT_PUBLISH_CRAP=yes.  The two codes run
alternately, one thread each (particle-updates per second per core), each
timed from start to end of its evolution including its start-up density pass.

PHANTOM's kernel is chosen when it is built (its grbondi set-up takes the M6
quintic; ``KERNEL=cubic`` gives M4), ours with ``--set kernel=...``; the table
records both (PHANTOM's from its log), and PHANTOM's hfact is our eta (the case's,
or --set eta=...).

Build PHANTOM outside the repository (its source is public), e.g.

    make SETUP=grbondi SYSTEM=gfortran OPENMP=yes phantom
    .venv/bin/python benchmarks/compare_phantom_bondi.py --phantom /path/to/bin/phantom
    make SETUP=grbondi SYSTEM=gfortran OPENMP=yes KERNEL=cubic phantom   # elsewhere
    .venv/bin/python benchmarks/compare_phantom_bondi.py --phantom /other/bin/phantom \
        --set kernel=M4
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from sphbench.cases import load_case
from sphbench.cli import _parse_sets
from sphbench.codes.phantom import set_input_values
from sphbench.core import Simulation
from sphbench.problems import bondi

OVERRIDES = {"gamma": 5.0 / 3.0, "inner_radius": 4.5, "accretion_radius": 4.0,
             "r_low": 5.0, "r_high": 7.5}


def schwarzschild_time_component(flow, r):
    """U^t of the Michel flow in Schwarzschild coordinates."""
    return np.sqrt(1.0 - 2.0 / r + flow.inflow_speed(r)**2) / (1.0 - 2.0 / r)


def schwarzschild_radial_velocity(flow, r):
    """dr/dt of the Michel flow in Schwarzschild coordinates."""
    return -flow.inflow_speed(r) / schwarzschild_time_component(flow, r)


class Profiles:
    """n(r) and U(r) of the flow interpolated from a fine grid in log r (MichelFlow
    root-finds per radius, too slow for 1e5 particles); relative error 6e-11."""

    def __init__(self, flow, r_min: float, r_max: float):
        self.flow = flow
        self.log_r = np.linspace(np.log(r_min), np.log(r_max), 20001)
        radius = np.exp(self.log_r)
        self.log_n = np.log(flow.density(radius))
        self.log_inflow = np.log(flow.inflow_speed(radius))

    def density(self, r):
        return np.exp(np.interp(np.log(r), self.log_r, self.log_n))

    def inflow_speed(self, r):
        return np.exp(np.interp(np.log(r), self.log_r, self.log_inflow))

    @property
    def gamma(self):
        return self.flow.gamma

    @property
    def polytropic_constant(self):
        return self.flow.polytropic_constant


def l1(values, exact):
    return float(np.mean(np.abs(values / exact - 1.0)))


def run_sphbench(params, options, resolution):
    particles, options = bondi.setup(params, options, resolution)
    start = time.perf_counter()
    sim = Simulation(particles, options, threads=1)
    while sim.time < params["t_end"]:
        sim.step(min(sim.dt_next, params["t_end"] - sim.time))
    wall = time.perf_counter() - start
    out = bondi.profiles(sim, params)
    inside = (out["r"] > params["r_low"]) & (out["r"] < params["r_high"])
    # U = -u^r, the same in both codes' coordinates.
    return {"N": len(particles.x), "kernel": options.kernel, "steps": sim.steps, "wall_s": wall,
            "updates_per_s": len(particles.x) * sim.steps / wall,
            "l1_n": l1(out["n"][inside], out["n_exact"][inside]),
            "l1_v": l1(out["v_r"][inside], out["v_r_exact"][inside]),
            "l1_U": l1(out["U"][inside], out["U_exact"][inside]),
            "l1_K": bondi.entropy_error(out, params, bondi.flow_of(params, options))}


def write_dump(path: Path, params: dict, flow, resolution: int) -> int:
    """The lattice on the flow in Schwarzschild coordinates as a PHANTOM dump;
    returns the particle count."""
    import sarracen

    def computing_density(radius):
        return schwarzschild_time_component(flow, radius) * flow.density(radius)

    x, mass = bondi.stretched_shell(resolution, params["inner_radius"],
                                    params["outer_radius"], computing_density)
    r = np.linalg.norm(x, axis=1)
    v = schwarzschild_radial_velocity(flow, r)[:, None] * x / r[:, None]
    gamma = flow.gamma
    u = flow.polytropic_constant * flow.density(r) ** (gamma - 1.0) / (gamma - 1.0)
    hfact = float(params["eta"])
    h = hfact * (mass / computing_density(r)) ** (1.0 / 3.0)   # PHANTOM iterates it
    columns = {"x": x[:, 0], "y": x[:, 1], "z": x[:, 2], "vx": v[:, 0], "vy": v[:, 1],
               "vz": v[:, 2], "h": h, "u": u, "itype": np.ones(len(r), dtype=np.int8)}
    # Units in which PHANTOM's G and c (cgs, as its physcon module has them) are 1.
    gravity, light = 6.672041e-8, 2.997924e10
    udist = gravity / light**2
    params = {"time": 0.0, "udist": udist, "umass": 1.0, "utime": udist / light, "umagfd": 1.0,
              "hfact": hfact, "gamma": float(gamma), "ieos": 2, "iexternalforce": 1, "ntypes": 8,
              "nparttot": len(r)}
    for kind in range(1, 9):
        suffix = "" if kind == 1 else f"_{kind}"
        params[f"npartoftype{suffix}"] = np.int32(len(r) if kind == 1 else 0)
        params[f"npartoftype_{8 + kind}"] = np.int64(len(r) if kind == 1 else 0)
        params[f"massoftype{suffix}"] = mass if kind == 1 else 0.0
    sarracen.write_phantom(str(path), sarracen.SarracenDataFrame(columns, params=params))
    return len(r)


def run_phantom(executable, params, flow, resolution: int, work: Path, dissipation: bool):
    import sarracen

    work.mkdir(parents=True)
    count = write_dump(work / "bondi_00000.tmp", params, flow, resolution)
    env = dict(os.environ, OMP_NUM_THREADS="1", I_WILL_NOT_PUBLISH_CRAP="yes")
    # With no input file PHANTOM writes its defaults for this build and stops.
    subprocess.run([str(executable), "bondi.in"], cwd=work, env=env, capture_output=True)
    settings = {"dumpfile": "bondi_00000.tmp", "tmax": repr(params["t_end"]),
                "dtmax": repr(params["t_end"]), "hfact": repr(float(params["eta"])),
                "accradius1": repr(params["accretion_radius"]),
                "accradius1_hard": repr(params["accretion_radius"])}
    if not dissipation:
        settings.update({"alpha": "0.0", "alphau": "0.0"})
    text = set_input_values((work / "bondi.in").read_text(), settings)
    (work / "bondi.in").write_text(text)
    start = time.perf_counter()
    done = subprocess.run([str(executable), "bondi.in"], cwd=work, env=env,
                          capture_output=True, text=True)
    wall = time.perf_counter() - start
    (work / "run.log").write_text(done.stdout + done.stderr)
    final = work / "bondi_00001"
    if done.returncode != 0 or not final.exists():
        raise SystemExit(f"PHANTOM failed in {work}: see run.log")
    steps = len(re.findall(r"^\s*t =\s", done.stdout, flags=re.M))
    kernel = re.search(r"Using (\S+)", done.stdout)
    sdf = sarracen.read_phantom(str(final))
    alive = sdf["h"].to_numpy() > 0.0
    x = sdf[["x", "y", "z"]].to_numpy()[alive]
    v = sdf[["vx", "vy", "vz"]].to_numpy()[alive]
    r = np.linalg.norm(x, axis=1)
    inside = (r > params["r_low"]) & (r < params["r_high"])
    v_r = np.einsum("ni,ni->n", v, x)[inside] / r[inside]
    n = sdf["dens prim"].to_numpy()[alive][inside]
    # U^t in PHANTOM's Cartesian Schwarzschild metric, g_ij = delta_ij + (2/r)/(1 - 2/r) n_i n_j.
    lapse2 = 1.0 - 2.0 / r[inside]
    norm = (lapse2 - np.einsum("ni,ni->n", v[inside], v[inside])
            - (2.0 / r[inside]) / lapse2 * v_r**2)
    inflow = -v_r / np.sqrt(norm)
    gamma = flow.gamma
    entropy = (gamma - 1.0) * sdf["u"].to_numpy()[alive][inside] / n ** (gamma - 1.0)
    return {"N": count, "kernel": kernel.group(1) if kernel else "?", "steps": steps,
            "wall_s": wall, "updates_per_s": count * steps / wall,
            "l1_n": l1(n, flow.density(r[inside])),
            "l1_v": l1(v_r, schwarzschild_radial_velocity(flow, r[inside])),
            "l1_U": l1(inflow, flow.inflow_speed(r[inside])),
            "l1_K": l1(entropy, flow.polytropic_constant)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--phantom", required=True, help="a PHANTOM built with SETUP=grbondi")
    parser.add_argument("--resolutions", type=int, nargs="+", default=[12, 16, 24])
    parser.add_argument("--out", help="write the table as JSON here")
    parser.add_argument("--work", help="keep PHANTOM's runs in this (new) directory")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a parameter of sphbench's runs (e.g. kernel=M4)")
    args = parser.parse_args(argv)
    case = load_case("bondi")
    ours = _parse_sets(args.set)
    params = case.with_overrides({**OVERRIDES, **ours})
    rows = []
    with tempfile.TemporaryDirectory(prefix="phantom-bondi-") as scratch:
        scratch = args.work or scratch
        for resolution in args.resolutions:
            options = case.options(params, 3)
            flow = Profiles(bondi.flow_of(params, options), params["accretion_radius"],
                            params["outer_radius"])
            runs = {"sphbench": run_sphbench(params, options, resolution)}
            for label, dissipation in (("PHANTOM defaults", True), ("PHANTOM alpha=0", False)):
                work = Path(scratch) / f"{resolution}-{dissipation}"
                runs[label] = run_phantom(args.phantom, params, flow, resolution, work,
                                          dissipation)
            for label, row in runs.items():
                rows.append({"resolution": resolution, "code": label, **row})
                print(f"res {resolution:3d} {label:20s} {row['kernel']:>6s} N {row['N']:6d} "
                      f"steps {row['steps']:4d} "
                      f"wall {row['wall_s']:7.2f} s  updates/s/core {row['updates_per_s']:9.3e}  "
                      f"L1(n) {row['l1_n']:.4e}  L1(v_r) {row['l1_v']:.4e}  "
                      f"L1(U) {row['l1_U']:.4e}  "
                      f"L1(K) {row['l1_K']:.4e}",
                      flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
