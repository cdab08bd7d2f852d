"""Benchmarks of sphcore over MPI ranks (fortran/mpi_domain.f90), run with the others:

    .venv/bin/python -m pytest benchmarks --benchmark-only -k mpi [--bench-sizes 1e5,1e6]

For the 3D periodic box, the 3D Sod tube and the cold self-gravitating
sphere (benchmarks/problems.py, M4, ~57 neighbours; the sphere with the
tree at theta 0.5) each round runs sphcore three times back to back, in turn
order rotated per round: 1 rank x 1 thread, 1 rank x 2 threads and 2 ranks
x 1 thread, over the same STEPS steps.  sphcore's own wall time of the
evolution (not the start-up) gives the ratios, the median over the rounds;
its report on 2 ranks gives the halo per rank per step, the bytes each
rank sends per step and the time in communication.
"""

import os
import re
import statistics
import subprocess
import tempfile
from pathlib import Path

import pytest

from problems import initial_conditions
from sphbench.codes.sphcore import find_executable, mpirun_command, mpirun_environment
from sphbench.core import Options, Simulation
from sphbench.ic_export import namelist_text
from sphbench.snapshot import write_snapshot

STEPS = 10
ROUNDS = {10_000: 5, 100_000: 3, 1_000_000: 1}
CONFIGURATIONS = ((1, 1), (1, 2), (2, 1))  # (ranks, threads)


def _sizes(config):
    return sorted(int(float(s)) for s in config.getoption("bench_sizes").split(","))


def pytest_generate_tests(metafunc):
    if "mpi_case" in metafunc.fixturenames:
        metafunc.parametrize("problem,size", [
            pytest.param(p, s, id=f"{p}-{s:.0e}") for p in ("box", "sod", "sphere")
            for s in _sizes(metafunc.config)])


@pytest.fixture
def mpi_case():
    return None


def prepare(directory: Path, problem: str, size: int) -> tuple[Path, int]:
    """Initial conditions and a parameter file for STEPS steps of the problem
    (t_end from the first step's dt); returns the file and the gas count."""
    particles, options = initial_conditions(problem, size, "M4")
    box = tuple(float(u - l) for l, u in zip(options.lower, options.upper))
    write_snapshot(directory / "ic.hdf5", particles, 0.0, {"case": problem}, box)
    # The first steps' time steps, from the Python core (the same code).
    probe = Simulation(particles, options, threads=2)
    dt = probe.step()
    entries = {name: getattr(options, name) for name in Options.names()}
    entries.update(ic_file="ic.hdf5", output_file="final.hdf5", t_end=0.97 * STEPS * dt,
                   log_every=0)
    (directory / "run.nml").write_text(namelist_text(entries))
    return directory / "run.nml", int((particles.frozen == 0).sum())


def run(param_file: Path, ranks: int, threads: int) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    if ranks > 1:
        env = mpirun_environment(env)
    command = mpirun_command(find_executable(), param_file.name, ranks if ranks > 1 else None)
    done = subprocess.run(command, cwd=param_file.parent, env=env, capture_output=True,
                          text=True, timeout=3600)
    assert done.returncode == 0, done.stderr[-2000:]
    finished = re.search(r"done: (\d+) steps .* in ([\d.]+) s", done.stdout)
    record = {"steps": int(finished.group(1)), "seconds": float(finished.group(2))}
    halo = re.search(r"halo per rank per step mean ([\d.]+), largest ([\d.]+); bytes sent "
                     r"per rank per step\s+([\d.E+-]+); communication\s+([\d.]+) s", done.stdout)
    if halo:
        record.update(halo_mean=float(halo.group(1)), halo_max=float(halo.group(2)),
                      bytes_per_step=float(halo.group(3)), comm_seconds=float(halo.group(4)))
    return record


def test_mpi_ranks_against_threads(benchmark, mpi_case, problem, size, bench_results):
    with tempfile.TemporaryDirectory(prefix="sphbench-mpi-") as scratch:
        param_file, n_gas = prepare(Path(scratch), problem, size)
        seconds = {c: [] for c in CONFIGURATIONS}
        reports = []

        def paired_round():
            turn = len(seconds[CONFIGURATIONS[0]]) % len(CONFIGURATIONS)
            for ranks, threads in CONFIGURATIONS[turn:] + CONFIGURATIONS[:turn]:
                record = run(param_file, ranks, threads)
                seconds[(ranks, threads)].append(record["seconds"])
                if ranks > 1:
                    reports.append(record)

        benchmark.pedantic(paired_round, rounds=ROUNDS.get(size, 1), iterations=1,
                           warmup_rounds=0)
    median = {c: statistics.median(t) for c, t in seconds.items()}
    last = reports[-1]
    record = {"kind": "mpi", "problem": problem, "n": n_gas, "steps": last["steps"],
              "rounds": len(seconds[(1, 1)]),
              "seconds_1x1": median[(1, 1)], "seconds_1x2": median[(1, 2)],
              "seconds_2x1": median[(2, 1)],
              "speedup_threads": median[(1, 1)] / median[(1, 2)],
              "speedup_ranks": median[(1, 1)] / median[(2, 1)],
              "ranks_over_threads": median[(1, 2)] / median[(2, 1)],
              "halo_fraction": last["halo_mean"] / (n_gas / 2),
              "bytes_per_rank_per_step": last["bytes_per_step"],
              "comm_share": last["comm_seconds"] / last["seconds"]}
    benchmark.extra_info.update(record)
    bench_results.append(record)


def summary(write, results):
    """The MPI section of the benchmark summary (called by conftest)."""
    runs = [r for r in results if r.get("kind") == "mpi"]
    if not runs:
        return
    write("")
    write(f"sphcore: 1 rank x 1 thread, 1 x 2 and 2 ranks x 1 ({STEPS} steps, M4; medians, "
          "side by side in each round)")
    write(f"{'problem':7} {'N_gas':>8} {'1x1 s':>8} {'1x2 s':>8} {'2x1 s':>8} "
          f"{'1x1/1x2':>8} {'1x1/2x1':>8} {'1x2/2x1':>8} {'halo/N_r':>9} {'MB/step':>8} "
          f"{'comm':>6}")
    for r in runs:
        write(f"{r['problem']:7} {r['n']:8d} {r['seconds_1x1']:8.2f} {r['seconds_1x2']:8.2f} "
              f"{r['seconds_2x1']:8.2f} {r['speedup_threads']:8.2f} {r['speedup_ranks']:8.2f} "
              f"{r['ranks_over_threads']:8.2f} {r['halo_fraction']:9.3f} "
              f"{r['bytes_per_rank_per_step'] / 1e6:8.2f} {r['comm_share']:6.1%}")
