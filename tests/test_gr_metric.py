"""The background metrics of general-relativistic SPH (``fortran/metric.f90``)
against independent computations: central finite differences of the core's own
g for its derivatives, numpy's inverse and determinant, and the coordinate
invariants of the Kerr metric in Boyer-Lindquist form (the Killing vectors
d/dt, d/dphi and the gradient of r are the same in Kerr-Schild coordinates)."""

import numpy as np
import pytest

from sphbench.core import SphInputError, metric_values

#: Points off the axis, inside and outside the horizon, above and below the plane.
POINTS = np.array([
    [10.0, 0.0, 0.0], [3.0, 1.0, 0.5], [-2.0, 4.0, -3.0], [0.7, -0.9, 1.1],
    [1.5, 0.2, 0.0], [6.0, -6.0, 2.0], [0.3, 0.4, -1.6],
])
METRICS = [("schwarzschild", 1.0, 0.0), ("kerr", 1.0, 0.9), ("kerr", 2.0, -0.5),
           ("kerr", 1.0, 1.0)]


def _boyer_lindquist(x, mass, spin):
    """r, cos(theta), Sigma and Delta of the points (Kerr-Schild r is the BL r)."""
    a = spin * mass
    b = np.sum(x**2, axis=1) - a * a
    r = np.sqrt(0.5 * (b + np.sqrt(b * b + 4.0 * a * a * x[:, 2] ** 2)))
    cos_theta = x[:, 2] / r
    sigma = r**2 + a * a * cos_theta**2
    delta = r**2 - 2.0 * mass * r + a * a
    return r, cos_theta, sigma, delta


def test_minkowski_is_flat():
    values = metric_values(POINTS, "minkowski")
    assert np.array_equal(values["g"], np.broadcast_to(np.diag([-1.0, 1, 1, 1]), (len(POINTS), 4, 4)))
    assert not values["dg"].any()


@pytest.mark.parametrize("metric,mass,spin", METRICS)
def test_inverse_and_determinant(metric, mass, spin):
    values = metric_values(POINTS, metric, mass, spin)
    for g, g_inverse in zip(values["g"], values["g_inverse"]):
        assert np.allclose(g @ g_inverse, np.eye(4), rtol=0, atol=1e-13)
        assert np.linalg.det(g) == pytest.approx(-1.0, abs=1e-12)   # Kerr-Schild: det g = -1
        assert np.array_equal(g, g.T)
    assert np.all(values["sqrt_minus_g"] == 1.0)


@pytest.mark.parametrize("metric,mass,spin", METRICS)
def test_derivatives_match_finite_differences(metric, mass, spin):
    """d g_mu_nu / dx^i against 4th-order central differences of g itself."""
    values = metric_values(POINTS, metric, mass, spin)
    step = 1e-4
    for axis in range(3):
        shift = np.zeros(3)
        shift[axis] = step
        g = {k: metric_values(POINTS + k * shift, metric, mass, spin)["g"] for k in (-2, -1, 1, 2)}
        difference = (8.0 * (g[1] - g[-1]) - (g[2] - g[-2])) / (12.0 * step)
        scale = np.abs(values["dg"][:, axis]).max()
        assert np.abs(values["dg"][:, axis] - difference).max() < 1e-8 * max(scale, 1.0)


@pytest.mark.parametrize("metric,mass,spin", METRICS)
def test_boyer_lindquist_invariants(metric, mass, spin):
    """g(d_t, d_t) = -(1 - 2 M r / Sigma), g(d_t, d_phi) = -2 M a r sin^2 / Sigma,
    g(d_phi, d_phi) = (r^2 + a^2 + 2 M a^2 r sin^2 / Sigma) sin^2 and
    g^ij d_i r d_j r = Delta / Sigma (zero on the horizons), with
    d_phi = -y d_x + x d_y; e.g. Visser (2007, arXiv:0706.0622), eq. 17."""
    x = POINTS
    a = spin * mass
    values = metric_values(x, metric, mass, spin)
    r, cos_theta, sigma, delta = _boyer_lindquist(x, mass, spin)
    assert np.allclose(values["radius"], r, rtol=1e-14)
    sin2 = 1.0 - cos_theta**2
    phi = np.stack([np.zeros(len(x)), -x[:, 1], x[:, 0], np.zeros(len(x))], axis=1)
    t = np.tile([1.0, 0, 0, 0], (len(x), 1))
    g = values["g"]
    tt = np.einsum("ni,nij,nj->n", t, g, t)
    tphi = np.einsum("ni,nij,nj->n", t, g, phi)
    phiphi = np.einsum("ni,nij,nj->n", phi, g, phi)
    assert np.allclose(tt, -(1.0 - 2.0 * mass * r / sigma), rtol=1e-13, atol=1e-13)
    assert np.allclose(tphi, -2.0 * mass * a * r * sin2 / sigma, rtol=1e-12, atol=1e-13)
    assert np.allclose(phiphi, (r**2 + a * a + 2.0 * mass * a * a * r * sin2 / sigma) * sin2,
                       rtol=1e-12)
    # Gradient of r by differences of the core's radius (r is a scalar).
    step = 1e-5
    grad_r = np.zeros((len(x), 4))
    for axis in range(3):
        shift = np.zeros(3)
        shift[axis] = step
        grad_r[:, axis + 1] = (metric_values(x + shift, metric, mass, spin)["radius"]
                               - metric_values(x - shift, metric, mass, spin)["radius"]) / (2 * step)
    norm = np.einsum("ni,nij,nj->n", grad_r, values["g_inverse"], grad_r)
    assert np.allclose(norm, delta / sigma, rtol=1e-8, atol=1e-9)


def test_horizon_is_where_r_is_null():
    """On r = r_+ = M + sqrt(M^2 - a^2) the surfaces r = const are null."""
    mass, spin = 1.0, 0.6
    r_plus = mass + np.sqrt(mass**2 - (spin * mass) ** 2)
    theta = np.linspace(0.2, 2.9, 5)
    a = spin * mass
    x = np.stack([np.sqrt(r_plus**2 + a * a) * np.sin(theta), np.zeros(5),
                  r_plus * np.cos(theta)], axis=1)
    assert np.allclose(metric_values(x, "kerr", mass, spin)["radius"], r_plus, rtol=1e-14)
    _, _, sigma, delta = _boyer_lindquist(x, mass, spin)
    assert np.abs(delta / sigma).max() < 1e-14


@pytest.mark.parametrize("metric,mass,spin,text", [
    ("kerr", 1.0, 1.5, "black_hole_spin"), ("kerr", -1.0, 0.5, "black_hole_mass"),
    ("wormhole", 1.0, 0.0, "unknown metric"),
])
def test_bad_metric_is_an_error(metric, mass, spin, text):
    with pytest.raises(SphInputError, match=text):
        metric_values(POINTS, metric, mass, spin)


def test_moving_frame_is_flat_space_in_moving_coordinates():
    """x' = x - V t: g = Lambda^T eta Lambda with dx = dx' + V dt, its inverse,
    det g = -1 and no derivatives; a particle at rest in the lab, dx'/dt = -V,
    has the Lorentz factor 1."""
    velocity = np.array([0.5, -0.2, 0.1])
    values = metric_values(POINTS, "moving-frame", frame_velocity=velocity)
    jacobian = np.eye(4)
    jacobian[1:, 0] = velocity          # d(t, x)/d(t', x')
    expected = jacobian.T @ np.diag([-1.0, 1, 1, 1]) @ jacobian
    for g, g_inverse in zip(values["g"], values["g_inverse"]):
        assert np.allclose(g, expected, rtol=0, atol=1e-15)
        assert np.allclose(g @ g_inverse, np.eye(4), rtol=0, atol=1e-15)
        assert np.linalg.det(g) == pytest.approx(-1.0, abs=1e-14)
        v = np.concatenate([[1.0], -velocity])
        assert v @ g @ v == pytest.approx(-1.0, abs=1e-15)
    assert not values["dg"].any()
    with pytest.raises(SphInputError, match="frame_velocity"):
        metric_values(POINTS, "moving-frame", frame_velocity=[1.0, 0.0, 0.0])
