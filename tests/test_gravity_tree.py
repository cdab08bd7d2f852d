"""Self-gravity by the tree (fortran/gravity_tree.f90) against a direct
O(N^2) sum in numpy, against analytic spheres, and for its conservation and
determinism.  The force errors over the opening angle are the table of the
issue; each gate is the value measured on 2026-12-17 (3000 particles, seeds
below, leaves of 24) with a margin of 1.5, so a change that makes the tree
less accurate fails."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from sphbench.core import SphInputError, gravity_field, set_threads, softened_kernel
from sphbench.exact.gravity import plummer_field, uniform_sphere_field
from sphbench.ics.lattice import cell_sides, fill_box
from sphbench.ics.spheres import clumpy, plummer_sphere, uniform_sphere

N = 3000
DISTRIBUTIONS = {
    "uniform": lambda: uniform_sphere(N, seed=1),
    "plummer": lambda: plummer_sphere(N, seed=2),
    "clumpy": lambda: clumpy(N, seed=3),
}

#: (distribution, theta): measured (median, 99th percentile, largest) of
#: |a_tree - a_direct| / |a_direct| over the particles.
MEASURED_FORCE_ERRORS = {
    ("uniform", 0.3): (8.61e-5, 4.27e-4, 2.37e-3),
    ("uniform", 0.5): (8.78e-4, 4.95e-3, 4.55e-2),
    ("uniform", 0.7): (2.03e-3, 1.63e-2, 8.71e-2),
    ("plummer", 0.3): (9.46e-5, 3.70e-3, 1.19e-2),
    ("plummer", 0.5): (1.04e-3, 1.22e-2, 2.59e-2),
    ("plummer", 0.7): (1.31e-3, 1.23e-2, 2.57e-2),
    ("clumpy", 0.3): (5.23e-5, 4.02e-3, 1.27e-2),
    ("clumpy", 0.5): (1.87e-4, 1.38e-2, 1.55e-1),
    ("clumpy", 0.7): (3.22e-4, 1.65e-2, 1.64e-1),
}
MARGIN = 1.5


def direct_sum(x, mass, h, kernel="M4"):
    """The softened field of every particle by summing all pairs:
    a_a = -sum_b m_b (phi'(r, h_a) + phi'(r, h_b)) / 2 e_ab and
    Phi_a = sum_b m_b (phi(r, h_a) + phi(r, h_b)) / 2, self term included."""
    n = len(mass)
    acc = np.zeros((n, 3))
    potential = np.zeros(n)
    for a in range(n):
        d = x[a] - x
        r = np.sqrt(np.sum(d * d, axis=1))
        phi_a, f_a = softened_kernel(kernel, r / h[a])
        phi_b, f_b = softened_kernel(kernel, r / h)
        radial = 0.5 * (f_a / h[a] ** 2 + f_b / h**2)
        r[a] = 1.0
        terms = -(mass * radial / r)[:, None] * d
        terms[a] = 0.0
        acc[a] = terms.sum(axis=0)
        potential[a] = np.sum(mass * 0.5 * (phi_a / h[a] + phi_b / h))
    return acc, potential


def _softening(x):
    """h with about 32 neighbours within the M4 support 2h."""
    distance, _ = cKDTree(x).query(x, k=33)
    return distance[:, -1] / 2.0


@pytest.fixture(scope="module")
def references():
    out = {}
    for name, make in DISTRIBUTIONS.items():
        x = make()
        mass = np.full(N, 1.0 / N)
        h = _softening(x)
        out[name] = (x, mass, h, *direct_sum(x, mass, h))
    return out


@pytest.mark.parametrize("name,theta", list(MEASURED_FORCE_ERRORS))
def test_force_errors_over_the_opening_angle(references, name, theta):
    x, mass, h, acc, potential = references[name]
    field = gravity_field(x, mass, h, opening_angle=theta)
    error = np.linalg.norm(field.acc - acc, axis=1) / np.linalg.norm(acc, axis=1)
    median, p99, largest = MEASURED_FORCE_ERRORS[(name, theta)]
    assert np.median(error) <= MARGIN * median
    assert np.percentile(error, 99) <= MARGIN * p99
    assert error.max() <= MARGIN * largest
    # The potential is no worse than the force.
    assert np.max(np.abs(field.potential - potential) / np.abs(potential)) < 5e-3


@pytest.mark.parametrize("name", list(DISTRIBUTIONS))
def test_zero_opening_angle_is_the_direct_sum(references, name):
    x, mass, h, acc, potential = references[name]
    field = gravity_field(x, mass, h, opening_angle=0.0)
    assert field.multipole_interactions == 0
    assert field.particle_interactions == N * (N - 1) // 2
    np.testing.assert_allclose(field.acc, acc, rtol=1e-11, atol=1e-13 * np.abs(acc).max())
    np.testing.assert_allclose(field.potential, potential, rtol=1e-12)


@pytest.mark.parametrize("theta", [0.3, 0.5, 0.7])
def test_momentum_is_conserved_to_round_off(references, theta):
    """Mutual multipole interactions expanded about centres of mass (Dehnen
    2000): the total force vanishes to round-off, not to the force error."""
    x, mass, h, *_ = references["clumpy"]
    field = gravity_field(x, mass, h, opening_angle=theta)
    total = np.abs((mass[:, None] * field.acc).sum(axis=0)).max()
    scale = np.sum(mass * np.linalg.norm(field.acc, axis=1))
    assert total < 1e-14 * scale


def test_the_same_bits_for_any_thread_count_and_memory_order(references):
    x, mass, h, *_ = references["clumpy"]
    set_threads(1)
    one = gravity_field(x, mass, h, opening_angle=0.5)
    set_threads(2)
    two = gravity_field(x, mass, h, opening_angle=0.5)
    order = np.random.default_rng(5).permutation(N)
    shuffled = gravity_field(x[order], mass[order], h[order], opening_angle=0.5)
    back = np.argsort(order)
    np.testing.assert_array_equal(one.acc, two.acc)
    np.testing.assert_array_equal(one.potential, two.potential)
    np.testing.assert_array_equal(shuffled.acc[back], one.acc)
    np.testing.assert_array_equal(shuffled.potential[back], one.potential)


@pytest.mark.parametrize("name", ["clumpy", "plummer"])
def test_wanted_particles_get_the_same_bits_from_a_pruned_walk(references, name):
    """An MPI rank of sphcore walks its tree only for its own particles (the
    distributed tree, fortran/gravity_mpi.f90, rests on it): a contiguous
    slab (as a rank's domain is), a scattered tenth and a single particle get
    the bits of the full evaluation, the others zero, and the walk sums fewer
    interactions."""
    x, mass, h, *_ = references[name]
    full = gravity_field(x, mass, h, opening_angle=0.5)
    slab = x[:, 0] < np.quantile(x[:, 0], 0.25)
    scattered = np.random.default_rng(11).random(len(mass)) < 0.1
    single = np.zeros(len(mass), dtype=bool)
    single[17] = True
    for wanted in (slab, scattered, single):
        part = gravity_field(x, mass, h, opening_angle=0.5, wanted=wanted)
        np.testing.assert_array_equal(part.acc[wanted], full.acc[wanted])
        np.testing.assert_array_equal(part.potential[wanted], full.potential[wanted])
        assert not part.acc[~wanted].any() and not part.potential[~wanted].any()
        assert part.multipole_interactions < full.multipole_interactions
    with pytest.raises(SphInputError, match="wanted must be"):
        gravity_field(x, mass, h, wanted=slab[:-1])


def test_homogeneous_sphere_against_the_analytic_field():
    """An fcc lattice cut to a sphere (no Poisson noise): the tree's field
    inside against a = -G M r / R^3 and Phi = -G M (3 R^2 - r^2) / (2 R^3).
    Measured: median relative force error 2.3e-3, potential 1.1e-3 (the
    lattice's surface and the softening)."""
    spacing = 0.05
    x = fill_box("fcc", (-1.0, -1.0, -1.0), (1.0, 1.0, 1.0), cell_sides("fcc", 3, spacing**3))
    x = x[np.linalg.norm(x, axis=1) < 1.0]
    n = len(x)
    mass = np.full(n, 1.0 / n)
    field = gravity_field(x, mass, np.full(n, spacing), opening_angle=0.5)
    acc, potential = uniform_sphere_field(x)
    r = np.linalg.norm(x, axis=1)
    inner = (r > 0.2) & (r < 0.8)
    force_error = (np.linalg.norm(field.acc - acc, axis=1)[inner]
                   / np.linalg.norm(acc, axis=1)[inner])
    assert np.median(force_error) < MARGIN * 2.3e-3
    assert np.median(np.abs(field.potential / potential - 1.0)[inner]) < MARGIN * 1.1e-3


def test_plummer_sphere_against_the_analytic_field():
    """Random points of a Plummer sphere cut at 20 a, softening 0.05 a, r < 3 a:
    the median force error against a = -G M_P r / (r^2 + a^2)^(3/2) is Poisson
    noise (measured 0.110 at 3e3 points, 0.043 at 3e4), of the potential
    2.8e-3 at 3e4."""
    errors = {}
    for n in (3000, 30000):
        x = plummer_sphere(n, seed=7)
        mass = np.full(n, 1.0 / n)
        field = gravity_field(x, mass, np.full(n, 0.05), opening_angle=0.5)
        acc, potential = plummer_field(x, truncation=20.0)
        inner = np.linalg.norm(x, axis=1) < 3.0
        errors[n] = (np.median(np.linalg.norm(field.acc - acc, axis=1)[inner]
                               / np.linalg.norm(acc, axis=1)[inner]),
                     np.median(np.abs(field.potential / potential - 1.0)[inner]))
    assert errors[30000][0] < MARGIN * 0.043
    assert errors[30000][1] < MARGIN * 2.8e-3
    # Noise: it falls with N (as 1/sqrt(N) would give 0.32).
    assert errors[30000][0] < 0.5 * errors[3000][0]


def test_bad_input_is_an_error():
    x = uniform_sphere(10)
    with pytest.raises(SphInputError, match="opening angle"):
        gravity_field(x, np.ones(10), np.ones(10), opening_angle=1.0)
    with pytest.raises(SphInputError, match="opening angle"):
        gravity_field(x, np.ones(10), np.ones(10), opening_angle=-0.1)
    with pytest.raises(SphInputError, match="softening"):
        gravity_field(x, np.ones(10), -np.ones(10))
    with pytest.raises(SphInputError, match="shape"):
        gravity_field(x[:, :2], np.ones(10), np.ones(10))
    bad = x.copy()
    bad[3, 1] = np.nan
    with pytest.raises(Exception, match="not finite"):
        gravity_field(bad, np.ones(10), np.ones(10))
