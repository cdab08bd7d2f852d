"""Steady spherical accretion of a polytropic gas onto a Schwarzschild black
hole (Michel 1972, Ap&SS 15, 153; the relativistic Bondi problem), units
G = c = M = 1.  Groundwork for the GR core's Bondi case (issue 18).

With n the rest-frame baryon density, P = K n^Gamma, the specific enthalpy
h = 1 + Gamma/(Gamma - 1) K n^(Gamma - 1) and U = -u^r > 0 the inflow speed
(the radial component of the four-velocity, the same in Schwarzschild and
Kerr-Schild coordinates), the steady flow keeps
    n U r^2 = C1                      (baryon number),
    h^2 (1 - 2/r + U^2) = C2          (relativistic Bernoulli),
and passes smoothly through the sonic point r_c, where (Shapiro & Teukolsky
1983, Appendix G, eqs. G.30-G.31)
    U_c^2 = 1 / (2 r_c),   a_c^2 = U_c^2 / (1 - 3 U_c^2),
a^2 = Gamma P / (n h) the sound speed squared.  For given r_c and n_c the two
constants follow; at any r, F(n) = h^2 (1 - 2/r + (C1 / (n r^2))^2) - C2 has
one minimum in n (the sonic density there) and the transonic solution takes
the root below it inside r_c (supersonic) and above it outside (subsonic).

In Kerr-Schild coordinates (those of fortran/metric.f90) the flow has
U^t = (sqrt(A) - 2U/r) / (1 - 2/r) = (1 + U^2 (1 + 2/r)) / (sqrt(A) + 2U/r),
A = 1 - 2/r + U^2 (t_KS = t_BL + 2 ln|r/2 - 1|), and the
coordinate velocity dr/dt = -U / U^t, both regular across the horizon; the
computing-frame density of GR SPH is N* = sqrt(-g) U^t n = U^t n.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq, minimize_scalar


@dataclass(frozen=True)
class MichelFlow:
    """The transonic solution through the sonic point ``sonic_radius`` with
    rest-frame density ``sonic_density`` there, for adiabatic index ``gamma``."""

    sonic_radius: float
    sonic_density: float
    gamma: float

    def __post_init__(self):
        if not self.sonic_radius > 3.0:
            # U_c^2 = 1/(2 r_c) < 1/3 (a_c^2 > 0) needs r_c > 3 M... and a_c^2 < Gamma - 1.
            raise ValueError("the sonic radius must exceed 3 M")
        if not (1.0 < self.gamma <= 2.0 and self.sonic_density > 0.0):
            raise ValueError("need 1 < gamma <= 2 and a positive sonic density")
        if not self.sonic_sound_speed_squared < self.gamma - 1.0:
            raise ValueError("no polytrope of this gamma has the sonic point's sound speed")

    @property
    def sonic_speed(self) -> float:
        return math.sqrt(0.5 / self.sonic_radius)

    @property
    def sonic_sound_speed_squared(self) -> float:
        u2 = 0.5 / self.sonic_radius
        return u2 / (1.0 - 3.0 * u2)

    @property
    def polytropic_constant(self) -> float:
        """K of P = K n^Gamma, from a_c^2 = y / h, y = Gamma K n^(Gamma-1), h = 1 + y/(Gamma-1)."""
        a2 = self.sonic_sound_speed_squared
        y = a2 / (1.0 - a2 / (self.gamma - 1.0))
        return y / (self.gamma * self.sonic_density ** (self.gamma - 1.0))

    def enthalpy(self, n):
        n = np.asarray(n, dtype=np.float64)
        return 1.0 + self.gamma / (self.gamma - 1.0) * self.polytropic_constant \
            * n ** (self.gamma - 1.0)

    def sound_speed_squared(self, n):
        n = np.asarray(n, dtype=np.float64)
        return self.gamma * self.polytropic_constant * n ** (self.gamma - 1.0) / self.enthalpy(n)

    @property
    def flux_constant(self) -> float:
        """C1 = n U r^2 (the accretion rate is 4 pi C1)."""
        return self.sonic_density * self.sonic_speed * self.sonic_radius**2

    @property
    def bernoulli_constant(self) -> float:
        """C2 = h^2 (1 - 2/r + U^2)."""
        r, u = self.sonic_radius, self.sonic_speed
        return float(self.enthalpy(self.sonic_density)) ** 2 * (1.0 - 2.0 / r + u * u)

    @property
    def accretion_rate(self) -> float:
        """Baryons per unit coordinate time through any sphere, 4 pi r^2 n U."""
        return 4.0 * math.pi * self.flux_constant

    def _residual(self, log_n: float, r: float) -> float:
        # U^2 in logarithms: it overflows for tiny n long before n itself does.
        u2 = math.exp(2.0 * (math.log(self.flux_constant) - log_n - 2.0 * math.log(r)))
        h = float(self.enthalpy(math.exp(log_n)))
        return h * h * (1.0 - 2.0 / r + u2) - self.bernoulli_constant

    def density(self, r) -> np.ndarray:
        """Rest-frame n(r) of the transonic flow (r > 0; inside the horizon too)."""
        radii = np.atleast_1d(np.asarray(r, dtype=np.float64))
        out = np.empty_like(radii)
        centre, span = math.log(self.sonic_density), 40.0
        for k, radius in enumerate(radii):
            if not radius > 0.0:
                raise ValueError("radii must be positive")
            if radius == self.sonic_radius:
                out[k] = self.sonic_density
                continue

            def f(q, radius=radius):
                return self._residual(q, radius)

            if radius > 2.0:
                # Outside the horizon F has one minimum in log n, the sonic density;
                # the supersonic root lies below it, the subsonic one above.
                sonic = minimize_scalar(f, bounds=(centre - span, centre + span),
                                        method="bounded", options={"xatol": 1e-13}).x
                low, high = ((centre - span, sonic) if radius < self.sonic_radius
                             else (sonic, centre + span))
            else:
                # Inside it F falls from +inf (n -> 0) through one root: the inflow.
                grid = np.linspace(centre - span, centre + span, 161)
                values = np.array([f(q) for q in grid])
                first = int(np.argmax(values <= 0.0))
                low, high = grid[first - 1], grid[first]
            out[k] = math.exp(brentq(f, low, high, xtol=1e-15, rtol=1e-15, maxiter=500))
        return out if np.ndim(r) else out[0]

    def inflow_speed(self, r) -> np.ndarray:
        """U = -u^r."""
        r = np.asarray(r, dtype=np.float64)
        return self.flux_constant / (self.density(r) * r * r)

    def kerr_schild(self, r) -> dict[str, np.ndarray]:
        """n, U, U^t, the coordinate velocity dr/dt (< 0) and N* = U^t n in
        Kerr-Schild coordinates."""
        r = np.asarray(r, dtype=np.float64)
        n = self.density(r)
        u = self.flux_constant / (n * r * r)
        # (sqrt(A) - 2U/r) / (1 - 2/r) without the 0/0 at the horizon.
        ut = (1.0 + u * u * (1.0 + 2.0 / r)) / (np.sqrt(1.0 - 2.0 / r + u * u) + 2.0 * u / r)
        return {"n": n, "U": u, "Ut": ut, "v_r": -u / ut, "N": ut * n,
                "pressure": self.polytropic_constant * n**self.gamma,
                "u": self.polytropic_constant * n ** (self.gamma - 1.0) / (self.gamma - 1.0)}


def bondi_eigenvalue(gamma: float) -> float:
    """Bondi's (1952) lambda_s of the Newtonian transonic flow:
    (1/2)^((Gamma+1)/(2(Gamma-1))) ((5 - 3 Gamma)/4)^(-(5-3 Gamma)/(2(Gamma-1)))."""
    if not 1.0 < gamma <= 5.0 / 3.0:
        raise ValueError("Bondi's transonic flow needs 1 < gamma <= 5/3")
    if gamma == 5.0 / 3.0:
        return 0.25
    # In logarithms: both factors overflow or underflow as gamma -> 1.
    exponent = 1.0 / (2.0 * (gamma - 1.0))
    return math.exp(-(gamma + 1.0) * exponent * math.log(2.0)
                    - (5.0 - 3.0 * gamma) * exponent * math.log((5.0 - 3.0 * gamma) / 4.0))
