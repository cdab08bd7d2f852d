"""Results are bit for bit the same for any number of OpenMP threads."""

import numpy as np
import pytest

from sphbench.core import Simulation, max_threads, set_threads
from sphbench.cases import load_case
from sphbench.problems import shock_tube

FIELDS = ("x", "v", "u", "rho", "h", "omega", "acc", "dudt", "alpha", "alpha_u", "divv")


def _run(threads, steps=30, **changes):
    case = load_case("sod")
    params = case.with_overrides({"av_switch": "cullen-dehnen", "cond_switch": "price2008",
                                  "pairs_per_thread": 0.0, **changes})
    particles, options = shock_tube.setup(params, case.options(params, 3), 30)
    sim = Simulation(particles, options, threads=threads)
    for _ in range(steps):
        sim.step()
    return particles


@pytest.mark.parametrize("changes", [{}, {"gradient": "matrix", "volume": "pressure"},
                                     {"av_switch": "entropy-noise"},
                                     {"av_switch": "rosswog2020", "alpha_min": 0.1},
                                     {"gradient": "matrix", "cond_signal": "linear"},
                                     {"cond_signal": "approach-linear",
                                      "reconstruction": "van-leer"}])
def test_one_and_two_threads_agree_bit_for_bit(changes):
    try:
        one = _run(1, **changes)
        two = _run(2, **changes)
    finally:
        set_threads(2)
    for name in FIELDS:
        a, b = getattr(one, name), getattr(two, name)
        assert np.array_equal(a, b), f"{name} differs between 1 and 2 threads"


def test_thread_count_is_applied():
    set_threads(1)
    assert max_threads() == 1
    set_threads(2)
    assert max_threads() == 2


def test_small_steps_use_fewer_threads():
    """A 1D tube of 720 particles (~6 neighbours each) steps on one thread of
    two: its parallel regions are too short to share, and beside another busy
    program a second thread made it up to 95 times slower (issue 21).  A 3D
    tube of a few thousand particles keeps both; pairs_per_thread = 0 keeps
    every thread for any size."""
    case = load_case("sod")
    previous = max_threads()
    try:
        for dim, resolution, threads in ((1, 1280, 1), (3, 30, 2)):
            options = case.options(case.parameters, dim)
            particles, options = shock_tube.setup(case.parameters, options, resolution)
            assert Simulation(particles, options, threads=2).step_threads == threads, dim
            everything = Simulation(particles, options.with_(pairs_per_thread=0.0), threads=2)
            assert everything.step_threads == 2
        assert Simulation(particles, options, threads=1).step_threads == 1
    finally:
        set_threads(previous)


def test_team_size_changes_no_result():
    """The same bits whether a small 1D tube steps on the team the rule
    chooses (one thread) or on both threads."""
    case = load_case("sod")
    runs = []
    for pairs_per_thread in (1.0e4, 0.0):
        options = case.options(case.parameters, 1).with_(pairs_per_thread=pairs_per_thread)
        particles, options = shock_tube.setup(case.parameters, options, 320)
        sim = Simulation(particles, options, threads=2)
        for _ in range(20):
            sim.step()
        runs.append(particles)
    for name in FIELDS:
        assert np.array_equal(getattr(runs[0], name), getattr(runs[1], name)), name


def test_set_up_runs_on_the_threads_the_run_is_given(monkeypatch):
    """run_case(threads=1): the polytrope's relaxation, a simulation of its own
    made without a thread count, runs on one thread too (as ``converge --jobs``
    promises each worker)."""
    from sphbench.problems import polytrope
    from sphbench.runner import run_case
    seen = []
    real = polytrope.Simulation

    def recording(*args, **kwargs):
        seen.append(max_threads())
        return real(*args, **kwargs)

    monkeypatch.setattr(polytrope, "Simulation", recording)
    before = max_threads()
    set_threads(2)
    try:
        run_case(load_case("polytrope"), 3, resolution=4, threads=1,
                 overrides={"t_end": 0.0, "relax_time": 0.01})
        assert seen == [1]
    finally:
        set_threads(before)
