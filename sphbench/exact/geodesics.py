"""Timelike geodesics of the Schwarzschild and Kerr metrics (G = c = 1), for
the test particles of general-relativistic SPH.  Frequencies are in the
coordinate time t, which is the same for Boyer-Lindquist and Kerr-Schild
coordinates on these orbits (t_KS - t_BL is a function of r alone).

* Circular equatorial orbits (Bardeen, Press & Teukolsky 1972, ApJ 178, 347,
  eq. 2.16): Omega = +-M^(1/2) / (r^(3/2) +- a M^(1/2)), upper sign prograde.
* Epicyclic frequencies of slightly perturbed circular orbits (Okazaki, Kato
  & Fukue 1987, PASJ 39, 457; Kato 1990; e.g. Liptai & Price 2019, eqs. 63-64):
  kappa_r^2 = Omega^2 (1 - 6M/r + 8 a M^(1/2)/r^(3/2) - 3 a^2/r^2),
  Omega_z^2 = Omega^2 (1 - 4 a M^(1/2)/r^(3/2) + 3 a^2/r^2).
* The innermost stable circular orbit (Bardeen et al. 1972, eq. 2.21).
* Eccentric Schwarzschild orbits between turning points r_p and r_a: the
  radial period in t and the periapsis advance by quadrature of the
  geodesic equations (written so that the integrands stay finite at the
  turning points), checked in the tests against the closed form with a
  complete elliptic integral (Cutler, Kennefick & Poisson 1994, PRD 50,
  3816, eq. 2.12):  Delta phi = 4 (p/(p - 6 + 2e))^(1/2) K(4e/(p - 6 + 2e)) - 2 pi.
* Radial infall from rest at r_0 in Schwarzschild: the Kerr-Schild time at
  which radius r is reached, across the horizon.
"""

from __future__ import annotations

import math

from scipy.integrate import quad

QUAD = dict(epsabs=1e-14, epsrel=1e-13, limit=500)


def circular_frequency(r: float, mass: float = 1.0, spin: float = 0.0,
                       prograde: bool = True) -> float:
    """Omega = dphi/dt of the circular equatorial orbit at Boyer-Lindquist r
    (spin = a / M; negative for a retrograde orbit)."""
    a = spin * mass
    sign = 1.0 if prograde else -1.0
    return sign * math.sqrt(mass) / (r**1.5 + sign * a * math.sqrt(mass))


def radial_epicyclic_frequency(r: float, mass: float = 1.0, spin: float = 0.0) -> float:
    """kappa_r of a prograde circular orbit (0 at the innermost stable one; an
    error inside it, where the orbit is unstable)."""
    a = spin * mass
    omega = circular_frequency(r, mass, spin)
    factor = 1.0 - 6.0 * mass / r + 8.0 * a * math.sqrt(mass) / r**1.5 - 3.0 * a * a / r**2
    if factor < -1e-12:
        raise ValueError(f"r = {r} is inside the innermost stable circular orbit "
                         f"(kappa_r^2 < 0: the orbit is unstable)")
    return abs(omega) * math.sqrt(max(factor, 0.0))


def vertical_epicyclic_frequency(r: float, mass: float = 1.0, spin: float = 0.0) -> float:
    """Omega_z of a prograde circular orbit (Omega itself for Schwarzschild)."""
    a = spin * mass
    omega = circular_frequency(r, mass, spin)
    factor = 1.0 - 4.0 * a * math.sqrt(mass) / r**1.5 + 3.0 * a * a / r**2
    return abs(omega) * math.sqrt(factor)


def isco_radius(mass: float = 1.0, spin: float = 0.0, prograde: bool = True) -> float:
    """r_ms = M (3 + Z2 -+ sqrt((3 - Z1)(3 + Z1 + 2 Z2))), Bardeen et al. (1972)."""
    chi = spin
    z1 = 1.0 + (1.0 - chi * chi) ** (1.0 / 3.0) * ((1.0 + chi) ** (1.0 / 3.0)
                                                  + (1.0 - chi) ** (1.0 / 3.0))
    z2 = math.sqrt(3.0 * chi * chi + z1 * z1)
    root = math.sqrt((3.0 - z1) * (3.0 + z1 + 2.0 * z2))
    return mass * (3.0 + z2 - root if prograde else 3.0 + z2 + root)


def schwarzschild_orbit(periapsis: float, apoapsis: float, mass: float = 1.0) -> dict[str, float]:
    """Energy E = -U_t and angular momentum L = U_phi per unit mass of the bound
    orbit with these turning points, its radial period in t and the periapsis
    advance per radial period.

    With V(r) = (1 - 2M/r)(1 + L^2/r^2), (dr/dtau)^2 = E^2 - V(r), which is
    (1 - E^2)(r_a - r)(r - r_p)(r - r_3) / r^3 with r_3 = 2M/(1 - E^2) - r_a - r_p;
    r = (r_a + r_p)/2 - (r_a - r_p)/2 cos psi takes out the turning points:
    dtau = r^(3/2) dpsi / sqrt((1 - E^2)(r - r_3)), dt = E/(1 - 2M/r) dtau,
    dphi = L/r^2 dtau."""
    rp, ra = float(periapsis) / mass, float(apoapsis) / mass
    if not 0.0 < rp < ra:
        raise ValueError("need 0 < periapsis < apoapsis")

    def potential(r, l2):
        return (1.0 - 2.0 / r) * (1.0 + l2 / r**2)

    l2 = (2.0 / rp - 2.0 / ra) / ((1.0 - 2.0 / rp) / rp**2 - (1.0 - 2.0 / ra) / ra**2)
    if not l2 > 0.0:
        raise ValueError("no bound orbit with these turning points")
    e2 = potential(rp, l2)
    r3 = 2.0 / (1.0 - e2) - ra - rp
    if not r3 < rp:
        raise ValueError("these turning points are not those of a stable bound orbit")
    energy, l = math.sqrt(e2), math.sqrt(l2)
    middle, half = 0.5 * (ra + rp), 0.5 * (ra - rp)

    def dtau(psi):
        r = middle - half * math.cos(psi)
        return r**1.5 / math.sqrt((1.0 - e2) * (r - r3))

    def dt(psi):
        r = middle - half * math.cos(psi)
        return energy / (1.0 - 2.0 / r) * dtau(psi)

    def dphi(psi):
        r = middle - half * math.cos(psi)
        return l / r**2 * dtau(psi)

    period = 2.0 * quad(dt, 0.0, math.pi, **QUAD)[0]
    sweep = 2.0 * quad(dphi, 0.0, math.pi, **QUAD)[0]
    return {"energy": energy, "angular_momentum": l * mass, "radial_period": period * mass,
            "precession": sweep - 2.0 * math.pi}


def infall_time(start: float, radius: float, mass: float = 1.0) -> float:
    """Kerr-Schild time for a particle released from rest at r_0 = start to fall
    to r = radius (which may lie inside the horizon).  With E = sqrt(1 - 2M/r_0),
    dt_BL/dr = -E / ((1 - 2M/r) s), s = sqrt(2M/r - 2M/r_0), and
    t_KS = t_BL + 2M ln|r/2M - 1|, the Kerr-Schild rate is
        -dt_KS/dr = (E/s - 2M/r) / (1 - 2M/r) = 1 + 1/(s (E + s))
    (1 - 2M/r = E^2 - s^2 and E - 2Ms/r = (E - s)(1 + s (E + s)): the horizon's pole
    cancels).  r = r_0 (1 + cos eta)/2 takes out the turning point at r_0:
    dr = -r_0 sin(eta)/2 deta and s = (2M/r_0)^(1/2) tan(eta/2)."""
    r0, r1 = float(start) / mass, float(radius) / mass
    if not 0.0 < r1 < r0:
        raise ValueError("need 0 < radius < start")
    energy = math.sqrt(1.0 - 2.0 / r0) if r0 > 2.0 else math.nan
    if not energy > 0.0:
        raise ValueError("a particle at rest needs start > 2 M (outside the horizon)")

    def integrand(eta):
        s = math.sqrt(2.0 / r0) * math.tan(0.5 * eta)
        # (r_0 sin(eta)/2) / s without the 0/0 at eta = 0.
        drop_over_s = r0 * math.cos(0.5 * eta) ** 2 * math.sqrt(0.5 * r0)
        return 0.5 * r0 * math.sin(eta) + drop_over_s / (energy + s)

    eta_end = math.acos(2.0 * r1 / r0 - 1.0)
    return quad(integrand, 0.0, eta_end, **QUAD)[0] * mass
