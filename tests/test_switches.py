"""The entropy and noise triggers of the viscosity switch (av_switch = "entropy",
"entropy-noise"; fortran/step.f90, trigger_alpha), our variants after ideas of
Rosswog (2020, MAGMA2; 2015) with our coefficients, and the published entropy
trigger of Rosswog (2020, ApJ 898, 60) (av_switch = "rosswog2020";
published_entropy_alpha).

Thresholds come from the values measured on 2026-12-14 (in each docstring),
with the margin stated there."""

import functools

import numpy as np
import pytest

from sphbench.cases import load_case
from sphbench.core import Options, Particles, Simulation, SphInputError
from sphbench.exact.riemann import solve
from sphbench.problems import family
from sphbench.schemes import SCHEMES


def _simulation(name, dim, resolution=None, **overrides):
    case = load_case(name)
    params = case.with_overrides(overrides)
    options = case.options(params, dim)
    resolution = case.default_resolution(dim) if resolution is None else resolution
    particles, options = family(case.family).setup(params, options, resolution)
    return Simulation(particles, options, threads=1), params


def _largest_alpha(sim, t_end):
    """The largest alpha of any particle at any step up to t_end."""
    largest = [float(sim.particles.alpha.max())]
    sim.run(t_end, callback=lambda s: largest.append(float(s.particles.alpha.max())))
    return max(largest)


def test_best_entropy_is_best_with_the_entropy_switch():
    differing = {k for k in SCHEMES["best"] if SCHEMES["best-entropy"][k] != SCHEMES["best"][k]}
    assert differing == {"av_switch"} and SCHEMES["best-entropy"]["av_switch"] == "entropy"


def test_best_rosswog2020_is_best_with_the_published_entropy_trigger():
    changed = {k: v for k, v in SCHEMES["best-rosswog2020"].items() if SCHEMES["best"].get(k) != v}
    assert changed == {"av_switch": "rosswog2020"}


def test_best_lincond_is_best_with_the_linear_conductivity_signal():
    changed = {k: v for k, v in SCHEMES["best-lincond"].items() if SCHEMES["best"].get(k) != v}
    assert changed == {"cond_signal": "linear"}


def test_shock_is_the_shock_tubes_numerics_with_reconstruction_and_approach_linear():
    changed = {k: v for k, v in SCHEMES["shock"].items() if SCHEMES["standard"].get(k) != v}
    assert changed == {"kernel": "M6", "eta": 1.0, "alpha_u": 0.5,
                       "cond_signal": "approach-linear", "reconstruction": "van-leer"}


def test_unknown_switch_name_is_a_clear_error():
    with pytest.raises(SphInputError, match="unknown viscosity switch 'entropic'; known: .*"
                                            "entropy, entropy-noise"):
        Options(av_switch="entropic").configure()
    # The core's own check, past the Python names: an id beyond the last switch.
    from sphbench import core
    with pytest.MonkeyPatch.context() as patch:
        patch.setitem(core.AV_SWITCHES, "beyond", max(core.AV_SWITCHES.values()) + 1)
        with pytest.raises(SphInputError, match="unknown viscosity switch id"):
            Options(av_switch="beyond").configure()
    # The relativistic core has no Newtonian entropy to watch.
    for switch in ("entropy", "entropy-noise", "rosswog2020"):
        with pytest.raises(SphInputError, match="does not support the viscosity switches "
                                                "entropy, entropy-noise and rosswog2020"):
            Options(physics="special-relativistic", gamma=4.0 / 3.0,
                    av_switch=switch).configure()


@functools.lru_cache(maxsize=None)
def _largest_alpha_in_advection(dim: int, switch: str) -> float:
    """The largest alpha of best's sine advection with this switch (each run
    once per session: the Cullen & Dehnen reference serves both triggers)."""
    sim, params = _simulation("sine_advection", dim, scheme="best", av_switch=switch,
                              alpha_min=0.0)
    assert sim.options.alpha_min == 0.0
    return _largest_alpha(sim, params["t_end"])


@pytest.mark.parametrize("dim", [1, 2])
@pytest.mark.parametrize("switch", ["entropy", "entropy-noise"])
def test_triggers_stay_silent_in_smooth_advection(dim, switch):
    """Sine advection (smooth, adiabatic, at uniform P) with best's other options
    and alpha_min = 0.  Measured largest alpha over the run: 1.57e-5 (1D) and
    9.33e-5 (2D) for entropy, entropy-noise and cullen-dehnen alike: the Cullen &
    Dehnen part's, the triggers add nothing (E <= 2e-5, h |div v| / c <= 2.5e-4).
    Bounds: the largest alpha < 2e-4, and within 1e-9 of Cullen & Dehnen's alone."""
    largest = {name: _largest_alpha_in_advection(dim, name) for name in (switch, "cullen-dehnen")}
    assert largest[switch] < 2e-4
    assert abs(largest[switch] - largest["cullen-dehnen"]) < 1e-9, largest


def _sound_wave(switch):
    n = 200
    x = (np.arange(n) + 0.5) / n
    c = np.sqrt(5.0 / 3.0 * (2.0 / 3.0))
    particles = Particles.create(x, 1e-3 * c * np.sin(2 * np.pi * x), 1.0 / n, 1.0, 1.0,
                                 eta=2.2)
    options = Options(ndim=1, kernel="WendlandC6", eta=2.2, boundary=("periodic", "open", "open"),
                      av_switch=switch, alpha_min=0.0, alpha_u=0.0)
    return _largest_alpha(Simulation(particles, options, threads=1), 1.0 / c)


@pytest.mark.parametrize("switch", ["entropy", "entropy-noise"])
def test_triggers_stay_silent_in_a_weak_sound_wave(switch):
    """A periodic 1D sound wave of Mach amplitude 1e-3 (smooth compressions and
    expansions, adiabatic), over one sound crossing: measured largest alpha
    4.80e-6 for entropy, entropy-noise and cullen-dehnen alike.  Bounds: < 1e-5,
    and within 1e-9 of Cullen & Dehnen's alone."""
    largest = _sound_wave(switch)
    assert largest < 1e-5
    assert abs(largest - _sound_wave("cullen-dehnen")) < 1e-9


def _sod_alpha(switch):
    sim, params = _simulation("sod", 1, scheme="best", av_switch=switch, alpha_min=0.0)
    sim.run(params["t_end"])
    p = sim.particles
    solution = solve(params["left"], params["right"], sim.options.gamma)
    x_shock = params["x0"] + solution.right_head_speed * sim.time
    return p, x_shock


def test_entropy_trigger_raises_alpha_to_alpha_max_at_the_sod_shock():
    """1D Sod at t = 0.2, best's options without its floor (alpha_min = 0, so
    that the trigger alone shows): measured largest alpha 1.000 (entropy)
    against 0.502 (cullen-dehnen alone), on a particle 0.37 smoothing lengths
    ahead of the exact shock position; in the undisturbed gas more than 0.05
    ahead of the shock alpha <= 1.39e-3 (1.49e-3 with cullen-dehnen: its decay).
    Bounds: >= 0.9 (CD10 alone < 0.9), within 3 h of the shock, < 3e-3 ahead."""
    p, x_shock = _sod_alpha("entropy")
    gas = p.frozen == 0
    peak = np.argmax(np.where(gas, p.alpha, -1.0))
    assert p.alpha[peak] >= 0.9
    assert abs(p.x[peak, 0] - x_shock) < 3 * p.h[peak]
    reference, _ = _sod_alpha("cullen-dehnen")
    assert reference.alpha[reference.frozen == 0].max() < 0.9  # the trigger, not CD10, did it
    ahead = gas & (p.x[:, 0] > x_shock + 0.05)
    assert ahead.any() and p.alpha[ahead].max() < 3e-3


def test_noise_trigger_responds_to_particle_noise():
    """A 2D periodic lattice with random velocities (rms 0.05 c_s, uncorrelated:
    divergences of mixed sign) after 5 steps, alpha_min = 0: measured mean
    (largest) alpha entropy 0.0207 (0.139), entropy-noise 0.0830 (0.892),
    cullen-dehnen 0.0205 (0.139).  Bounds: entropy-noise's mean > 2.5x entropy's
    and > 0.05; its largest > 0.5."""
    alpha = {}
    for switch in ("entropy", "entropy-noise"):
        rng = np.random.default_rng(1)   # the same velocities for both
        n = 24
        grid = (np.arange(n) + 0.5) / n
        x = np.stack(np.meshgrid(grid, grid, indexing="ij"), axis=-1).reshape(-1, 2)
        c = np.sqrt(5.0 / 3.0 * (2.0 / 3.0))
        v = rng.normal(0.0, 0.05 * c / np.sqrt(2.0), x.shape)
        particles = Particles.create(x, v, 1.0 / n**2, 1.0, 1.0, eta=2.2)
        options = Options(ndim=2, kernel="WendlandC6", eta=2.2, av_switch=switch,
                          alpha_min=0.0, alpha_u=0.0, boundary=("periodic", "periodic", "open"))
        sim = Simulation(particles, options, threads=1)
        for _ in range(5):
            sim.step()
        alpha[switch] = particles.alpha.copy()
    noisy, plain = alpha["entropy-noise"], alpha["entropy"]
    assert noisy.mean() > 2.5 * plain.mean() and noisy.mean() > 0.05, (noisy.mean(), plain.mean())
    assert noisy.max() > 0.5


def test_rosswog2020_trigger_alpha_is_the_published_formula():
    """One step of the 1D Sod tube with av_switch = "rosswog2020": every
    particle's new alpha against the paper's formula evaluated here from the
    state before and after the step (K = u rho^(1 - gamma), tau = h / c_s of the
    core's final state, thresholds 1e-4 and 5e-2, decay over 30 tau to
    alpha_min).  Measured at the 41st step (10 particles raised, 710 decaying):
    largest difference 5.7e-14; bound 1e-12."""
    sim, params = _simulation("sod", 1, scheme="best", av_switch="rosswog2020", alpha_min=0.1)
    for _ in range(40):
        sim.step()
    p = sim.particles
    gamma = sim.options.gamma
    entropy_old = p.u * p.rho ** (1.0 - gamma)
    alpha_old = p.alpha.copy()
    dt = sim.step()
    tau = p.h / p.sound_speed
    violation = np.abs(p.u * p.rho ** (1.0 - gamma) - entropy_old) / entropy_old * tau / dt
    with np.errstate(divide="ignore"):
        x = np.clip((np.log(violation) - np.log(1e-4)) / (np.log(5e-2) - np.log(1e-4)), 0, 1)
    wanted = sim.options.alpha_max * (6 * x**5 - 15 * x**4 + 10 * x**3)
    decayed = 0.1 + (alpha_old - 0.1) * np.exp(-dt / (30 * tau))
    expected = np.where(wanted >= alpha_old, wanted, decayed)
    gas = p.frozen == 0
    assert np.abs(p.alpha[gas] - expected[gas]).max() < 1e-12
    assert (wanted[gas] >= alpha_old[gas]).any() and (wanted[gas] < alpha_old[gas]).any()


def test_rosswog2020_trigger_marks_the_sod_shock_and_nothing_else():
    """1D Sod at t = 0.2 with best's options, av_switch = "rosswog2020" and
    alpha_min = 0: measured largest alpha 1.000, on a particle 0.38 smoothing
    lengths ahead of the exact shock position; alpha = 0 exactly in the gas
    more than 0.06 ahead of it.  Bounds: >= 0.9, within 3 h, < 1e-12 ahead.
    (Until the reconstructed viscosity stopped acting on separating pairs,
    2026-12-20, alpha was 0 from 0.05 ahead; now the particle 0.053 ahead,
    3.9 h, has alpha 1.3e-3 and the next, 0.059 ahead, 0.)"""
    p, x_shock = _sod_alpha("rosswog2020")
    gas = p.frozen == 0
    peak = np.argmax(np.where(gas, p.alpha, -1.0))
    assert p.alpha[peak] >= 0.9
    assert abs(p.x[peak, 0] - x_shock) < 3 * p.h[peak]
    ahead = gas & (p.x[:, 0] > x_shock + 0.06)
    assert ahead.any() and p.alpha[ahead].max() < 1e-12


@pytest.mark.parametrize("dim", [1, 2])
def test_rosswog2020_trigger_stays_silent_in_smooth_advection(dim):
    """Sine advection with best's options, av_switch = "rosswog2020" and
    alpha_min = 0: measured largest alpha over the run 0 in 1D and 2D (the
    entropy violation stays below the paper's lower threshold 1e-4).  Bound:
    < 1e-12."""
    assert _largest_alpha_in_advection(dim, "rosswog2020") < 1e-12
