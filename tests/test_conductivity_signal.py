"""The artificial conductivity's signal speeds against a brute-force sum.

The conduction term of the core (Price 2008, eq. 28 with the grad-h factors
of the variational equations) is

    du_a/dt = sum_b m_b alpha_u v_sig,u (u_a - u_b) (F_a / Omega_a + F_b / Omega_b) / 2
              / rho_ab,    rho_ab = (rho_a + rho_b) / 2,

with F = dW/dr at h_a and h_b.  Here it is summed over all pairs in numpy from
the densities, pressures and sound speeds the core left on the particles, for
each signal speed, and compared with the core's du/dt with the conductivity
minus its du/dt without it (no viscosity, so nothing else differs)."""

import numpy as np
import pytest

from sphbench import Options, Particles, Simulation
from sphbench.core import CONDUCTIVITY_SIGNALS, kernel_values

N = 300
KERNEL = "M6"


def _cloud():
    rng = np.random.default_rng(17)
    x = rng.normal(size=(N, 3)) * 0.3
    v = rng.normal(size=(N, 3)) * 0.5
    u = 1.0 + 0.5 * rng.random(N)
    return x, v, u


def _rates(signal: str, alpha_u: float):
    x, v, u = _cloud()
    particles = Particles.create(x, v, mass=1.0 / N, u=u, rho=1.0, eta=1.0)
    options = Options(ndim=3, kernel=KERNEL, eta=1.0, alpha=0.0, beta=0.0, alpha_u=alpha_u,
                      cond_signal=signal)
    Simulation(particles, options, threads=1)
    return particles


def _signal(signal, delta_p, rho_ab, sound_ab, approach):
    if signal == "price2008":
        return np.sqrt(delta_p / rho_ab)
    if signal == "linear":
        return delta_p / (rho_ab * sound_ab)
    if signal == "velocity":
        return np.abs(approach)
    assert signal == "approach-linear"
    return np.maximum(-approach, 0.0) + delta_p / (rho_ab * sound_ab)


def _brute_force_conduction(p, signal, alpha_u):
    dx = p.x[:, None, :] - p.x[None, :, :]
    r = np.linalg.norm(dx, axis=2)
    pair = r > 0
    e = np.where(pair[..., None], dx / np.where(pair, r, 1.0)[..., None], 0.0)
    approach = np.einsum("abk,abk->ab", p.v[:, None, :] - p.v[None, :, :], e)
    grad_a = np.array([kernel_values(KERNEL, 3, r[a], p.h[a])[1] for a in range(N)])
    grad_b = np.array([kernel_values(KERNEL, 3, r[:, b], p.h[b])[1] for b in range(N)]).T
    grad_mean = 0.5 * (grad_a / p.omega[:, None] + grad_b / p.omega[None, :])
    rho_ab = 0.5 * (p.rho[:, None] + p.rho[None, :])
    sound_ab = 0.5 * (p.sound_speed[:, None] + p.sound_speed[None, :])
    delta_p = np.abs(p.pressure[:, None] - p.pressure[None, :])
    speed = _signal(signal, delta_p, rho_ab, sound_ab, approach)
    terms = p.mass[None, :] * alpha_u * speed * (p.u[:, None] - p.u[None, :]) * grad_mean / rho_ab
    return np.sum(np.where(pair, terms, 0.0), axis=1)


@pytest.mark.parametrize("signal", list(CONDUCTIVITY_SIGNALS))
def test_conduction_matches_the_brute_force_sum(signal):
    """Agreement to 1e-11 of the largest term (the core sums pair by pair in
    its neighbour order, numpy in index order)."""
    with_conduction = _rates(signal, alpha_u=0.7)
    without = _rates(signal, alpha_u=0.0)
    conduction = with_conduction.dudt - without.dudt
    expected = _brute_force_conduction(with_conduction, signal, 0.7)
    scale = np.max(np.abs(expected))
    assert scale > 1e-3
    np.testing.assert_allclose(conduction, expected, rtol=0, atol=1e-11 * scale)

