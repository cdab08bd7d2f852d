"""A second process that steps its own copy of a benchmark problem on one
thread when told to: the partner of ``test_process_ceiling``.

Protocol on stdin/stdout, one line each: it prints ``ready`` once the problem
is built; then for every ``step`` it reads it steps once and prints the
seconds it took; ``quit`` (or end of input) ends it.

``step_worker.py PROBLEM SIZE KERNEL loop THREADS`` instead steps without
pause on THREADS threads until killed: the competing OpenMP program of
``test_bench_contention.py``.
"""

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from problems import build  # noqa: E402
from sphbench.core import set_threads  # noqa: E402


def main(problem: str, size: str, kernel: str, mode: str = "steps", threads: str = "1") -> None:
    sim = build(problem, int(float(size)), kernel)
    set_threads(int(threads))
    print("ready", flush=True)
    if mode == "loop":
        while True:               # a competitor that never pauses, until killed
            sim.step()
    for line in sys.stdin:
        if line.strip() != "step":
            break
        start = time.perf_counter()
        sim.step()
        print(f"{time.perf_counter() - start!r}", flush=True)


if __name__ == "__main__":
    main(*sys.argv[1:6])
