"""The Michel (relativistic Bondi) solution of sphbench/exact/michel.py: its
invariants, its sonic point, its Kerr-Schild form and its Newtonian limit,
Bondi's (1952) accretion rate."""

import math

import numpy as np
import pytest

from sphbench.exact.michel import MichelFlow, bondi_eigenvalue

FLOW = MichelFlow(sonic_radius=8.0, sonic_density=1.0, gamma=4.0 / 3.0)
RADII = np.array([1.2, 2.0, 3.0, 5.0, 7.9, 8.1, 12.0, 50.0, 400.0])


def test_both_constants_hold_along_the_flow():
    n = FLOW.density(RADII)
    u = FLOW.inflow_speed(RADII)
    np.testing.assert_allclose(n * u * RADII**2, FLOW.flux_constant, rtol=1e-13)
    bernoulli = FLOW.enthalpy(n) ** 2 * (1.0 - 2.0 / RADII + u**2)
    np.testing.assert_allclose(bernoulli, FLOW.bernoulli_constant, rtol=1e-12)


def test_flow_is_supersonic_inside_the_sonic_point_and_subsonic_outside():
    """The radial speed measured by static observers, V^2 = U^2 / (1 - 2/r + U^2),
    against the sound speed a (outside the horizon)."""
    r = RADII[RADII > 2.0]
    u = FLOW.inflow_speed(r)
    speed2 = u**2 / (1.0 - 2.0 / r + u**2)
    sound2 = FLOW.sound_speed_squared(FLOW.density(r))
    assert np.all((speed2 > sound2) == (r < FLOW.sonic_radius))
    # At the sonic point: U_c^2 = 1 / (2 r_c), a_c^2 = U_c^2 / (1 - 3 U_c^2), V = a.
    assert FLOW.inflow_speed(8.0) ** 2 == pytest.approx(1.0 / 16.0, rel=1e-14)
    assert float(FLOW.sound_speed_squared(1.0)) == pytest.approx((1 / 16) / (1 - 3 / 16), rel=1e-13)


def test_profile_is_smooth_through_the_sonic_point():
    r = np.linspace(7.9, 8.1, 21)
    n = FLOW.density(r)
    second = np.diff(np.log(n), 2)
    assert np.abs(second).max() < 10.0 * np.abs(np.median(second)) + 1e-9


def test_kerr_schild_velocity_is_regular_and_timelike_across_the_horizon():
    from sphbench.core import metric_values
    r = np.array([1.5, 1.99, 2.0, 2.01, 3.0, 10.0])
    flow = FLOW.kerr_schild(r)
    assert np.all(np.isfinite(flow["v_r"])) and np.all(flow["v_r"] < 0.0)
    x = np.stack([r, np.zeros_like(r), np.zeros_like(r)], axis=1)
    g = metric_values(x, "schwarzschild")["g"]
    four = np.stack([flow["Ut"], flow["Ut"] * flow["v_r"], 0 * r, 0 * r], axis=1)
    np.testing.assert_allclose(np.einsum("ni,nij,nj->n", four, g, four), -1.0, rtol=1e-12)
    # U^r = -U in both coordinate systems.
    np.testing.assert_allclose(flow["Ut"] * flow["v_r"], -flow["U"], rtol=1e-13)


@pytest.mark.parametrize("gamma,expected", [(4.0 / 3.0, 0.70711), (1.4, 0.625),
                                            (5.0 / 3.0, 0.25), (1.0 + 1e-9, math.exp(1.5) / 4)])
def test_bondi_eigenvalue(gamma, expected):
    """Bondi (1952): lambda = 0.707 for Gamma = 4/3, 0.625 for 7/5, 1/4 for 5/3,
    and e^(3/2) / 4 in the isothermal limit."""
    assert bondi_eigenvalue(gamma) == pytest.approx(expected, rel=1e-4)


def test_newtonian_limit_is_bondis_accretion_rate():
    """Far from the hole (r_c = 2e4 M) Mdot = 4 pi lambda M^2 n_inf / a_inf^3
    (Bondi 1952) with n_inf and a_inf taken far outside r_c; relativistic
    corrections are O(M / r_c)."""
    flow = MichelFlow(sonic_radius=2.0e4, sonic_density=1.0, gamma=4.0 / 3.0)
    far = 2.0e4 * 2.0e4
    n_inf = flow.density(far)
    a_inf = math.sqrt(float(flow.sound_speed_squared(n_inf)))
    bondi = 4.0 * math.pi * bondi_eigenvalue(4.0 / 3.0) * n_inf / a_inf**3
    assert flow.accretion_rate == pytest.approx(bondi, rel=2e-3)


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="sonic radius"):
        MichelFlow(2.5, 1.0, 4.0 / 3.0)
    with pytest.raises(ValueError, match="gamma"):
        MichelFlow(8.0, 1.0, 2.5)
