"""No process outlives the command that started it: ``kill -9`` of
``sphbench nightly`` or ``sphbench suite --jobs 2`` (the parent only, as a
user's ``kill -9 PID`` does) leaves none of their workers running, and the
next nightly runs normally."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from test_nightly import SLOW, _environment, sphbench

#: How long the workers may take to go after their parent, in seconds.
GRACE_S = 5.0


def _session_processes(session: int) -> dict[int, str]:
    """Live (not zombie) processes of a session: pid -> command line."""
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            fields = stat[stat.rindex(")") + 2:].split()
            if int(fields[3]) != session or fields[0] == "Z":
                continue
            found[int(entry.name)] = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, ValueError, IndexError):
            continue            # the process ended while we looked
    return found


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("command", [["nightly", "--no-report"], ["suite", "--jobs", "2"]],
                         ids=["nightly", "suite-jobs-2"])
def test_kill_9_of_the_parent_leaves_no_worker(tmp_path, command):
    cases = {"b_slow": SLOW, "c_slow": SLOW.replace('name = "b_slow"', 'name = "c_slow"')}
    env = _environment(tmp_path, cases)
    victim = subprocess.Popen([sys.executable, "-m", "sphbench", *command], env=env,
                              cwd=tmp_path, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        workers = {}
        while time.monotonic() < deadline:     # until a worker runs a case
            workers = {pid: line for pid, line in _session_processes(victim.pid).items()
                       if pid != victim.pid and "multiprocessing" in line}
            if workers:
                break
            assert victim.poll() is None, "the command ended before it could be killed"
            time.sleep(0.05)
        assert workers, "no worker process appeared"
        time.sleep(0.5)                         # the worker is inside the core by now
        os.kill(victim.pid, signal.SIGKILL)     # the parent alone
        victim.wait()
        deadline = time.monotonic() + GRACE_S
        while _session_processes(victim.pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = _session_processes(victim.pid)
        assert not left, f"still running after the parent's kill -9: {left}"
    finally:
        try:
            os.killpg(victim.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        victim.wait()
    if command[0] == "nightly":
        proc = sphbench("nightly", "--no-report", env=env, cwd=tmp_path, check_rc=0)
        assert "marked interrupted run(s) 1 as aborted" in proc.stdout


#: Workers of sphbench's pools (worker_context) stepping on two threads each,
#: started by a process that has run the core's OpenMP regions on two threads.
_POOL_AFTER_OPENMP = """
from concurrent.futures import ProcessPoolExecutor
import numpy as np
from sphbench.core import Options, Particles, Simulation
from sphbench.processes import worker_context


def steps(threads):
    x = np.linspace(0.0, 1.0, 400, endpoint=False)[:, None]
    particles = Particles.create(x, np.zeros_like(x), mass=1.0 / 400, u=1.0, rho=1.0, eta=1.2)
    options = Options(ndim=1, boundary=("periodic", "open", "open"), lower=(0.0, 0.0, 0.0),
                      upper=(1.0, 1.0, 1.0), pairs_per_thread=0.0)
    sim = Simulation(particles, options, threads=threads)
    sim.step()
    return sim.steps


if __name__ == "__main__":
    steps(2)
    with ProcessPoolExecutor(max_workers=2, mp_context=worker_context()) as pool:
        print("steps", sum(pool.map(steps, [2, 2])))
"""


def test_worker_pools_start_after_openmp_ran_in_the_parent(tmp_path):
    """The pools of ``converge --jobs`` and the scheme matrix in a process that
    has already stepped a simulation: workers forked from it waited forever at
    their first parallel region (libgomp's thread team is copied, its threads
    are not; the nightly tier's convergence studies inside a pytest worker hung
    so, in the polytrope's relaxation); spawned workers run."""
    script = tmp_path / "pool.py"
    script.write_text(_POOL_AFTER_OPENMP)
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "steps 2" in done.stdout
