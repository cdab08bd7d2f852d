"""A step on 1 and 2 threads on a quiet machine and beside a competing
process (issue 21: a small problem must never run many times slower on 2
threads because another program uses a core):

    .venv/bin/python -m pytest benchmarks --benchmark-only -k contention

Competitors, each started before the rounds and killed after them:
* ``none``: the machine as it is;
* ``spinner``: a process spinning on one core (a pure Python loop);
* ``openmp``: another OpenMP program stepping its own 3D box (1e4
  particles) on 2 threads without pause (``step_worker.py ... loop 2``),
  about 1.5-2 cores busy.

Problems: the catalogue's 1D Sod tube at its default resolution (720 gas
particles, thousands of small steps), a 3D box of 1e4 and one of 1e5
particles.  Each round times ``STEPS`` steps on 1 thread and then on 2; the
summary prints the median over the rounds of time(2 threads) / time(1
thread) for each problem and competitor: at most about 1 is the aim.
"""

import statistics
import subprocess
import sys
import time
from pathlib import Path

import pytest

from problems import build
from sphbench.cases import load_case
from sphbench.core import Simulation, set_threads
from sphbench.problems import shock_tube

HERE = Path(__file__).parent
ROUNDS = 5
#: Steps per timing: enough for ~0.1-1 s on one thread.
STEPS = {"sod1d": 200, "box-1e4": 5, "box-1e5": 1}
COMPETITORS = ("none", "spinner", "openmp")
SPIN = "while True: pass"


def _problem(name):
    if name == "sod1d":
        case = load_case("sod")
        options = case.options(case.parameters, 1)
        particles, options = shock_tube.setup(case.parameters, options,
                                              case.default_resolution(1))
        return Simulation(particles, options, threads=2)
    return build("box", int(float(name.split("-")[1])), "M4")


def _competitor(kind):
    if kind == "none":
        return None
    if kind == "spinner":
        return subprocess.Popen([sys.executable, "-c", SPIN])
    process = subprocess.Popen([sys.executable, str(HERE / "step_worker.py"), "box", "1e4", "M4",
                                "loop", "2"], stdout=subprocess.PIPE, text=True, cwd=HERE)
    if process.stdout.readline().strip() != "ready":
        raise RuntimeError("step_worker.py did not start")
    return process


def _timed(sim, threads, steps):
    set_threads(threads)
    start = time.perf_counter()
    for _ in range(steps):
        sim.step()
    return time.perf_counter() - start


@pytest.mark.parametrize("competitor", COMPETITORS)
@pytest.mark.parametrize("name", list(STEPS))
def test_contention(benchmark, name, competitor, bench_results):
    sim = _problem(name)
    sim.step()
    steps = STEPS[name]
    process = _competitor(competitor)
    time.sleep(0.5 if process else 0.0)      # let the competitor reach its loop
    ratios, singles = [], []

    def paired_round():
        one = _timed(sim, 1, steps)
        two = _timed(sim, 2, steps)
        singles.append(one / steps)
        ratios.append(two / one)

    try:
        benchmark.pedantic(paired_round, rounds=ROUNDS, iterations=1, warmup_rounds=0)
    finally:
        set_threads(2)
        if process is not None:
            process.kill()
            process.wait()
    record = {"kind": "contention", "problem": name, "competitor": competitor,
              "n_gas": int(sim.particles.gas.sum()), "ratio": statistics.median(ratios),
              "ratio_min": min(ratios), "ratio_max": max(ratios),
              "step_1thread_s": statistics.median(singles)}
    benchmark.extra_info.update(record)
    bench_results.append(record)


def summary(write, results):
    """The contention section of the benchmark summary (called by conftest)."""
    rows = [r for r in results if r.get("kind") == "contention"]
    if not rows:
        return
    write("")
    write("step time on 2 threads / on 1 thread, beside a competing process "
          "(median [min, max] of the rounds)")
    for r in rows:
        write(f"  {r['problem']:8} {r['n_gas']:7d} {r['competitor']:8} {r['ratio']:.2f} "
              f"[{r['ratio_min']:.2f}, {r['ratio_max']:.2f}]   1 thread "
              f"{r['step_1thread_s'] * 1e3:.2f} ms/step")
