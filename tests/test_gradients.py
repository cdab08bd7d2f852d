"""Matrix (integral-approach) gradients against kernel gradients.

The seed lecture's experiment (and Rosswog 2015, fig. 1): particles on a
lattice with known volumes, a linearly rising field; the matrix gradient is
exact to round-off, the kernel gradient is not, by many orders of magnitude.
"""

import numpy as np
import pytest

from sphbench.cases import load_case
from sphbench.core import Options, Particles, Simulation, SphInputError, gradient_estimate
from sphbench.ics.lattice import cell_sides, fill_box
from sphbench.problems import family

SLOPE = np.array([0.7, -0.3, 0.2])
LATTICES = [(1, "line", 64), (2, "hexagonal", 40), (2, "cubic", 40), (3, "cubic", 16),
            (3, "fcc", 16)]
KERNELS = [("M4", 1.2), ("M6", 1.2), ("WendlandC6", 1.6), ("WendlandC6", 2.2)]


def _lattice(ndim, kind, per_side):
    volume = (1.0 / per_side) ** ndim
    x = fill_box(kind, np.zeros(ndim), np.ones(ndim), cell_sides(kind, ndim, volume))
    # Particles whose kernel sees no edge of the lattice.
    interior = np.all((x > 0.3) & (x < 0.7), axis=1)
    return x, volume, interior


@pytest.mark.parametrize("kernel,eta", KERNELS)
@pytest.mark.parametrize("ndim,kind,per_side", LATTICES)
def test_matrix_gradient_of_linear_field_is_exact_on_a_lattice(ndim, kind, per_side, kernel,
                                                               eta):
    x, volume, interior = _lattice(ndim, kind, per_side)
    field = 1.0 + x @ SLOPE[:ndim]
    options = Options(ndim=ndim, kernel=kernel, eta=eta)
    h = eta * volume ** (1.0 / ndim)
    errors = {}
    for method in ("kernel", "matrix"):
        gradient = gradient_estimate(options, x, h, volume, field, method)
        errors[method] = np.max(np.abs(gradient[interior] - SLOPE[:ndim]))
    assert errors["matrix"] < 1e-13
    # Seed lecture: "accuracy improvement by orders of magnitude"; measured
    # 5e10 - 7e12 here, the claim tested is 8 orders.
    assert errors["kernel"] > 1e8 * errors["matrix"], errors


def test_matrix_gradient_is_exact_on_a_disordered_distribution(rng):
    """Linear exactness does not need a lattice (Garcia-Senz et al. 2012)."""
    x, volume, interior = _lattice(2, "hexagonal", 40)
    x = x + rng.normal(0.0, 0.2 * volume**0.5, x.shape)
    field = 1.0 + x @ SLOPE[:2]
    options = Options(ndim=2, kernel="WendlandC6", eta=1.6)
    h = rng.uniform(1.4, 1.8, len(x)) * volume**0.5
    gradient = gradient_estimate(options, x, h, volume, field, "matrix")
    assert np.max(np.abs(gradient[interior] - SLOPE[:2])) < 1e-12
    kernel = gradient_estimate(options, x, h, volume, field, "kernel")
    assert np.max(np.abs(kernel[interior] - SLOPE[:2])) > 1e-3


def test_singular_matrix_is_reported():
    """Particles on a line in 2D: their tensor has no extent across it."""
    x = np.stack([np.linspace(0, 1, 20), np.full(20, 0.5)], axis=1)
    with pytest.raises(Exception, match="gradient matrix of particle"):
        gradient_estimate(Options(ndim=2, kernel="M4"), x, 0.1, 0.05, x[:, 0], "matrix")


def test_unknown_gradient_method_is_an_input_error():
    with pytest.raises(SphInputError, match="unknown gradient"):
        gradient_estimate(Options(ndim=1), np.zeros((3, 1)), 1.0, 1.0, np.zeros(3), "exact")


@pytest.mark.parametrize("gradient", ["kernel", "matrix"])
@pytest.mark.parametrize("ndim,kind,per_side", [(2, "hexagonal", 40), (3, "fcc", 24)])
def test_pressure_force_of_linear_pressure_on_a_lattice(ndim, kind, per_side, gradient):
    """The momentum equation itself: a linear pressure accelerates a lattice
    uniformly (the interior is two supports from the edges, where rho is
    uniform).  With matrix gradients this is the IAD_0 property; with the
    grad-h kernel gradients it holds too on these symmetric lattices (there
    Omega normalises the isotropic second moment of grad W), which is why the
    experiment above uses the plain kernel estimate at fixed h."""
    x, volume, interior = _lattice(ndim, kind, per_side)
    gamma = 5.0 / 3.0
    pressure = 1.0 + x @ SLOPE[:ndim]
    particles = Particles.create(x, np.zeros_like(x), volume, pressure / (gamma - 1.0), 1.0,
                                 eta=1.2)
    options = Options(ndim=ndim, kernel="M6", eta=1.2, gamma=gamma, alpha=0.0,
                      alpha_min=0.0, alpha_max=0.0, alpha_u=0.0, gradient=gradient)
    Simulation(particles, options)
    # P = (gamma - 1) rho u with the summed rho, uniform in the interior:
    # dv/dt = -grad P / rho = -SLOPE.
    assert np.max(np.abs(particles.acc[interior] + SLOPE[:ndim])) < 1e-12


def test_matrix_gradients_need_the_variational_formulation():
    with pytest.raises(SphInputError, match="variational"):
        Options(ndim=1, formulation="vanilla", gradient="matrix").configure()


def test_pressure_volumes_need_pressure():
    x = (np.arange(32) + 0.5) / 32
    particles = Particles.create(x, np.zeros(32), 1 / 32, 0.0, 1.0)
    options = Options(ndim=1, volume="pressure", boundary=("periodic", "open", "open"))
    with pytest.raises(SphInputError, match="positive pressure"):
        Simulation(particles, options)


def test_reconstructed_viscosity_vanishes_in_linear_flow():
    """Homologous compression v = -0.3 x: with matrix gradients the velocity
    gradient is exact, the limiter is 1, and the midpoint velocities agree,
    so alpha = 1 adds no heating at all (MAGMA2's point); without
    reconstruction it heats."""
    x, volume, interior = _lattice(2, "hexagonal", 40)
    v = -0.3 * (x - 0.5)
    dudt = {}
    for name, changes in {"inviscid": {"alpha": 0.0, "alpha_max": 0.0, "alpha_min": 0.0,
                                       "beta": 0.0},
                          "reconstructed": {"reconstruction": "van-leer"},
                          "plain": {}}.items():
        particles = Particles.create(x, v, volume, 1.0, 1.0, eta=1.6)
        options = Options(ndim=2, kernel="WendlandC6", eta=1.6, gradient="matrix",
                          alpha_u=0.0, **changes)
        Simulation(particles, options)
        dudt[name] = particles.dudt[interior]
        # The matrix velocity gradient is exact: div v = -0.6.
        np.testing.assert_allclose(particles.divv[interior], -0.6, rtol=1e-12)
    scale = np.max(np.abs(dudt["inviscid"]))
    assert np.max(np.abs(dudt["reconstructed"] - dudt["inviscid"])) < 1e-12 * scale
    assert np.min(dudt["plain"] - dudt["inviscid"]) > 1e-3 * scale




def test_reconstruction_never_makes_a_separating_pair_viscous():
    """The 3D wall shock at resolution 120 (the shock scheme: viscosity on
    reconstructed velocities): the gas leaving the mirror wall at x = -0.5
    separates from its images, and after the first drift the slopes there
    made some separating pairs viscous by their reconstructed midpoint
    velocities; q v_ab.e_ab > 0 then cooled the cold edge (u = 1.5e-4) to
    u < 0 within the first step (2026-12-20).  The reconstruction may only
    weaken an approach, so the viscosity only heats and the steps go on."""
    from sphbench.runner import setup_problem

    case = load_case("wall_shock")
    params = case.with_overrides({})
    particles, options, _ = setup_problem(family(case.family), params,
                                          case.options(params, 3), 120)
    simulation = Simulation(particles, options)
    for _ in range(5):
        simulation.step()
    assert np.min(particles.u) > 0.5 * 1.5e-4
