"""The benchmark problems: a 3D periodic uniform box, the catalogue's 3D
Sod tube and a cold self-gravitating sphere, sized by gas-particle number,
with M4 (~57 neighbours) or M6 (~113 neighbours).  Shared by the
pytest-benchmark suite and the memory probe.
"""

import numpy as np

from sphbench.cases import load_case
from sphbench.core import Options, Particles, Simulation
from sphbench.problems import shock_tube

#: Kernel settings: eta for ~57 (M4) and ~113 (M6) neighbours in 3D.
KERNELS = {"M4": {"kernel": "M4", "eta": 1.2}, "M6": {"kernel": "M6", "eta": 1.0}}
PROBLEMS = ("box", "sod")
#: Steps taken before measuring, to leave the lattice start behind.
WARMUP_STEPS = 2


def uniform_box(n_target: int, kernel: str) -> tuple[Particles, Options]:
    """rho = 1, u = 1 (P = 2/3) on a cubic lattice of about n_target
    particles, each moved by up to 5 % of a spacing (seeded), periodic."""
    side = max(4, round(n_target ** (1.0 / 3.0)))
    spacing = 1.0 / side
    axis = (np.arange(side) + 0.5) * spacing
    x = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
    rng = np.random.default_rng(12345)
    x = np.mod(x + rng.uniform(-0.05, 0.05, x.shape) * spacing, 1.0)
    n = len(x)
    settings = KERNELS[kernel]
    particles = Particles.create(x=x, v=np.zeros_like(x), mass=1.0 / n, u=1.0, rho=1.0,
                                 eta=settings["eta"])
    options = Options(ndim=3, kernel=settings["kernel"], eta=settings["eta"],
                      boundary=("periodic",) * 3)
    return particles, options


def sod_tube(n_target: int, kernel: str, shock_scheme: bool = False) -> tuple[Particles, Options]:
    """The catalogue's 3D Sod tube (sod.toml) with about n_target gas
    particles: its cross-section holds a fixed number of particles, so the
    particle number grows with the resolution along the tube.  The textbook
    dissipation the README's timings were measured with, or with
    ``shock_scheme`` the case's own (reconstructed viscosity, approach-linear
    conductivity at alpha_u = 0.5), at the kernel's settings."""
    case = load_case("sod")
    numerics = ({} if shock_scheme else
                {"reconstruction": "none", "cond_signal": "price2008", "alpha_u": 1.0})
    params = case.with_overrides({**KERNELS[kernel], **numerics}, 3)
    options = case.options(params, 3)
    probe = 100
    particles, _ = shock_tube.setup(params, options, probe)
    resolution = max(8, round(probe * n_target / int(particles.gas.sum())))
    return shock_tube.setup(params, options, resolution)


def gravity_sphere(n_target: int, kernel: str) -> tuple[Particles, Options]:
    """A cold uniform sphere of unit mass and radius (u = 0.05, as Evrard's
    collapse starts) on the box's jittered lattice, with self-gravity by the
    tree (theta 0.5, kernel softening) and open boundaries."""
    side = max(6, round((n_target * 6.0 / np.pi) ** (1.0 / 3.0)))
    spacing = 2.0 / side
    axis = (np.arange(side) + 0.5) * spacing - 1.0
    x = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
    rng = np.random.default_rng(12345)
    x = x + rng.uniform(-0.05, 0.05, x.shape) * spacing
    x = x[np.linalg.norm(x, axis=1) < 1.0]
    n = len(x)
    settings = KERNELS[kernel]
    density = 3.0 / (4.0 * np.pi)
    particles = Particles.create(x=x, v=np.zeros_like(x), mass=1.0 / n, u=0.05, rho=density,
                                 eta=settings["eta"])
    options = Options(ndim=3, kernel=settings["kernel"], eta=settings["eta"],
                      boundary=("open",) * 3, lower=(-2.0,) * 3, upper=(2.0,) * 3,
                      self_gravity="tree", opening_angle=0.5, av_switch="cullen-dehnen")
    return particles, options


def initial_conditions(problem: str, n_target: int, kernel: str) -> tuple[Particles, Options]:
    if problem == "sod-shock":
        return sod_tube(n_target, kernel, shock_scheme=True)
    return {"box": uniform_box, "sod": sod_tube,
            "sphere": gravity_sphere}[problem](n_target, kernel)


def shuffled(particles: Particles) -> Particles:
    """The same particles in a random (seeded) memory order: what a long run
    whose particles have mixed looks like to the caches."""
    return particles.reordered(np.random.default_rng(2024).permutation(particles.n))


def build(problem: str, n_target: int, kernel: str, shuffle: bool = False) -> Simulation:
    particles, options = initial_conditions(problem, n_target, kernel)
    sim = Simulation(shuffled(particles) if shuffle else particles, options)
    for _ in range(WARMUP_STEPS):
        sim.step()
    return sim


def gas_count(sim: Simulation) -> int:
    return int(np.count_nonzero(sim.particles.frozen == 0))
