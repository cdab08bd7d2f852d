"""Throughput of the core, part by part, measured side by side in one run.

    .venv/bin/python -m pytest benchmarks --benchmark-only                  # 1e4 and 1e5 particles
    .venv/bin/python -m pytest benchmarks --benchmark-only --bench-sizes 1e4,1e5,1e6

For a 3D periodic uniform box and the catalogue's 3D Sod tube, M4 (~57
neighbours) and M6 (~113), 1 and 2 threads, it times the neighbour search
(both searches of a step), the density (h-rho solve), the force loop and a
full step.  Each benchmark records in ``extra_info``, and the summary at the
end prints:

- particle-updates per second (gas particles / time of the part), also per
  thread;
- nanoseconds per neighbour interaction: time / number of pairs the force
  loop visits (the pair-search neighbours summed over gas particles);
- peak memory per particle (particle arrays + the core's growth of the peak
  resident set over its first steps, measured in a fresh process);
- the ratios that the targets are stated in: 1 -> 2 threads, and time per
  particle at the largest size over that at the smallest.

``test_thread_scaling`` and ``test_size_scaling`` measure the two target
ratios directly: each round times both sides back to back (1 and 2 threads
on the same particles; the smallest and the largest size), so that the drift
of a shared machine cancels, and the summary gives the median ratio of the
rounds with its range.  Only these: ``-k scaling``.

``test_process_ceiling`` measures what the machine itself gives two cores:
in each round a step on 1 thread, on 2 threads, and on 1 thread while a
second process steps its own copy at the same time; it prints the 2-thread
ratio, the two processes' summed throughput over one alone (the ceiling no
2-thread code can pass here: shared memory bandwidth, caches, the host) and
the one over the other (``-k ceiling``).

``test_memory_order`` (``-k memory_order``) steps the same particles in a
random memory order, after ``Simulation.reorder`` of that, and in the built
(lattice) order in turn and prints the first two over the third: what the
particle arrays' own order costs (the core reads neighbours from
cell-ordered copies but each particle's own data in place), and what
reordering wins back.

``test_shock_scheme_cost`` (``-k shock_scheme``) steps the 3D Sod tube with
the case's own numerics (the shock scheme) and with the textbook dissipation
in turn, and prints the first over the second.

``test_python_overhead`` measures the share of a step spent outside the
Fortran (the wall time of ``Simulation.step`` against the time measured
inside the core for the same call).
"""

import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import pytest

from problems import KERNELS, PROBLEMS, build, gas_count
from sphbench import _core
from sphbench.core import set_threads

PARTS = ("neighbours", "density", "force", "step")
ROUNDS = {10_000: 5, 100_000: 3, 1_000_000: 1}
HERE = Path(__file__).parent

_simulations = {}
_memory = {}


def _simulation(problem, size, kernel):
    key = (problem, size, kernel)
    if key not in _simulations:
        _simulations.clear()          # one problem in memory at a time
        set_threads(2)
        sim = build(problem, size, kernel)
        pairs = sim.evaluate_part("neighbours")
        _simulations[key] = (sim, pairs)
    return _simulations[key]


def _memory_per_particle(problem, size, kernel):
    key = (problem, size, kernel)
    if key not in _memory:
        out = subprocess.run([sys.executable, str(HERE / "memory_probe.py"), problem, str(size),
                              kernel], capture_output=True, text=True, check=True, cwd=HERE)
        _memory[key] = json.loads(out.stdout)
    return _memory[key]


def _configurations(sizes):
    # Size and problem outermost, so each set of particles is built once.
    for size in sizes:
        for problem in PROBLEMS:
            for kernel in KERNELS:
                for threads in (1, 2):
                    for part in PARTS:
                        yield pytest.param(problem, size, kernel, threads, part,
                                           id=f"{problem}-{size:.0e}-{kernel}-{threads}T-{part}")


def _bench_sizes(config):
    return sorted(int(float(s)) for s in config.getoption("bench_sizes").split(","))


def pytest_generate_tests(metafunc):
    sizes = _bench_sizes(metafunc.config)
    if "configuration" in metafunc.fixturenames:
        metafunc.parametrize("problem,size,kernel,threads,part", list(_configurations(sizes)))
    if "paired_configuration" in metafunc.fixturenames:
        metafunc.parametrize("problem,size,kernel", list(_paired_configurations(sizes)))
    if "size_configuration" in metafunc.fixturenames:
        pairs = [pytest.param(problem, kernel, threads, id=f"{problem}-{kernel}-{threads}T")
                 for problem in PROBLEMS for kernel in KERNELS for threads in (1, 2)]
        metafunc.parametrize("problem,kernel,threads", pairs if len(sizes) > 1 else [])


@pytest.fixture
def configuration():
    return None


@pytest.fixture
def paired_configuration():
    return None


@pytest.fixture
def size_configuration(request):
    return _bench_sizes(request.config)


def test_part(benchmark, configuration, problem, size, kernel, threads, part, bench_results):
    sim, pairs = _simulation(problem, size, kernel)
    run = sim.step if part == "step" else (lambda: sim.evaluate_part(part))
    set_threads(threads)
    try:
        benchmark.pedantic(run, rounds=ROUNDS.get(size, 1), iterations=1, warmup_rounds=0)
    finally:
        set_threads(2)
    seconds = benchmark.stats.stats.median
    n_gas = gas_count(sim)
    record = {
        "problem": problem, "size": size, "kernel": kernel, "threads": threads, "part": part,
        "n_gas": n_gas, "seconds": seconds,
        "updates_per_s": n_gas / seconds,
        "updates_per_s_per_thread": n_gas / seconds / threads,
        "ns_per_interaction": seconds / pairs * 1e9,
        "neighbours_per_particle": pairs / n_gas,
    }
    if part == "step" and threads == 1:
        record.update(_memory_per_particle(problem, size, kernel))
    benchmark.extra_info.update(record)
    bench_results.append(record)


def test_python_overhead(benchmark, bench_results):
    """Share of Simulation.step spent in Python (f2py call included) at 1e5."""
    sim, _ = _simulation("box", 100_000, "M6")
    shares = []

    def one_step():
        start = time.perf_counter()
        sim.step()
        total = time.perf_counter() - start
        shares.append((total - _core.api.last_step_seconds()) / total)

    benchmark.pedantic(one_step, rounds=3, iterations=1, warmup_rounds=0)
    share = statistics.median(shares)
    benchmark.extra_info.update(python_share=share)
    bench_results.append({"part": "python-overhead", "share": share, "n_gas": gas_count(sim)})


# --- Paired ratios -----------------------------------------------------------
# The targets are ratios (1 -> 2 threads; cost per particle at the largest
# size over the smallest).  On a shared machine the speed drifts between two
# measurements taken a minute apart, so test_part's ratios (each side timed in
# its own benchmark) move by +-0.2 from run to run.  These benchmarks time the
# two sides of a ratio alternately within each round, so both see the same
# machine, and report the median of the per-round ratios with their range.

PAIRED_ROUNDS = {10_000: 7, 100_000: 5, 1_000_000: 3}


def _timed_step(sim, threads):
    set_threads(threads)
    start = time.perf_counter()
    sim.step()
    return time.perf_counter() - start


def _ratio_record(kind, ratios, **fields):
    return {"kind": kind, **fields, "ratio": statistics.median(ratios),
            "ratio_min": min(ratios), "ratio_max": max(ratios), "rounds": len(ratios)}


def _paired_configurations(sizes):
    for size in sizes:
        if size < 20_000:
            continue                  # the scaling target is stated from 2e4 particles
        for problem in PROBLEMS:
            for kernel in KERNELS:
                yield pytest.param(problem, size, kernel, id=f"{problem}-{size:.0e}-{kernel}")


def test_thread_scaling(benchmark, paired_configuration, problem, size, kernel, bench_results):
    """Step time on 1 thread over that on 2, the two timed back to back in
    each round (alternating which goes first)."""
    sim, _ = _simulation(problem, size, kernel)
    ratios = []

    def paired_round():
        order = (1, 2) if len(ratios) % 2 == 0 else (2, 1)
        seconds = {threads: _timed_step(sim, threads) for threads in order}
        ratios.append(seconds[1] / seconds[2])

    try:
        benchmark.pedantic(paired_round, rounds=PAIRED_ROUNDS.get(size, 3), iterations=1,
                           warmup_rounds=0)
    finally:
        set_threads(2)
    record = _ratio_record("threads", ratios, problem=problem, size=size, kernel=kernel,
                           n_gas=gas_count(sim))
    benchmark.extra_info.update(record)
    bench_results.append(record)


def test_process_ceiling(benchmark, paired_configuration, problem, size, kernel, bench_results):
    """What this machine gives two cores, measured beside the 2-thread step.

    Each round times, back to back on the same particles: a step on 1
    thread; a step on 2 threads; and a step on 1 thread while a second
    process (``step_worker.py``, its own copy of the problem) steps at the
    same time.  Two independent processes share nothing but the machine, so
    their summed throughput over one process alone (the "process ceiling")
    is the most any 2-thread code could gain here: it includes the shared
    memory bandwidth and cache and the host's steal, and none of our serial
    parts.  The record gives both ratios and the 2-thread one over the
    ceiling (1.0 = as parallel as two separate processes), per round, so the
    drift of a shared machine cancels."""
    sim, _ = _simulation(problem, size, kernel)
    partner = subprocess.Popen([sys.executable, str(HERE / "step_worker.py"), problem,
                                str(size), kernel], stdin=subprocess.PIPE,
                               stdout=subprocess.PIPE, text=True, cwd=HERE)
    if partner.stdout.readline().strip() != "ready":
        raise RuntimeError("step_worker.py did not start")
    threads, ceilings, efficiencies = [], [], []

    def paired_round():
        solo = _timed_step(sim, 1)
        two_threads = _timed_step(sim, 2)
        partner.stdin.write("step\n")
        partner.stdin.flush()
        beside = _timed_step(sim, 1)
        partner_seconds = float(partner.stdout.readline())
        # Each process's rate relative to the solo step, summed.
        ceiling = solo / beside + solo / partner_seconds
        threads.append(solo / two_threads)
        ceilings.append(ceiling)
        efficiencies.append(threads[-1] / ceiling)

    try:
        benchmark.pedantic(paired_round, rounds=PAIRED_ROUNDS.get(size, 3), iterations=1,
                           warmup_rounds=0)
    finally:
        set_threads(2)
        partner.communicate("quit\n")
    fields = dict(problem=problem, size=size, kernel=kernel, n_gas=gas_count(sim))
    records = [_ratio_record("threads-beside-ceiling", threads, **fields),
               _ratio_record("process-ceiling", ceilings, **fields),
               _ratio_record("threads-over-ceiling", efficiencies, **fields)]
    benchmark.extra_info.update({r["kind"]: r["ratio"] for r in records})
    bench_results.extend(records)


def test_memory_order(benchmark, paired_configuration, problem, size, kernel, bench_results):
    """Step time of the same particles in a random memory order, and after
    ``Simulation.reorder`` of that (Morton order), over that in the order
    they were built (a lattice: neighbours in space are close in memory);
    the three are stepped in turn on 2 threads in each round.  The core
    reads neighbours from cell-ordered copies, so this measures what the
    particle arrays' own order still costs as it decays in a long run whose
    particles mix, and what reordering wins back."""
    sim, _ = _simulation(problem, size, kernel)
    mixed = build(problem, size, kernel, shuffle=True)
    reordered = build(problem, size, kernel, shuffle=True)
    reordered.reorder()
    shuffled_ratios, reordered_ratios = [], []

    def paired_round():
        order = [sim, mixed, reordered]
        if len(shuffled_ratios) % 2:
            order.reverse()
        seconds = {id(s): _timed_step(s, 2) for s in order}
        shuffled_ratios.append(seconds[id(mixed)] / seconds[id(sim)])
        reordered_ratios.append(seconds[id(reordered)] / seconds[id(sim)])

    try:
        benchmark.pedantic(paired_round, rounds=PAIRED_ROUNDS.get(size, 3), iterations=1,
                           warmup_rounds=0)
    finally:
        set_threads(2)
    fields = dict(problem=problem, size=size, kernel=kernel, n_gas=gas_count(sim))
    records = [_ratio_record("memory-order", shuffled_ratios, **fields),
               _ratio_record("memory-reordered", reordered_ratios, **fields)]
    benchmark.extra_info.update({r["kind"]: r["ratio"] for r in records})
    bench_results.extend(records)


@pytest.mark.parametrize("size", [10_000, 100_000], ids=["1e4", "1e5"])
def test_shock_scheme_cost(benchmark, size, bench_results):
    """Step time of the 3D Sod tube with the case's own numerics (the shock
    scheme: the viscosity on reconstructed velocities, approach-linear
    conductivity) over that with the textbook dissipation, M6 on 2 threads,
    the two stepped in turn in each round (``-k shock_scheme``)."""
    textbook = build("sod", size, "M6")
    shock = build("sod-shock", size, "M6")
    ratios = []

    def paired_round():
        order = [textbook, shock] if len(ratios) % 2 == 0 else [shock, textbook]
        seconds = {id(s): _timed_step(s, 2) for s in order}
        ratios.append(seconds[id(shock)] / seconds[id(textbook)])

    benchmark.pedantic(paired_round, rounds=PAIRED_ROUNDS.get(size, 3), iterations=1,
                       warmup_rounds=0)
    record = _ratio_record("shock-scheme", ratios, problem="sod", size=size, kernel="M6",
                           n_gas=gas_count(textbook))
    benchmark.extra_info.update(record)
    bench_results.append(record)


def test_size_scaling(benchmark, size_configuration, problem, kernel, threads, bench_results):
    """Time per particle per step at the largest size over that at the
    smallest, the two sizes stepped alternately in each round."""
    sizes = size_configuration
    small = build(problem, sizes[0], kernel)
    large = build(problem, sizes[-1], kernel)
    n_small, n_large = gas_count(small), gas_count(large)
    ratios = []

    def paired_round():
        # Several small steps (median) so that each side takes a comparable time.
        small_seconds = statistics.median(_timed_step(small, threads) for _ in range(5))
        large_seconds = _timed_step(large, threads)
        ratios.append((large_seconds / n_large) / (small_seconds / n_small))

    try:
        benchmark.pedantic(paired_round, rounds=PAIRED_ROUNDS.get(sizes[-1], 3), iterations=1,
                           warmup_rounds=0)
    finally:
        set_threads(2)
    record = _ratio_record("size", ratios, problem=problem, kernel=kernel, threads=threads,
                           small=n_small, large=n_large)
    benchmark.extra_info.update(record)
    bench_results.append(record)
