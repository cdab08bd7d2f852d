"""Special-relativistic advection of a dense square in 2D (Rosswog 2010; the
seed lecture's "perfect advection"), with the special-relativistic core;
units c = 1.

Setup: periodic unit box; computing-frame density N = 2 inside
[0.25, 0.75]^2 and 1 outside, uniform P, the whole pattern moving with
v_x = ``velocity`` (0.9999: Lorentz factor 70.7).  Equal baryon numbers on
close-packed lattices with exactly twice the number density inside
(:func:`layout`): outside, a hexagonal lattice of ``resolution`` points
per row along x and ny rows filling the periodic box (ny a multiple of 4,
so that the square's edges fall half way between rows and the lattice
wraps without gap or overlap), with the square cut out; inside, a
hexagonal lattice of m points per row and k rows filling the square with
m k = 2 (resolution ny / 4) points, twice those cut out.  Equilateral
lattices of density ratio 2 cannot both fit the box exactly (their
spacings differ by sqrt(2)), so each is stretched along y, by the
smallest largest stretch the integer counts allow (at most
``MAX_STRETCH``; outside and inside 3.9 % and 8.3 % at resolution 40, 5.0 %
and 0.8 % at 80, 1.9 % and 2.2 % at 120).  The
contact is set up carefully: u = P / ((Gamma - 1) n) with n = N / gamma
from the SPH density of these particles, so that the initial pressure is
uniform.

``shape = "triangle"``: the seed lecture's own pattern (its "advection through
periodic box"), a triangle of base [0.25, 0.75] at y = 0.25 and apex (0.5, 0.75),
whose corners and slanted edges are the harder test.  The box lattice is
the equilateral one of ``resolution`` points per row with the triangle cut out;
inside, the equilateral lattice of spacing 1/sqrt(2) of it (twice the number
density exactly in the bulk), cut to the triangle; each stops a quarter of the
inner spacing short of the edges, so that no two points nearly coincide where
the slanted edges cut both.  The contact is still less regular than the
square's.

Analysis: the exact solution is the pattern translated by v t.  L1 error of
N (relative to the outside density), the pressure noise std(P)/<P>, and the
fraction of the dense phase (N > 1.5, by volume) found outside the
translated pattern (outside by more than half a mean spacing: the edge's
sharpness).
"""

from __future__ import annotations

import math

import numpy as np

from sphbench.core import Options, Particles, Simulation, relativistic
from sphbench.ics.budget import check_particle_count
from sphbench.ics.lattice import hexagonal_rows
from sphbench.metrics import l1_error

DEFAULTS = {"t_end": 1.0001000150020003, "velocity": 0.9999, "pressure": 2.5,
            "rho_inside": 2.0, "rho_outside": 1.0, "shape": "square"}
SHAPES = ("square", "triangle")
#: Parameters that must be > 0 (checked when a case is read).
POSITIVE = ("pressure", "rho_inside", "rho_outside")

LOW, HIGH = 0.25, 0.75


def _inside(x, shift: float, margin: float = 0.0, shape: str = "square"):
    """Whether the points lie in the pattern translated by `shift` along x
    (periodic), grown by `margin` on every side."""
    xs = np.column_stack([(x[:, 0] - shift) % 1.0, x[:, 1]])
    if shape == "square":
        return np.all((xs > LOW - margin) & (xs < HIGH + margin), axis=1)
    # Triangle: y > LOW and |x - 1/2| < (HIGH - y) / 2 (slope 2 edges), each
    # edge moved out by `margin` along its normal (sqrt(5)/2 margin along x).
    centre = 0.5 * (LOW + HIGH)
    half_width = 0.5 * (HIGH - xs[:, 1]) + 0.5 * math.sqrt(5.0) * margin
    return (xs[:, 1] > LOW - margin) & (np.abs(xs[:, 0] - centre) < half_width)


#: Largest stretch of either lattice from the equilateral one (row spacing /
#: (sqrt(3)/2 spacing along the rows) - 1, in either direction) accepted.
MAX_STRETCH = 0.1

_ROW_RATIO = math.sqrt(3.0) / 2.0


def _stretch(per_row: int, rows: int, width: float, height: float) -> float:
    """|log| of (row spacing) / (sqrt(3)/2 spacing along the rows)."""
    return abs(math.log((height / rows) / (_ROW_RATIO * width / per_row)))


def layout(resolution: int) -> dict:
    """Counts of the two lattices: ``outer`` = (points per row, rows) in the
    unit box, ``inner`` = (points per row, rows) in the square, and the
    stretch of each from the equilateral lattice.

    ny runs over the multiples of 4 near resolution / (sqrt(3)/2); for each,
    (m, k) over the factor pairs of resolution ny / 2 with k even (rows
    alternate as in the box); the pair of lattices with the smallest largest
    stretch wins (ties: the first found)."""
    if resolution < 8 or resolution % 4:
        raise ValueError("the square needs a resolution >= 8 divisible by 4")
    # Before the search over factor pairs, which is as long as the lattice:
    # about nx^2 / (sqrt(3) / 2) points outside and a quarter more inside.
    check_particle_count(1.25 * resolution**2 / _ROW_RATIO)
    nx = resolution
    centre = round(nx / _ROW_RATIO / 4)
    best = None
    for ny in range(4 * max(1, centre - 2), 4 * (centre + 3), 4):
        outer = _stretch(nx, ny, 1.0, 1.0)
        inner_count = nx * ny // 2  # twice the (nx / 2) (ny / 2) points cut out
        for m in range(1, inner_count + 1):
            if inner_count % m or (inner_count // m) % 2:
                continue
            k = inner_count // m
            score = max(outer, _stretch(m, k, HIGH - LOW, HIGH - LOW))
            if best is None or score < best[0]:
                best = (score, ny, m, k)
    _, ny, m, k = best
    return {"outer": (nx, ny), "inner": (m, k),
            "stretch_outer": math.expm1(_stretch(nx, ny, 1.0, 1.0)),
            "stretch_inner": math.expm1(_stretch(m, k, HIGH - LOW, HIGH - LOW))}


def positions(resolution: int) -> np.ndarray:
    """The particles of :func:`layout`: the box lattice outside the square,
    then the square's own lattice."""
    counts = layout(resolution)
    largest = max(counts["stretch_outer"], counts["stretch_inner"])
    if largest > MAX_STRETCH:
        raise ValueError(f"resolution {resolution}: no pair of hexagonal lattices with "
                         f"density ratio 2 fits the box and the square within a stretch of "
                         f"{MAX_STRETCH:.0%} (best {largest:.1%}); try 40, 80 or 120")
    nx, ny = counts["outer"]
    m, k = counts["inner"]
    outer = hexagonal_rows((0.0, 0.0), (1.0, 1.0), nx, ny)
    outer = outer[~_inside(outer, 0.0)]
    inner = hexagonal_rows((LOW, LOW), (HIGH, HIGH), m, k)
    return np.concatenate([outer, inner])


def triangle_positions(resolution: int) -> tuple[np.ndarray, int]:
    """The triangle's particles (see the module's docstring) and the box
    lattice's point count (which sets the baryon number per particle)."""
    if resolution < 8 or resolution % 2:
        raise ValueError("the triangle needs an even resolution >= 8")
    check_particle_count(1.25 * resolution**2 / _ROW_RATIO)
    nx = resolution
    ny = 2 * max(1, round(nx / _ROW_RATIO / 2))   # even: the lattice wraps
    # Spacing / sqrt(2): twice the number density, equilateral as the box's.
    spacing = math.sqrt(0.5) / nx
    # Each lattice stops a quarter of the inner spacing short of the edges, so
    # that where the slanted edges cut both no two points nearly coincide.
    gap = 0.25 * spacing
    outer = hexagonal_rows((0.0, 0.0), (1.0, 1.0), nx, ny)
    outer = outer[~_inside(outer, 0.0, margin=gap, shape="triangle")]
    per_row = int(math.ceil(1.0 / spacing))
    rows = int(math.ceil(1.0 / (_ROW_RATIO * spacing)))
    inner = hexagonal_rows((0.0, 0.0), (per_row * spacing, rows * _ROW_RATIO * spacing),
                           per_row, rows)
    inner = inner[_inside(inner, 0.0, margin=-gap, shape="triangle")]
    return np.concatenate([outer, inner]), nx * ny


def setup(params: dict, options: Options, resolution: int):
    """``resolution`` = particles per row along x outside (a multiple of 4)."""
    if options.ndim != 2:
        raise ValueError("the relativistic square advection is a 2D case")
    if params["rho_inside"] != 2.0 * params["rho_outside"]:
        raise ValueError("the lattices give rho_inside = 2 rho_outside")
    if not abs(params["velocity"]) < 1:
        raise ValueError("velocity must satisfy |v| < 1")
    shape = params["shape"]
    if shape not in SHAPES:
        raise ValueError(f"unknown shape {shape!r}; known: {', '.join(SHAPES)}")
    if shape == "triangle":
        x, box_points = triangle_positions(resolution)
    else:
        x = positions(resolution)
        nx, ny = layout(resolution)["outer"]
        box_points = nx * ny
    options = options.with_(physics=relativistic(options),
                            boundary=("periodic", "periodic", "open"),
                            lower=(0.0, 0.0, 0.0), upper=(1.0, 1.0, 1.0))
    density = np.where(_inside(x, 0.0, shape=shape), params["rho_inside"],
                       params["rho_outside"])
    mass = params["rho_outside"] / box_points
    v = np.zeros_like(x)
    v[:, 0] = params["velocity"]
    lorentz = 1.0 / math.sqrt((1.0 - params["velocity"]) * (1.0 + params["velocity"]))
    gamma = options.gamma

    def particles_with(rho, h=None):
        u = params["pressure"] / ((gamma - 1.0) * rho / lorentz)
        return Particles.create(x, v, mass, u, rho, h=h, eta=options.eta)

    probe = particles_with(density)
    Simulation(probe, options)
    return particles_with(probe.rho.copy(), h=probe.h.copy()), options


def analyze(sim: Simulation, params: dict) -> dict:
    p = sim.particles
    shift = params["velocity"] * sim.time
    volumes = p.mass / p.rho
    shape = params["shape"]
    exact = np.where(_inside(p.x, shift, shape=shape), params["rho_inside"],
                     params["rho_outside"])
    dense = p.rho > 0.5 * (params["rho_inside"] + params["rho_outside"])
    spacing = 1.0 / np.sqrt(p.n)
    outside = dense & ~_inside(p.x, shift, margin=0.5 * spacing, shape=shape)
    return {
        "l1_N": l1_error(p.rho, exact, volumes) / params["rho_outside"],
        "pressure_noise": float(np.std(p.pressure) / np.mean(p.pressure)),
        "dense_outside_fraction": float(volumes[outside].sum() / volumes[dense].sum()),
    }
