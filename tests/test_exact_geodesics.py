"""The geodesic references (sphbench/exact/geodesics.py) against published
values and independent closed forms."""

import math

import pytest
from scipy.special import ellipk

from sphbench.exact.geodesics import (circular_frequency, infall_time, isco_radius,
                                      radial_epicyclic_frequency, schwarzschild_orbit,
                                      vertical_epicyclic_frequency)


@pytest.mark.parametrize("spin,prograde,expected", [
    # Bardeen, Press & Teukolsky (1972): 6 M, M and 9 M; 2.32088 M for a = 0.9 M
    # (e.g. the tables of Shapiro & Teukolsky 1983, sec. 12.7).
    (0.0, True, 6.0), (1.0, True, 1.0), (1.0, False, 9.0), (0.9, True, 2.320883),
])
def test_isco_radius(spin, prograde, expected):
    assert isco_radius(1.0, spin, prograde) == pytest.approx(expected, abs=1e-6)


@pytest.mark.parametrize("spin", [0.0, 0.5, 0.9, 0.998])
def test_radial_epicyclic_frequency_vanishes_at_the_isco(spin):
    """Two independent formulas: kappa_r (Okazaki et al. 1987) is zero at the
    r_ms of Bardeen et al. (1972) and positive just outside it."""
    r = isco_radius(1.0, spin)
    assert radial_epicyclic_frequency(r, 1.0, spin) < 1e-6 * circular_frequency(r, 1.0, spin)
    assert radial_epicyclic_frequency(1.01 * r, 1.0, spin) > 0.0


def test_schwarzschild_limits():
    """Omega^2 = M / r^3 exactly and Omega_z = Omega (spherical symmetry);
    kappa_r^2 = Omega^2 (1 - 6M/r); the mass scales r and t alike."""
    for r in (7.0, 10.0, 100.0):
        assert circular_frequency(r) == pytest.approx(r**-1.5, rel=1e-15)
        assert vertical_epicyclic_frequency(r) == pytest.approx(r**-1.5, rel=1e-15)
        assert radial_epicyclic_frequency(r) == pytest.approx(r**-1.5 * math.sqrt(1 - 6 / r),
                                                              rel=1e-14)
    with pytest.raises(ValueError, match="inside the innermost stable"):
        radial_epicyclic_frequency(5.0)
    assert circular_frequency(20.0, 2.0) == pytest.approx(circular_frequency(10.0) / 2.0)
    # Retrograde orbits turn the other way, more slowly at the same r.
    assert circular_frequency(10.0, 1.0, 0.5, prograde=False) < 0.0
    assert abs(circular_frequency(10.0, 1.0, 0.5, False)) > circular_frequency(10.0, 1.0, 0.5)


@pytest.mark.parametrize("periapsis,apoapsis", [(8.0, 12.0), (6.5, 20.0), (10.0, 50.0),
                                                 (12.0, 13.0)])
def test_precession_matches_the_elliptic_integral(periapsis, apoapsis):
    """Cutler, Kennefick & Poisson (1994), eq. 2.12: with p = 2 r_p r_a / (r_p + r_a)
    and e = (r_a - r_p) / (r_a + r_p),
    Delta phi = 4 (p / (p - 6 + 2e))^(1/2) K(k^2 = 4e / (p - 6 + 2e)) - 2 pi."""
    p = 2.0 * periapsis * apoapsis / (periapsis + apoapsis)
    e = (apoapsis - periapsis) / (apoapsis + periapsis)
    closed = 4.0 * math.sqrt(p / (p - 6.0 + 2.0 * e)) * ellipk(4.0 * e / (p - 6.0 + 2.0 * e))
    assert schwarzschild_orbit(periapsis, apoapsis)["precession"] == pytest.approx(
        closed - 2.0 * math.pi, rel=1e-12)


def test_weak_field_limits_of_eccentric_orbits():
    """Far out: Delta phi -> 6 pi M / p (Einstein 1915) and the radial period ->
    Kepler's 2 pi a^(3/2), both to O(M / p)."""
    orbit = schwarzschild_orbit(2000.0, 6000.0)
    p, a = 2 * 2000.0 * 6000.0 / 8000.0, 4000.0
    assert orbit["precession"] == pytest.approx(6.0 * math.pi / p, rel=5e-3)
    assert orbit["radial_period"] == pytest.approx(2.0 * math.pi * a**1.5, rel=5e-3)
    assert orbit["energy"] < 1.0


def test_near_circular_orbit_has_the_epicyclic_period():
    r, width = 10.0, 1e-4
    orbit = schwarzschild_orbit(r - width, r + width)
    assert orbit["radial_period"] == pytest.approx(2 * math.pi / radial_epicyclic_frequency(r),
                                                   rel=1e-6)


def test_infall_time_outside_the_horizon_is_the_textbook_one():
    """Misner, Thorne & Wheeler (1973), eq. 31.10b, the Schwarzschild time of
    radial infall from rest at r_0 (M = 1), with r = r_0 (1 + cos eta)/2:
    t/2 = ln|(c + tan(eta/2)) / (c - tan(eta/2))| + c (eta + r_0/4 (eta + sin eta)),
    c = (r_0/2 - 1)^(1/2); Kerr-Schild time adds 2 ln|r/2 - 1| (minus its start)."""
    r0 = 10.0
    c = math.sqrt(r0 / 2.0 - 1.0)
    for r in (9.0, 6.0, 3.0, 2.2):
        eta = math.acos(2.0 * r / r0 - 1.0)
        tan = math.tan(0.5 * eta)
        schwarzschild = 2.0 * (math.log(abs((c + tan) / (c - tan)))
                               + c * (eta + r0 / 4.0 * (eta + math.sin(eta))))
        kerr_schild = schwarzschild + 2.0 * math.log(r / 2.0 - 1.0) - 2.0 * math.log(r0 / 2 - 1)
        assert infall_time(r0, r) == pytest.approx(kerr_schild, rel=1e-10)


def test_infall_continues_through_the_horizon():
    """Kerr-Schild time is finite at and inside r = 2M (the MTW form diverges there)."""
    at_horizon = infall_time(10.0, 2.0)
    inside = infall_time(10.0, 1.0)
    assert math.isfinite(at_horizon) and at_horizon < inside < at_horizon + 2.0
    with pytest.raises(ValueError):
        infall_time(1.5, 1.0)
