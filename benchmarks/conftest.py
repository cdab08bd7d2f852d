"""Benchmarks (pytest-benchmark): run with
    .venv/bin/python -m pytest benchmarks --benchmark-only [--bench-sizes 1e4,1e5,1e6]
They are not part of the test suite (testpaths = tests).  The summary table
at the end gives the throughput figures and the ratios measured in the run."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

_RESULTS = []


def pytest_addoption(parser):
    parser.addoption("--bench-sizes", dest="bench_sizes", default="1e4,1e5",
                     help="comma-separated gas-particle numbers (default 1e4,1e5)")


@pytest.fixture(scope="session")
def bench_results():
    return _RESULTS


def pytest_terminal_summary(terminalreporter):
    parts = [r for r in _RESULTS if "problem" in r and "part" in r]
    if not parts and not _RESULTS:
        return
    write = terminalreporter.write_line
    import test_bench_contention
    import test_bench_gr
    import test_bench_gravity
    import test_bench_mpi
    test_bench_gravity.summary(write, _RESULTS)
    test_bench_mpi.summary(write, _RESULTS)
    test_bench_gr.summary(write, _RESULTS)
    test_bench_contention.summary(write, _RESULTS)
    if not parts and not any(r.get("kind") in ("threads", "size", "process-ceiling",
                                               "shock-scheme") for r in _RESULTS):
        return
    write("")
    write("sphbench core throughput (median of the rounds; one run, side by side)")
    write(f"{'problem':7} {'N_gas':>8} {'kernel':6} {'T':>2} {'part':10} {'ms':>9} "
          f"{'updates/s':>10} {'/thread':>10} {'ns/inter':>9} {'nb':>5} {'B/part':>7}")
    for r in parts:
        memory = f"{r['bytes_per_particle']:7.0f}" if "bytes_per_particle" in r else ""
        write(f"{r['problem']:7} {r['n_gas']:8d} {r['kernel']:6} {r['threads']:2d} "
              f"{r['part']:10} {r['seconds'] * 1e3:9.1f} {r['updates_per_s']:10.3e} "
              f"{r['updates_per_s_per_thread']:10.3e} {r['ns_per_interaction']:9.2f} "
              f"{r['neighbours_per_particle']:5.0f} {memory}")
    index = {(r["problem"], r["size"], r["kernel"], r["threads"], r["part"]): r for r in parts}
    write("")
    write("1 -> 2 threads (time with 1 / time with 2)")
    for (problem, size, kernel, threads, part), r in index.items():
        two = index.get((problem, size, kernel, 2, part))
        if threads == 1 and two:
            write(f"  {problem:5} {size:8.0e} {kernel} {part:10} {r['seconds'] / two['seconds']:.2f}")
    sizes = sorted({r["size"] for r in parts})
    if len(sizes) > 1:
        write("")
        write(f"time per particle per step, {sizes[-1]:.0e} over {sizes[0]:.0e} "
              "(1.0 = flat cost)")
        for (problem, size, kernel, threads, part), r in index.items():
            small = index.get((problem, sizes[0], kernel, threads, part))
            if size == sizes[-1] and part == "step" and small:
                ratio = (r["seconds"] / r["n_gas"]) / (small["seconds"] / small["n_gas"])
                write(f"  {problem:5} {kernel} {threads}T {ratio:.2f}")
    labels = {"threads": "1 -> 2 threads",
              "threads-beside-ceiling": "1 -> 2 threads (beside)",
              "process-ceiling": "2 processes / 1 (ceiling)",
              "threads-over-ceiling": "2 threads / ceiling",
              "memory-order": "shuffled / built order",
              "memory-reordered": "reordered / built order",
              "shock-scheme": "shock scheme / textbook"}
    paired = [r for r in _RESULTS if r.get("kind") in (*labels, "size")]
    if paired:
        write("")
        write("paired ratios (both sides timed alternately in each round; "
              "median [min, max] of the rounds)")
        for r in paired:
            if r["kind"] in labels:
                label = f"{labels[r['kind']]:26} {r['problem']:5} {r['n_gas']:8d} {r['kernel']}"
            else:
                label = (f"cost per particle {r['large']} / {r['small']}  "
                         f"{r['problem']:5} {r['kernel']} {r['threads']}T")
            write(f"  {label:52} {r['ratio']:.3f} [{r['ratio_min']:.3f}, {r['ratio_max']:.3f}]"
                  f"  ({r['rounds']} rounds)")
    for r in _RESULTS:
        if r.get("part") == "python-overhead":
            write("")
            write(f"Python layer: {100 * r['share']:.3g} % of a step at N = {r['n_gas']}")
