"""Named SPH schemes: bundles of core options (issue "accuracy developments").

A scheme is selected with the parameter ``scheme`` (in a case file or with
``--set scheme=NAME`` / ``--scheme NAME``); it sets the numerical options
below, and any option given explicitly beside it still wins.

``standard`` is the textbook scheme (cubic spline, kernel gradients with
grad-h terms, m/rho volumes, constant alpha = 1 and beta = 2, no
conductivity); ``best`` follows the seed lecture and Rosswog (2015):
Wendland C6 at a high neighbour number, matrix gradients, pressure-based
volume elements X = P^k with k = 0.05, and dissipation only where necessary:
the Cullen & Dehnen (2010) switch above a floor alpha_min = 0.25, the Price
(2008) conductivity switch, and the viscosity acting on slope-limited
reconstructed velocities (Rosswog 2020, MAGMA2).
``best-stdgrad`` and ``best-stdvol`` each take one ingredient back to
the standard choice; ``best-entropy`` adds the entropy trigger
(``av_switch = "entropy"``) to best's viscosity switch; ``best-lincond``
gives best's conductivity our linear signal speed (``cond_signal =
"linear"``); ``best-rosswog2020`` steers best's viscosity with the published
entropy trigger of Rosswog (2020) alone (``av_switch = "rosswog2020"``).
"""

from __future__ import annotations

STANDARD = {
    "kernel": "M4", "eta": 1.2, "gradient": "kernel", "volume": "mass",
    "av_switch": "none", "alpha": 1.0, "alpha_max": 1.0, "beta": 2.0,
    "cond_switch": "none", "alpha_u": 0.0, "cond_signal": "price2008", "reconstruction": "none",
}

BEST = {
    # eta = 2.2: about 61 neighbours in 2D and 357 in 3D inside the 2h support.
    "kernel": "WendlandC6", "eta": 2.2, "gradient": "matrix", "volume": "pressure",
    "volume_exponent": 0.05,
    # alpha decays to a floor alpha_min = 0.25 away from shocks, the shape of
    # time-dependent dissipation (Morris & Monaghan 1997; Rosswog 2020); the
    # value is ours, from a measured scan on Gresho-Chan (32-128, per-particle
    # L1 of v_phi at 128 and order: alpha_min 0: 2.54e-2, 0.48; 0.1: 1.41e-2,
    # 0.86; 0.25: 8.52e-3, 1.08; 0.5: 8.48e-3, 0.99; 0.75: 9.04e-3, 0.96).
    # With the reconstruction the floor damps particle noise, not smooth flow.
    "av_switch": "cullen-dehnen", "alpha": 1.0, "alpha_min": 0.25, "alpha_max": 1.0,
    "beta": 2.0, "cond_switch": "price2008", "alpha_u": 1.0, "cond_signal": "price2008",
    "reconstruction": "van-leer",
}

SCHEMES: dict[str, dict] = {
    "standard": STANDARD,
    "best": BEST,
    "best-stdgrad": {**BEST, "gradient": "kernel"},
    "best-stdvol": {**BEST, "volume": "mass"},
    # best with the entropy trigger beside the Cullen & Dehnen indicator
    # (after the idea of Rosswog 2020, MAGMA2; coefficients ours, see
    # fortran/step.f90, trigger_alpha).
    "best-entropy": {**BEST, "av_switch": "entropy"},
    # best with our linear signal speed of the conductivity (cond_signal =
    # "linear", see fortran/config.f90), which leaves a contact in pressure
    # equilibrium alone where Price's sqrt form grows a blip from round-off.
    "best-lincond": {**BEST, "cond_signal": "linear"},
    # best with the published entropy trigger of Rosswog (2020, ApJ 898, 60)
    # in place of the Cullen & Dehnen switch (av_switch = "rosswog2020").
    "best-rosswog2020": {**BEST, "av_switch": "rosswog2020"},
    # The shock tubes' kernel and neighbour number: at equal spacing a wider
    # kernel (best's C6 at eta 2.2 reaches 4.4 spacings) smears every jump;
    # in 1D the cubic spline at eta = 1.0 (DIMENSION_OPTIONS).
    "shock": {**STANDARD, "kernel": "M6", "eta": 1.0, "alpha_u": 0.5,
              "cond_signal": "approach-linear", "reconstruction": "van-leer"},
}


#: Per dimension, the options where a scheme's choice depends on the dimension
#: (over its entry in SCHEMES).  The shock scheme's kernel in 1D: the cubic
#: spline M4 at eta = 1.0, whose support reaches 2 spacings (M6's 3).  At h
#: equal to the spacing a B-spline's lattice sum is a partition of unity, so a
#: uniform 1D state's summed density is exact; M6 at eta = 0.85, the other way
#: to narrow the kernel, loses that (the lattice's density error 8.07e-5:
#: `sphbench run lattice_density --dim 1 --set kernel=M6 --set eta=0.85`),
#: which is the 1D sine advection's error floor (L1 8.1e-5 at 256 and at 512;
#: M4 at 1.0: 1.7e-5 and 4.2e-6).  M4 at 1.0 lowers the L1 errors of every 1D
#: shock tube of the catalogue (Sod at 1280: 1.65e-3 against M6's 2.00e-3;
#: `sphbench converge CASE --dim 1`).  In 2D and 3D a narrower kernel loses:
#: M6 at eta = 0.9 makes the 2D Sod tube's L1(v) 1.93e-2 (against 1.29e-2) and
#: the 3D tube's L1(rho) 9.1e-3 (8.8e-3).
DIMENSION_OPTIONS: dict[str, dict[int, dict]] = {
    "shock": {1: {"kernel": "M4"}},
}


def scheme_options(name: str, dim: int | None = None) -> dict:
    """The option values of scheme ``name`` (in ``dim`` dimensions, where they
    depend on it); an unknown name is a ValueError."""
    try:
        options = dict(SCHEMES[name])
    except (KeyError, TypeError):
        raise ValueError(f"unknown scheme {name!r}; known: {', '.join(SCHEMES)}") from None
    if dim is not None:
        options.update(DIMENSION_OPTIONS.get(name, {}).get(dim, {}))
    return options
