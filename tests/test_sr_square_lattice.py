"""The close-packed initial conditions of the relativistic square advection
(sphbench/problems/sr_square.py): hexagonal lattices with exactly twice the
number density inside the square, wrapping the periodic box seamlessly,
and SPH densities on them within the lattice accuracy."""

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from sphbench.ic_export import set_up
from sphbench.ics.lattice import hexagonal_rows
from sphbench.problems import sr_square


def test_hexagonal_rows_is_equilateral_at_the_close_packed_aspect():
    # 4 rows of 6 over a height of 4 sqrt(3)/2 spacings: every point has six
    # neighbours at the same distance (periodically).
    width = 6.0
    height = 4 * math.sqrt(3.0) / 2.0
    x = hexagonal_rows((0.0, 0.0), (width, height), 6, 4) / np.array([width, height])
    scaled = cKDTree(x * [width, height], boxsize=[width, height])
    distances, _ = scaled.query(x * [width, height], k=8)
    np.testing.assert_allclose(distances[:, 1:7], 1.0, rtol=1e-12)
    assert np.all(distances[:, 7] > 1.7)


@pytest.mark.parametrize("resolution", [40, 80, 120])
def test_counts_give_exactly_twice_the_number_density_inside(resolution):
    counts = sr_square.layout(resolution)
    x = sr_square.positions(resolution)
    inside = sr_square._inside(x, 0.0)
    nx, ny = counts["outer"]
    m, k = counts["inner"]
    assert counts["outer"][0] == resolution and nx % 4 == 0 and ny % 4 == 0 and k % 2 == 0
    assert inside.sum() == m * k
    assert (~inside).sum() == nx * ny * 3 // 4
    # Per unit area: the square is a quarter of the box.
    assert inside.sum() * 0.75 == 2 * (~inside).sum() * 0.25
    assert max(counts["stretch_outer"], counts["stretch_inner"]) <= sr_square.MAX_STRETCH
    assert np.all((x >= 0.0) & (x < 1.0))
    if resolution == 120:  # the case's largest run: about 20k particles
        assert len(x) == 20400


def six_nearest(x):
    """Distances to the six nearest neighbours in the periodic unit box."""
    distances, _ = cKDTree(x, boxsize=1.0).query(x, k=7)
    return distances[:, 1:]


def hexagon(per_row: int, rows: int, width: float, height: float) -> np.ndarray:
    """The six neighbour distances of a (stretched) hexagonal lattice, sorted:
    two along the row, four in the rows above and below."""
    along = width / per_row
    diagonal = math.hypot(0.5 * along, height / rows)
    return np.sort([along, along] + [diagonal] * 4)


@pytest.mark.parametrize("resolution", [40, 120])
def test_lattices_wrap_the_periodic_box_without_gap_or_overlap(resolution):
    nx, ny = sr_square.layout(resolution)["outer"]
    m, k = sr_square.layout(resolution)["inner"]
    x = sr_square.positions(resolution)
    d = six_nearest(x)
    outer = hexagon(nx, ny, 1.0, 1.0)
    # Points in the rows and columns at the box edges have their six
    # neighbours (some across the boundary) at the lattice distances: no gap
    # (one would be farther) and no overlap (one would be nearer).
    edge = (np.minimum(x[:, 0], 1.0 - x[:, 0]) < 1.0 / nx) | \
           (np.minimum(x[:, 1], 1.0 - x[:, 1]) < 1.0 / ny)
    assert edge.sum() >= 2 * (nx + ny) - 4  # two rows, two columns
    np.testing.assert_allclose(d[edge], np.broadcast_to(outer, d[edge].shape), rtol=1e-12)
    far_out = ~sr_square._inside(x, 0.0, margin=0.05)
    far_in = sr_square._inside(x, 0.0, margin=-0.05)
    np.testing.assert_allclose(d[far_out], np.broadcast_to(outer, d[far_out].shape),
                               rtol=1e-12)
    inner = hexagon(m, k, 0.5, 0.5)
    np.testing.assert_allclose(d[far_in], np.broadcast_to(inner, d[far_in].shape), rtol=1e-12)
    # At the contacts the lattices meet without overlapping: the closest pair
    # is at least a quarter of each spacing apart along x (rows end a quarter
    # or three quarters of a spacing from a vertical edge).
    assert d[:, 0].min() >= 0.25 * (1.0 / nx + 0.5 / m) * (1 - 1e-12)


def test_initial_sph_density_is_within_the_lattice_accuracy():
    """N of the set-up (the SPH sum of its probe run) away from the contacts:
    measured max |N / N_nominal - 1| = 8.09e-5 inside and 8.00e-5 outside at
    resolution 40 (M6, eta 1, the same bias on both lattices); bound 1.2e-4."""
    ic = set_up("sr_square", 2, 40)
    particles, params = ic.particles, ic.parameters
    far_out = ~sr_square._inside(particles.x, 0.0, margin=0.05)
    far_in = sr_square._inside(particles.x, 0.0, margin=-0.05)
    assert np.max(np.abs(particles.rho[far_out] / 1.0 - 1.0)) < 1.2e-4
    assert np.max(np.abs(particles.rho[far_in] / 2.0 - 1.0)) < 1.2e-4
    # The careful contact: uniform initial pressure from these densities.
    lorentz = 1.0 / math.sqrt(1.0 - params["velocity"] ** 2)
    pressure = (params["gamma"] - 1.0) * particles.rho / lorentz * particles.u
    np.testing.assert_allclose(pressure, params["pressure"], rtol=1e-12)


@pytest.mark.parametrize("resolution, text", [(30, "divisible by 4"),
                                              (32, "within a stretch of 10%")])
def test_resolutions_without_a_close_packed_layout_are_refused(resolution, text):
    with pytest.raises(ValueError, match=text):
        sr_square.positions(resolution)


def test_triangle_lattices_have_twice_the_number_density_inside():
    """The triangle (shape = triangle): equilateral lattices whose spacings
    differ by sqrt(2), so the SPH density away from the edges is 2 inside and
    1 outside to the lattices' accuracy (the box lattice is stretched by
    ny = even rows: 1.0 % at 40), and the pressure of the careful contact is
    uniform."""
    ic = set_up("sr_triangle", 2, 40)
    particles, params = ic.particles, ic.parameters
    shape = "triangle"
    far_out = ~sr_square._inside(particles.x, 0.0, margin=0.05, shape=shape)
    far_in = sr_square._inside(particles.x, 0.0, margin=-0.05, shape=shape)
    assert far_in.sum() > 100 and far_out.sum() > 1000
    ratio = np.median(particles.rho[far_in]) / np.median(particles.rho[far_out])
    assert ratio == pytest.approx(2.0, rel=0.02)
    lorentz = 1.0 / math.sqrt(1.0 - params["velocity"] ** 2)
    pressure = (params["gamma"] - 1.0) * particles.rho / lorentz * particles.u
    np.testing.assert_allclose(pressure, params["pressure"], rtol=1e-12)
    # Nothing overlaps where the lattices meet.
    assert six_nearest(particles.x)[:, 0].min() > 0.5 * math.sqrt(0.5) / 40   # measured 0.74
