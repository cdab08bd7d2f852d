"""Benchmarks of the general-relativistic core, run with the others:

    .venv/bin/python -m pytest benchmarks --benchmark-only -k gr [--bench-sizes 1e4,1e5]

* test_gr_step_cost: a 3D ball of gas (M6, eta 1, ~113 neighbours) on a
  circular orbit at r = 20 M about a Schwarzschild hole, stepped by the SR
  core (no gravity), the GR core with the Minkowski metric and the GR core
  with the Schwarzschild metric, one step of each in turn in every round:
  the cost of a GR step over an SR one, measured side by side;
* test_geodesic_throughput: test particles (no neighbours) on orbits about a
  Kerr hole: particle updates per second of the implicit kick and drift.
"""

import statistics
import time

import numpy as np
import pytest

from sphbench.core import Options, Particles, Simulation

ROUNDS = {10_000: 6, 100_000: 3, 1_000_000: 1}


def _sizes(config):
    return sorted(int(float(s)) for s in config.getoption("bench_sizes").split(","))


def pytest_generate_tests(metafunc):
    if "gr_size" in metafunc.fixturenames:
        metafunc.parametrize("gr_size", [pytest.param(s, id=f"{s:.0e}")
                                         for s in _sizes(metafunc.config)])


def _ball(size: int):
    """~size particles of a cubic lattice cut to a ball of radius 1 at (20, 0, 0)."""
    side = int(round((size * 6.0 / np.pi) ** (1.0 / 3.0)))
    spacing = 2.0 / side
    grid = (np.arange(side) - 0.5 * (side - 1)) * spacing
    offsets = np.stack(np.meshgrid(grid, grid, grid, indexing="ij"), axis=-1).reshape(-1, 3)
    offsets = offsets[np.sum(offsets**2, axis=1) < 1.0]
    x = offsets + np.array([20.0, 0.0, 0.0])
    omega = 20.0**-1.5
    v = omega * np.stack([-x[:, 1], x[:, 0], np.zeros(len(x))], axis=1)
    return Particles.create(x, v, mass=1e-3 * spacing**3, u=1e-3, rho=1e-3, h=1.0 * spacing)


def test_gr_step_cost(benchmark, gr_size, bench_results):
    base = Options(ndim=3, kernel="M6", eta=1.0, physics="special-relativistic")
    variants = {
        "sr": base,
        "gr-minkowski": base.with_(physics="general-relativistic"),
        "gr-schwarzschild": base.with_(physics="general-relativistic", metric="schwarzschild"),
    }
    particles = _ball(gr_size)
    sims = {name: Simulation(particles.reordered(np.arange(particles.n)), options)
            for name, options in variants.items()}
    dt = min(sim.dt_next for sim in sims.values())
    times = {name: [] for name in sims}

    def round_():
        for name, sim in sims.items():
            start = time.perf_counter()
            sim.step(dt)
            times[name].append(time.perf_counter() - start)

    benchmark.pedantic(round_, rounds=ROUNDS.get(gr_size, 2), iterations=1, warmup_rounds=1)
    sr = np.array(times["sr"])
    for name in ("gr-minkowski", "gr-schwarzschild"):
        ratio = np.array(times[name]) / sr
        bench_results.append(dict(kind="gr-cost", n=particles.n, variant=name,
                                  ratio=float(statistics.median(ratio)),
                                  ratio_min=float(ratio.min()), ratio_max=float(ratio.max()),
                                  updates_per_s=particles.n / statistics.median(times[name]),
                                  rounds=len(ratio)))
    bench_results.append(dict(kind="gr-cost", n=particles.n, variant="sr", ratio=1.0,
                              ratio_min=1.0, ratio_max=1.0,
                              updates_per_s=particles.n / statistics.median(times["sr"]),
                              rounds=len(sr)))


def test_geodesic_throughput(benchmark, gr_size, bench_results):
    rng = np.random.default_rng(1)
    radius = rng.uniform(6.0, 30.0, gr_size)
    phase = rng.uniform(0.0, 2.0 * np.pi, gr_size)
    a = 0.9
    rho = np.sqrt(radius**2 + a * a)
    x = np.stack([rho * np.cos(phase), rho * np.sin(phase), np.zeros(gr_size)], axis=1)
    omega = 1.0 / (radius**1.5 + a)
    v = omega[:, None] * np.stack([-x[:, 1], x[:, 0], np.zeros(gr_size)], axis=1)
    sim = Simulation(Particles.create(x, v, mass=1.0, u=0.0, rho=1.0, h=1.0),
                     Options(ndim=3, physics="general-relativistic", metric="kerr",
                             black_hole_spin=a, test_particles=True))
    benchmark.pedantic(lambda: sim.step(), rounds=ROUNDS.get(gr_size, 2) * 3, iterations=1,
                       warmup_rounds=1)
    median = benchmark.stats.stats.median
    bench_results.append(dict(kind="gr-geodesic", n=gr_size, seconds=median,
                              updates_per_s=gr_size / median))


def summary(write, results):
    """The GR section of the benchmark summary (called by conftest)."""
    costs = [r for r in results if r.get("kind") == "gr-cost"]
    geodesics = [r for r in results if r.get("kind") == "gr-geodesic"]
    if not costs and not geodesics:
        return
    write("")
    write("general-relativistic core (gas ball at r = 20 M; one step of each variant per round)")
    write(f"{'N':>8} {'variant':17} {'step / SR step':>15} {'[min, max]':>16} {'updates/s':>10}")
    for r in costs:
        write(f"{r['n']:8d} {r['variant']:17} {r['ratio']:15.3f} "
              f"[{r['ratio_min']:.3f}, {r['ratio_max']:.3f}] {r['updates_per_s']:10.3e}")
    for r in geodesics:
        write(f"  test particles about Kerr a = 0.9: N = {r['n']:d}, "
              f"{r['updates_per_s']:.3e} particle updates/s")
