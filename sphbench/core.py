"""The Pythonic face of the Fortran core.

Particle data live in C-ordered ``(n, ndim)`` float64 numpy arrays owned by
:class:`Particles`; the core receives their transposes, which are
Fortran-ordered ``(ndim, n)`` views of the same memory, so a step copies
nothing.  The extension declares every particle array ``intent(inout)``,
which makes f2py refuse (rather than silently copy) an array of the wrong
order or type.
"""

from __future__ import annotations

import math
import os
import threading
import weakref
from dataclasses import dataclass, field, fields, replace
from typing import Callable

import numpy as np

# Threads waiting at a barrier sleep instead of spinning, unless the user
# chose otherwise: libgomp reads this once, when the extension loads it.
# Beside another busy program a spinning thread holds the core its partner
# needs (measured on 2 cores beside a 2-thread OpenMP program: a 1e4-particle
# 3D step on 2 threads 1.49 times as long as on 1 thread with libgomp's
# default, 0.73 with passive; no change on a quiet machine, 0.50 and 0.52).
os.environ.setdefault("OMP_WAIT_POLICY", "passive")

from sphbench import _core  # noqa: E402

_api = _core.api

#: Kernel names and the ids of ``fortran/kernels.f90``.
KERNELS = {
    "M4": 1,
    "M5": 2,
    "M6": 3,
    "WendlandC2": 4,
    "WendlandC4": 5,
    "WendlandC6": 6,
}
FORMULATIONS = {"variational": 1, "vanilla": 2}
AV_SWITCHES = {"none": 0, "morris-monaghan": 1, "cullen-dehnen": 2, "entropy": 3,
               "entropy-noise": 4, "rosswog2020": 5}
CONDUCTIVITY_SWITCHES = {"none": 0, "price2008": 1}
CONDUCTIVITY_SIGNALS = {"price2008": 1, "linear": 2, "velocity": 3,
                        "approach-linear": 4}
BOUNDARIES = {"open": 0, "periodic": 1, "mirror": 2}
GRADIENTS = {"kernel": 1, "matrix": 2}
VOLUMES = {"mass": 1, "pressure": 2}
RECONSTRUCTIONS = {"none": 0, "van-leer": 1}
PHYSICS = {"newtonian": 1, "special-relativistic": 2, "general-relativistic": 3}
METRICS = {"minkowski": 0, "schwarzschild": 1, "kerr": 2, "moving-frame": 3}
SR_DISSIPATIONS = {"pressure": 1, "jump": 2}
ENERGY_VARIABLES = {"energy": 1, "entropy": 2}
SELF_GRAVITY = {"none": 0, "tree": 1}
SOFTENINGS = {"kernel": 1, "fixed": 2}
EXTERNAL_POTENTIALS = {"none": 0, "point-mass": 1, "paczynski-wiita": 2}

#: Status codes of ``fortran/errors.f90``.
STATUS_NAMES = {
    1: "invalid input",
    2: "unphysical state",
    3: "no convergence",
    4: "time step collapse",
    5: "geometry",
    6: "out of memory",
}


class SphError(RuntimeError):
    """The core returned an error status; the message names the problem."""

    def __init__(self, status: int, message: str):
        self.status = status
        kind = STATUS_NAMES.get(status, f"status {status}")
        super().__init__(f"{kind}: {message}")


class SphInputError(SphError, ValueError):
    """Invalid options or initial conditions."""


def _raise_for_status(status: int, message: bytes | str, setup: bool = True) -> None:
    """Turn a core status into an exception; during setup (options, initial
    conditions) invalid-state and geometry errors are input errors."""
    if status == 0:
        return
    text = message.decode() if isinstance(message, bytes) else str(message)
    text = text.strip()
    if status == 1 or (setup and status in (2, 5)):
        raise SphInputError(status, text)
    raise SphError(status, text)


def _choice(name: str, value: str, table: dict[str, int]) -> int:
    try:
        return table[value]
    except KeyError:
        known = ", ".join(table)
        raise SphInputError(1, f"unknown {name} {value!r}; known: {known}") from None


@dataclass(frozen=True)
class Options:
    """Run-time options of the core (see ``fortran/config.f90``)."""

    ndim: int = 1
    kernel: str = "M4"
    eta: float = 1.2
    h_tolerance: float = 1e-8
    h_max_iterations: int = 100
    gamma: float = 5.0 / 3.0
    formulation: str = "variational"
    alpha: float = 1.0
    """Viscosity coefficient without a switch; the initial value with one."""
    alpha_min: float = 0.1
    alpha_max: float = 1.0
    beta: float = 2.0
    av_switch: str = "none"
    av_decay: float = 0.1
    alpha_u: float = 1.0
    cond_switch: str = "none"
    courant: float = 0.3
    force_factor: float = 0.25
    dt_min: float = 1e-12
    boundary: tuple[str, str, str] = ("open", "open", "open")
    lower: tuple[float, float, float] = (0.0, 0.0, 0.0)
    upper: tuple[float, float, float] = (1.0, 1.0, 1.0)
    gravity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Uniform external acceleration (e.g. Rayleigh-Taylor)."""
    gradient: str = "kernel"
    """``kernel`` (grad-h kernel gradients) or ``matrix`` (integral approach)."""
    volume: str = "mass"
    """Volume element weight X: ``mass`` (V = m/rho) or ``pressure`` (X = P^k)."""
    volume_exponent: float = 0.05
    """k in X = P^k."""
    reconstruction: str = "none"
    """Velocities of the viscous terms: ``none`` or ``van-leer`` (limited, to the midpoint)."""
    physics: str = "newtonian"
    """``newtonian`` (evolves v, u), ``special-relativistic`` (evolves the canonical
    momentum and energy per baryon, c = 1; see ``fortran/sr_step.f90``) or
    ``general-relativistic`` (the same on the fixed ``metric``, G = c = 1)."""
    sr_dissipation: str = "pressure"
    """Relativistic dissipation (``fortran/sr_hydro.f90``): ``pressure`` (a viscous
    pressure on the jump of the projected canonical momentum S*, whose Newtonian
    limit is the Newtonian core's) or ``jump`` (Chow & Monaghan 1997, Rosswog 2010:
    the jumps of S* and epsilon* with kernel-averaged gradients)."""
    energy_variable: str = "energy"
    """Thermal variable of general-relativistic gas (``fortran/sr_step.f90``): ``energy``
    (the canonical energy epsilon; sum nu epsilon conserved to round-off) or ``entropy``
    (K = P / n^Gamma, as PHANTOM's GR: changed only by dissipation, and every S with
    K >= 0 is a state, so cold orbiting gas is not held to tiny steps; energy is then
    conserved to the integrator's error).  ``particles.energy`` holds epsilon either
    way; with ``entropy`` ``dudt`` is dK/dt."""
    cond_signal: str = "price2008"
    """Signal speed of the conductivity: ``price2008`` (sqrt(|P_a - P_b| / rho_ab),
    Price 2008), ``linear`` (|P_a - P_b| / (rho_ab c_ab), ours: a finite gain in
    pressure equilibrium), ``velocity`` (|v_ab . e_ab|, Wadsley et al. 2008; as
    PHANTOM with self-gravity: zero in hydrostatic equilibrium) or
    ``approach-linear`` (max(-v_ab . e_ab, 0) + |P_a - P_b| / (rho_ab c_ab), ours: on
    at shocks and pressure jumps, off at contacts in pressure equilibrium and in
    expansions); all but the first Newtonian physics only."""
    self_gravity: str = "none"
    """``none`` or ``tree``: self-gravity by the fast multipole tree of
    ``fortran/gravity_tree.f90`` (3D, open boundaries)."""
    gravitational_constant: float = 1.0
    opening_angle: float = 0.5
    """theta of the tree's geometric opening criterion, in [0, 1) (0: direct sums)."""
    softening: str = "kernel"
    """``kernel``: each particle's own kernel with its h (Price & Monaghan 2007, with
    their correction terms); ``fixed``: the same kernel with ``softening_length``."""
    softening_length: float = 0.0
    free_fall_factor: float = 0.1
    """Self-gravity's time step: dt <= free_fall_factor / sqrt(G rho_max)."""
    orbit_factor: float = 0.02
    """Point masses: dt <= orbit_factor sqrt(r^3 / (G (M_1 + M_2))) for every pair; GR test
    particles: dt <= orbit_factor sqrt(r^3 / M) about the hole."""
    external_potential: str = "none"
    """``none``, ``point-mass`` (-G M / r) or ``paczynski-wiita`` (-G M / (r - r_s))."""
    potential_mass: float = 1.0
    potential_centre: tuple[float, float, float] = (0.0, 0.0, 0.0)
    schwarzschild_radius: float = 0.0
    """r_s of the Paczynski-Wiita potential."""
    pairs_per_thread: float = 1.0e4
    """Least work per thread of a step, in neighbour pairs (gas particles times the
    neighbours eta implies): a smaller step uses fewer threads, whose parallel regions
    would be too short to share (0: every thread always).  Changes no result."""
    metric: str = "minkowski"
    """General-relativistic runs: ``minkowski``, ``schwarzschild`` or ``kerr``, in
    Cartesian Kerr-Schild coordinates with the hole at the origin, or
    ``moving-frame``: flat space in coordinates x' = x - V t (``fortran/metric.f90``)."""
    black_hole_mass: float = 1.0
    black_hole_spin: float = 0.0
    """a / M of the Kerr metric, in [-1, 1] (positive: rotating towards +phi)."""
    test_particles: bool = False
    """General-relativistic runs: the particles are dust on geodesics (no pressure,
    no neighbours); S and x are evolved, epsilon = -U_0 follows from them."""
    frame_velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """V of metric = moving-frame (|V| < 1)."""
    accretion_radius: float = 0.0
    """General-relativistic runs: particles whose spheroidal radius falls below this
    leave the run after a step, their totals kept in ``Simulation.absorbed``
    (0: none)."""
    symmetric_steps: int = 0
    """Time-symmetric steps (Hut, Makino & McMillan 1995, ApJ 443, L93): the step
    dt = (tau(start) + tau(end)) / 2 of the time-step criteria tau at both its ends,
    by this many fixed-point iterations, each a trial step from the start (0: dt =
    tau(start), not time-symmetric, so the energy of an orbit drifts secularly; 1 is
    enough: a Kepler binary's drift over 100 orbits falls from 3e-4 to 1e-8).  Each
    iteration costs one more step: meant for point masses and test particles."""

    @property
    def relativistic(self) -> bool:
        """Special- or general-relativistic (the canonical variables S, epsilon)."""
        return self.physics in ("special-relativistic", "general-relativistic")

    @property
    def general_relativistic(self) -> bool:
        return self.physics == "general-relativistic"

    @property
    def support_radius(self) -> float:
        """Kernel support in units of h."""
        return float(_api.support_radius(_choice("kernel", self.kernel, KERNELS)))

    def with_(self, **changes) -> "Options":
        return replace(self, **changes)

    @classmethod
    def names(cls) -> list[str]:
        return [f.name for f in fields(cls)]

    def configure(self) -> None:
        """Validate these options in the core and make them the active ones."""
        if self.ndim not in (1, 2, 3):
            raise SphInputError(1, f"ndim must be 1, 2 or 3, got {self.ndim!r}")
        boundary = [_choice("boundary", b, BOUNDARIES) for b in self.boundary]
        if any(len(v) != 3 for v in (boundary, self.lower, self.upper, self.gravity,
                                     self.potential_centre, self.frame_velocity)):
            raise SphInputError(1, "boundary, lower, upper, gravity, potential_centre and "
                                   "frame_velocity need three entries")
        status, message = _api.configure(
            self.ndim,
            _choice("kernel", self.kernel, KERNELS),
            float(self.eta),
            float(self.h_tolerance),
            int(self.h_max_iterations),
            float(self.gamma),
            _choice("formulation", self.formulation, FORMULATIONS),
            float(self.alpha_min),
            float(self.alpha_max),
            float(self.beta),
            _choice("viscosity switch", self.av_switch, AV_SWITCHES),
            float(self.av_decay),
            float(self.alpha_u),
            _choice("conductivity switch", self.cond_switch, CONDUCTIVITY_SWITCHES),
            float(self.courant),
            float(self.force_factor),
            float(self.dt_min),
            np.asarray(boundary, dtype=np.intc),
            np.asarray(self.lower, dtype=np.float64),
            np.asarray(self.upper, dtype=np.float64),
            np.asarray(self.gravity, dtype=np.float64),
            _choice("gradient", self.gradient, GRADIENTS),
            _choice("volume element", self.volume, VOLUMES),
            float(self.volume_exponent),
            _choice("reconstruction", self.reconstruction, RECONSTRUCTIONS),
            _choice("physics", self.physics, PHYSICS),
            _choice("sr_dissipation", self.sr_dissipation, SR_DISSIPATIONS),
            _choice("cond_signal", self.cond_signal, CONDUCTIVITY_SIGNALS),
            _choice("self_gravity", self.self_gravity, SELF_GRAVITY),
            float(self.gravitational_constant),
            float(self.opening_angle),
            _choice("softening", self.softening, SOFTENINGS),
            float(self.softening_length),
            float(self.free_fall_factor),
            float(self.orbit_factor),
            _choice("external_potential", self.external_potential, EXTERNAL_POTENTIALS),
            float(self.potential_mass),
            np.asarray(self.potential_centre, dtype=np.float64),
            float(self.schwarzschild_radius),
            float(self.pairs_per_thread),
            _choice("metric", self.metric, METRICS),
            float(self.black_hole_mass),
            float(self.black_hole_spin),
            int(bool(self.test_particles)),
            np.asarray(self.frame_velocity, dtype=np.float64),
            _choice("energy_variable", self.energy_variable, ENERGY_VARIABLES),
            float(self.accretion_radius),
        )
        _raise_for_status(status, message)
        if not (math.isfinite(self.accretion_radius) and self.accretion_radius >= 0.0):
            raise SphInputError(1, f"accretion_radius must be >= 0, got {self.accretion_radius}")
        if self.accretion_radius > 0.0 and not self.general_relativistic:
            raise SphInputError(1, "accretion_radius needs physics = general-relativistic "
                                   "(Newtonian runs accrete onto sinks)")
        if not (isinstance(self.symmetric_steps, (int, np.integer))
                and not isinstance(self.symmetric_steps, bool) and self.symmetric_steps >= 0):
            raise SphInputError(1, f"symmetric_steps must be an integer >= 0 (iterations), "
                                   f"got {self.symmetric_steps!r}")
        global _active_simulation
        _active_simulation = None


#: The Simulation whose options the core holds.  The core keeps one set of
#: options per process, so a Simulation puts back its own before each call
#: when another (or a bare Options.configure) has replaced them; a weak
#: reference, so that it neither keeps a finished run alive nor mistakes a
#: new object at the same address for it.
_active_simulation: weakref.ref | None = None
#: Held from activating a Simulation's options to the end of its call, so that
#: Python threads stepping different simulations cannot interleave the two.
_core_lock = threading.RLock()


def _empty_slots(ndim: int, vectors: tuple[bool, ...], last_integer: bool) -> tuple:
    """One unused slot per array: (ndim, 1) Fortran-ordered where `vectors`
    says so, (1,) otherwise; the last an int array when `last_integer`."""
    views = [np.zeros((ndim, 1), order="F") if vector else np.zeros(1) for vector in vectors]
    if last_integer:
        views[-1] = np.zeros(1, dtype=np.intc)
    return tuple(views)


def _vector_array(values, n: int, ndim: int, name: str) -> np.ndarray:
    array = np.array(values, dtype=np.float64, order="C", copy=True)
    if array.ndim == 1 and ndim == 1:
        array = array.reshape(n, 1)
    if array.shape != (n, ndim):
        raise SphInputError(1, f"{name} must have shape ({n}, {ndim}), got {array.shape}")
    return array


def _scalar_array(values, n: int, name: str, dtype=np.float64) -> np.ndarray:
    array = np.array(values, dtype=dtype, order="C", copy=True)
    if array.ndim == 0:
        array = np.full(n, array, dtype=dtype)
    if array.shape != (n,):
        raise SphInputError(1, f"{name} must have shape ({n},), got {array.shape}")
    return array


@dataclass
class Particles:
    """Particle arrays shared, without copies, with the Fortran core."""

    x: np.ndarray
    v: np.ndarray
    mass: np.ndarray
    u: np.ndarray
    h: np.ndarray
    rho: np.ndarray
    frozen: np.ndarray
    acc: np.ndarray = field(default=None)
    dudt: np.ndarray = field(default=None)
    omega: np.ndarray = field(default=None)
    pressure: np.ndarray = field(default=None)
    sound_speed: np.ndarray = field(default=None)
    alpha: np.ndarray = field(default=None)
    alpha_u: np.ndarray = field(default=None)
    divv: np.ndarray = field(default=None)
    potential: np.ndarray = field(default=None)
    """Gravitational potential per unit mass of the last evaluation (self-gravity,
    sinks and the external potential)."""
    momentum: np.ndarray = field(default=None)
    """Special-relativistic runs: canonical momentum per baryon S, (n, ndim)."""
    energy: np.ndarray = field(default=None)
    """Special-relativistic runs: canonical energy per baryon epsilon, (n,)."""

    @classmethod
    def create(cls, x, v, mass, u, rho, h=None, frozen=None, eta: float = 1.2):
        """Build particle arrays; h defaults to eta (m/rho)^(1/D)."""
        x = np.asarray(x, dtype=np.float64)
        n = x.shape[0]
        if n < 1:
            raise SphInputError(1, "need at least one particle (N >= 1)")
        ndim = 1 if x.ndim == 1 else x.shape[1]
        mass = _scalar_array(mass, n, "mass")
        rho = _scalar_array(rho, n, "rho")
        if h is None:
            with np.errstate(all="ignore"):
                h = eta * (mass / rho) ** (1.0 / ndim)
        if frozen is None:
            frozen = np.zeros(n, dtype=np.intc)
        return cls(
            x=_vector_array(x, n, ndim, "x"),
            v=_vector_array(v, n, ndim, "v"),
            mass=mass,
            u=_scalar_array(u, n, "u"),
            h=_scalar_array(h, n, "h"),
            rho=rho,
            frozen=_scalar_array(frozen, n, "frozen", dtype=np.intc),
        )

    def __post_init__(self):
        n, ndim = self.x.shape
        if self.acc is None:
            self.acc = np.zeros((n, ndim))
        if self.momentum is None:
            self.momentum = np.zeros((n, ndim))
        for name in ("dudt", "pressure", "sound_speed", "divv", "potential", "energy"):
            if getattr(self, name) is None:
                setattr(self, name, np.zeros(n))
        for name in ("omega", "alpha", "alpha_u"):
            if getattr(self, name) is None:
                setattr(self, name, np.ones(n))

    @property
    def n(self) -> int:
        return self.x.shape[0]

    @property
    def ndim(self) -> int:
        return self.x.shape[1]

    @property
    def gas(self) -> np.ndarray:
        """Mask of the particles that move (not frozen boundary particles)."""
        return self.frozen == 0

    def reordered(self, order) -> "Particles":
        """A copy with every per-particle array in the given order (row i is
        particle ``order[i]``)."""
        return Particles(**{item.name: np.ascontiguousarray(getattr(self, item.name)[order])
                            for item in fields(Particles)})

    def without(self, removed) -> "Particles":
        """A copy without the particles where ``removed`` is true (the others in
        their order)."""
        keep = ~np.asarray(removed, dtype=bool)
        return Particles(**{item.name: np.ascontiguousarray(getattr(self, item.name)[keep])
                            for item in fields(Particles)})

    @classmethod
    def empty(cls, ndim: int) -> "Particles":
        """No gas particles (a run of point masses alone)."""
        return cls(x=np.zeros((0, ndim)), v=np.zeros((0, ndim)), mass=np.zeros(0),
                   u=np.zeros(0), h=np.zeros(0), rho=np.zeros(0),
                   frozen=np.zeros(0, dtype=np.intc))

    def fortran_views(self) -> tuple:
        """The arrays in the order of the core's argument list (no copies).
        The Newtonian entry points take arrays of at least one slot (f2py
        refuses some zero-size arrays) and the particle count apart, so
        without particles these are one unused slot."""
        if self.n == 0:
            return _empty_slots(self.ndim, (True, True, True) + (False,) * 13, True)
        return (
            self.x.T, self.v.T, self.acc.T, self.mass, self.u, self.dudt, self.h,
            self.rho, self.omega, self.pressure, self.sound_speed, self.alpha,
            self.alpha_u, self.divv, self.potential, self.frozen,
        )

    def relativistic_views(self) -> tuple:
        """The arrays of the relativistic entry points (no copies)."""
        return self.fortran_views() + (self.momentum.T, self.energy)

    def lorentz_factor(self) -> np.ndarray:
        return 1.0 / np.sqrt(1.0 - np.sum(self.v**2, axis=1))


@dataclass
class PointMasses:
    """Sink particles (Bate, Bonnell & Price 1995), their arrays shared without
    copies with the core (``fortran/point_masses.f90``): they feel and exert
    gravity, softened with their ``softening`` length (0: Newtonian), and
    accrete gas that comes within ``radius`` (0: none) bound to them."""

    x: np.ndarray
    v: np.ndarray
    mass: np.ndarray
    radius: np.ndarray
    softening: np.ndarray
    acc: np.ndarray = field(default=None)
    spin: np.ndarray = field(default=None)
    """Spin angular momentum (3 components): the accreted orbital angular momentum."""
    torque: np.ndarray = field(default=None)
    """The couple of the last accretions, added to the spin at the next kick (so that
    angular momentum is conserved exactly; ``fortran/point_masses.f90``)."""
    potential: np.ndarray = field(default=None)
    ids: np.ndarray = field(default=None)

    @classmethod
    def create(cls, x, v, mass, radius=0.0, softening=0.0, spin=None, ids=None):
        x = np.array(x, dtype=np.float64, ndmin=2, order="C")
        n, ndim = x.shape
        pm = cls(x=x, v=_vector_array(v, n, ndim, "sink velocities"),
                 mass=_scalar_array(mass, n, "sink masses"),
                 radius=_scalar_array(radius, n, "accretion radii"),
                 softening=_scalar_array(softening, n, "sink softening lengths"),
                 spin=None if spin is None else _vector_array(spin, n, 3, "sink spins"),
                 ids=None if ids is None else _scalar_array(ids, n, "sink ids", np.int64))
        return pm

    @classmethod
    def none(cls, ndim: int) -> "PointMasses":
        return cls.create(np.zeros((0, ndim)), np.zeros((0, ndim)), np.zeros(0))

    def __post_init__(self):
        n, ndim = self.x.shape
        if self.acc is None:
            self.acc = np.zeros((n, ndim))
        if self.spin is None:
            self.spin = np.zeros((n, 3))
        if self.torque is None:
            self.torque = np.zeros((n, 3))
        if self.potential is None:
            self.potential = np.zeros(n)
        if self.ids is None:
            self.ids = np.arange(1, n + 1, dtype=np.int64)

    @property
    def n(self) -> int:
        return self.x.shape[0]

    def fortran_views(self) -> tuple:
        """The sink arrays of the core's argument list (no copies); without
        sinks one unused slot (see Particles.fortran_views)."""
        if self.n == 0:
            views = _empty_slots(self.x.shape[1], (True, True, True) + (False,) * 4, False)
            three = (np.zeros((3, 1), order="F"), np.zeros((3, 1), order="F"))
            return views[:3] + three + views[3:]
        return (self.x.T, self.v.T, self.acc.T, self.spin.T, self.torque.T, self.mass,
                self.radius, self.softening, self.potential)

    def copy(self) -> "PointMasses":
        return PointMasses(**{item.name: getattr(self, item.name).copy()
                              for item in fields(PointMasses)})


@dataclass
class StepInfo:
    dt_courant: float
    dt_force: float
    h_iterations: int
    dt_gravity: float = math.inf
    """Free-fall and point-mass orbit criteria (inf without them)."""
    potential_energy: float = 0.0
    """Gravitational potential energy of the state (self-gravity, sinks, external)."""
    absorbed: int = 0
    """GR gas: particles the step's drift took inside the accretion radius."""
    energy_released: float = 0.0
    """GR gas: the energy the gas left by them gave up to keep its entropy."""

    @property
    def dt(self) -> float:
        return min(self.dt_courant, self.dt_force, self.dt_gravity)


class Simulation:
    """A particle set evolved by the core with one set of options."""

    def __init__(self, particles: Particles, options: Options, threads: int | None = None,
                 sinks: PointMasses | None = None):
        if particles.ndim != options.ndim:
            raise SphInputError(
                1, f"particles are {particles.ndim}-D but options say ndim={options.ndim}")
        if sinks is None:
            sinks = PointMasses.none(options.ndim)
        if sinks.x.shape[1] != options.ndim:
            raise SphInputError(1, f"sinks are {sinks.x.shape[1]}-D but options say "
                                   f"ndim={options.ndim}")
        if options.relativistic and sinks.n > 0:
            raise SphInputError(1, f"physics = {options.physics} does not support sinks")
        self.particles = particles
        self.sinks = sinks
        self.options = options
        self.threads = threads
        #: Original indices of the gas particles accreted by sinks, with the
        #: sink (0-based) and the time.
        self.accretions: list[tuple[int, int, float]] = []
        #: General-relativistic runs: totals of the particles removed at the
        #: accretion radius (as in :meth:`conserved`) and their original indices.
        self.absorbed: dict[str, float] = {}
        self.absorbed_indices: list[int] = []
        self.time = 0.0
        self.steps = 0
        #: Index at the start of the run of each stored particle (changed
        #: only by :meth:`reorder`).
        self.original_index = np.arange(particles.n)
        initial_alpha = options.alpha if options.av_switch == "none" else options.alpha_min
        particles.alpha[:] = initial_alpha
        particles.alpha_u[:] = options.alpha_u
        self._activate()
        self._relativistic = options.relativistic
        if self._relativistic:
            self.info = self._call(_api.sr_derivatives, setup=True)
        else:
            self.info = self._call(_api.derivatives, setup=True)
        self.initial = self.conserved()

    def _activate(self) -> None:
        global _active_simulation
        if self.threads is not None and int(self.threads) < 1:
            raise SphInputError(1, f"threads must be >= 1, got {self.threads}")
        with _core_lock:
            if self.threads is not None:
                _api.set_threads(int(self.threads))
            self.options.configure()
            _active_simulation = weakref.ref(self)

    def _ensure_active(self) -> None:
        if _active_simulation is None or _active_simulation() is not self:
            self._activate()

    @property
    def step_threads(self) -> int:
        """OpenMP threads a step of this simulation uses: those requested
        (``threads``, else the process's), but fewer for a step too small to
        share (``Options.pairs_per_thread``)."""
        with _core_lock:
            self._ensure_active()
            return int(_api.step_threads(int(self.particles.gas.sum()), max_threads()))

    def _call(self, routine, *leading, setup: bool = False) -> StepInfo:
        if self.options.relativistic:
            views = self.particles.relativistic_views()
            with _core_lock:
                self._ensure_active()
                *values, status, message = routine(*leading, *views)
            _raise_for_status(status, message, setup=setup)
            # sr_step also returns the accretion radius's count and energy.
            dt_courant, dt_force, iterations, *absorption = values
            info = StepInfo(dt_courant, dt_force, iterations)
            if absorption:
                info.absorbed, info.energy_released = int(absorption[0]), float(absorption[1])
            return info
        views = self.particles.fortran_views() + self.sinks.fortran_views()
        with _core_lock:
            self._ensure_active()
            limits, energy, iterations, status, message = routine(
                *leading, self.particles.n, self.sinks.n, *views)
        _raise_for_status(status, message, setup=setup)
        dt_gravity = float(limits[2]) if limits[2] < np.finfo(float).max else math.inf
        return StepInfo(float(limits[0]), float(limits[1]), iterations, dt_gravity,
                        float(energy))

    @property
    def dt_next(self) -> float:
        return self.info.dt

    def step(self, dt: float | None = None) -> float:
        """Advance one step (by default the step the time-step criteria allow)."""
        dt = self.dt_next if dt is None else float(dt)
        if not math.isfinite(dt):
            raise SphError(4, f"no finite time step (dt = {dt}); is everything at rest?")
        self.info = self._call(_api.sr_step if self._relativistic else _api.step, dt)
        self.time += dt
        self.steps += 1
        if self.particles.n > 0 and self.sinks.n > 0 and np.any(self.sinks.radius > 0.0):
            self._accrete()
        if self.options.accretion_radius > 0.0 and self.particles.n > 0:
            self._absorb()
        return dt

    def _absorb(self) -> None:
        """Remove the particles inside the accretion radius (general relativity),
        adding their totals to ``absorbed`` so that the run's totals still close.
        Gas left the run within the step, at its drift (``fortran/sr_step.f90``,
        absorb_after_drift): the step evaluated the others without it and left it
        S and epsilon of the half step, and the gas next to it kept its entropy
        K = P / n^Gamma, the energy that took from it (``info.energy_released``)
        counting as absorbed too.  Gas with the entropy variable and test particles
        leave after the step, and the others' rates are evaluated again without
        them (sr_rates: the gas left keeps K while its N* falls, the energy that
        takes from it counted as absorbed; the totals then close at the next kick)."""
        p, o = self.particles, self.options
        in_step = not o.test_particles and o.energy_variable != "entropy"
        inside = metric_values(p.x, o.metric, o.black_hole_mass, o.black_hole_spin,
                               o.frame_velocity)["radius"] < o.accretion_radius
        if in_step and int(inside.sum()) != self.info.absorbed:
            raise SphError(4, f"the step absorbed {self.info.absorbed} particles but "
                              f"{int(inside.sum())} lie inside the accretion radius")
        if not inside.any():
            return
        if inside.all():
            raise SphError(4, f"every particle fell inside the accretion radius by "
                              f"t = {self.time:.6g}")
        gone = _relativistic_totals(p.without(~inside))
        for name, value in gone.items():
            self.absorbed[name] = self.absorbed.get(name, 0.0) + value
        self.absorbed_indices.extend(int(i) for i in self.original_index[inside])
        self.particles = p.without(inside)
        self.original_index = self.original_index[~inside]
        if in_step:
            self.absorbed["energy"] += self.info.energy_released
            return
        views = self.particles.relativistic_views()
        with _core_lock:
            self._ensure_active()
            dt_courant, dt_force, iterations, released, status, message = _api.sr_rates(
                0 if o.test_particles else 1, *views)
        _raise_for_status(status, message)
        self.absorbed["energy"] += float(released)
        self.info = StepInfo(dt_courant, dt_force, iterations)

    def _accrete(self) -> None:
        """Accretion onto the sinks right after a step (``fortran/point_masses.f90``):
        the sinks take the particles' mass, momentum and angular momentum, and the
        accreted particles leave ``particles`` (a new object; the others keep
        their order)."""
        p, s = self.particles, self.sinks
        with _core_lock:
            self._ensure_active()
            gas = p.fortran_views()
            sinks = s.fortran_views()
            accreted, count, status, message = _api.accrete(
                p.n, s.n, gas[0], gas[1], gas[2], gas[3], gas[15], *sinks[:8])
        _raise_for_status(status, message, setup=False)
        if count == 0:
            return
        accreted = accreted[:p.n]
        joined = np.nonzero(accreted)[0]
        self.accretions.extend((int(self.original_index[a]), int(accreted[a]) - 1, self.time)
                               for a in joined)
        self.particles = p.without(accreted != 0)
        self.original_index = self.original_index[accreted == 0]

    def run(self, t_end: float, callback: Callable[["Simulation"], None] | None = None,
            stop_times: tuple[float, ...] = (), max_steps: int = 10_000_000) -> None:
        """Evolve to t_end, landing exactly on each of ``stop_times``.

        With ``Options.symmetric_steps`` each step's dt is made time-symmetric
        here (``step(dt)`` takes the dt it is given).  A run that would need
        more than ``max_steps`` steps at its first time step is refused before
        it starts (e.g. gamma = 1e19: a sound speed that makes the step
        1e-12), and one that takes more stops there."""
        self._activate()
        if t_end > self.time:
            dt = self.dt_next
            projected = self.steps + (t_end - self.time) / dt if dt > 0 else math.inf
            if not projected <= max_steps:
                raise SphError(4, f"the time step collapsed to {dt:.3g}: about "
                                  f"{projected:.3g} steps to reach t = {t_end}, more than "
                                  f"max_steps = {max_steps}")
        targets = sorted(t for t in stop_times if self.time < t < t_end) + [t_end]
        for target in targets:
            while self.time < target * (1.0 - 1e-14):
                if self.steps >= max_steps:
                    raise SphError(4, f"more than {max_steps} steps before t = {target}")
                dt = self._landing(self.dt_next, target)
                if self.options.symmetric_steps > 0:
                    dt = self._symmetric_dt(dt, target)
                self.step(dt)
                if self.time > target - 1e-12 * max(target, 1.0):
                    self.time = target
                if callback is not None:
                    callback(self)

    def _landing(self, dt: float, target: float) -> float:
        """dt, shortened to land on target (exactly, when it would stop just short)."""
        dt = min(dt, target - self.time)
        if target - (self.time + dt) < 1e-12 * max(target, 1.0):
            dt = target - self.time
        return dt

    def _symmetric_dt(self, dt: float, target: float) -> float:
        """The time-symmetric step from the first guess dt (Options.symmetric_steps):
        each iteration steps from the saved state, takes the criteria's step tau at
        the end and puts the state back; dt = (tau(start) + tau(end)) / 2, landed on
        target.  Trial steps neither accrete nor count (sphcore does the same)."""
        start = self.dt_next
        saved = [np.copy(a) for a in self._state_arrays()]
        for _ in range(self.options.symmetric_steps):
            trial = self._call(_api.sr_step if self._relativistic else _api.step, dt)
            for array, value in zip(self._state_arrays(), saved, strict=True):
                array[...] = value
            dt = self._landing(0.5 * (start + trial.dt), target)
        return dt

    def _state_arrays(self) -> list[np.ndarray]:
        """Every array a step changes: the particles' and the sinks' fields."""
        return [a for owner, kind in ((self.particles, Particles), (self.sinks, PointMasses))
                for a in (getattr(owner, f.name) for f in fields(kind))
                if isinstance(a, np.ndarray)]

    def reorder(self) -> np.ndarray:
        """Store the particles in Morton (Z-curve) order of their positions,
        for cache locality once the particles of a long run have mixed.

        Every per-particle array of ``particles`` is permuted in place (they
        stay the same array objects).  The core's results do not depend on
        the order in memory, so the run goes on with the same bits, particle
        by particle; ``original_index`` says which particle is stored where.
        Returns the permutation: stored particle i was particle ``order[i]``
        before the call."""
        p = self.particles
        order = morton_order(p.x)
        for item in fields(Particles):
            values = getattr(p, item.name)
            values[...] = values[order]
        self.original_index[...] = self.original_index[order]
        return order

    #: Parts of a derivative evaluation that :meth:`evaluate_part` runs alone.
    PARTS = {"neighbours": 1, "density": 2, "force": 3}

    def evaluate_part(self, part: str) -> int:
        """Run one part of a derivative evaluation alone, for benchmarks.

        ``"neighbours"``: both neighbour searches of a step (density search and
        pair search) for every particle; returns the number of pairs the force
        loop visits.  ``"density"``: the h-rho solve (updates h, rho, Omega,
        div v).  ``"force"``: the force loop on the current density, pressure
        and switches (updates acc, du/dt).  Standard volumes only.
        """
        if part not in self.PARTS:
            raise SphInputError(1, f"unknown part {part!r}; known: {', '.join(self.PARTS)}")
        with _core_lock:
            self._ensure_active()
            interactions, status, message = _api.evaluate_part(
                self.PARTS[part], *self.particles.fortran_views())
        _raise_for_status(status, message)
        return int(interactions)

    def conserved(self) -> dict[str, float]:
        """Totals over all particles: mass, momentum, energy, angular momentum.

        Special-relativistic runs: baryon number sum nu ("mass"), canonical
        momentum sum nu S and canonical energy sum nu epsilon."""
        p = self.particles
        if self.options.relativistic:
            totals = _relativistic_totals(p)
            for name, value in self.absorbed.items():
                totals[name] += value
            return totals
        s = self.sinks
        m = np.concatenate([p.mass, s.mass])
        x = np.concatenate([p.x, s.x])
        v = np.concatenate([p.v, s.v])
        momentum = (m[:, None] * v).sum(axis=0)
        kinetic = 0.5 * np.sum(m * np.sum(v**2, axis=1))
        thermal = np.sum(p.mass * p.u)
        potential = self.info.potential_energy if hasattr(self, "info") else 0.0
        totals = {
            "mass": float(m.sum()),
            "energy": float(kinetic + thermal + potential),
            "kinetic_energy": float(kinetic),
            "thermal_energy": float(thermal),
            "potential_energy": float(potential),
        }
        for axis, name in enumerate("xyz"[: p.ndim]):
            totals[f"momentum_{name}"] = float(momentum[axis])
        if p.ndim >= 2:
            lz = np.sum(m * (x[:, 0] * v[:, 1] - x[:, 1] * v[:, 0])) + np.sum(s.spin[:, 2])
            totals["angular_momentum_z"] = float(lz)
        if p.ndim == 3:
            lx = np.sum(m * (x[:, 1] * v[:, 2] - x[:, 2] * v[:, 1])) + np.sum(s.spin[:, 0])
            ly = np.sum(m * (x[:, 2] * v[:, 0] - x[:, 0] * v[:, 2])) + np.sum(s.spin[:, 1])
            totals["angular_momentum_x"] = float(lx)
            totals["angular_momentum_y"] = float(ly)
        return totals


def relativistic(options: Options) -> str:
    """The physics a relativistic problem runs with: the options' own when they
    are special- or general-relativistic (the SR tests on the GR core with the
    Minkowski metric), special-relativistic otherwise."""
    return options.physics if options.relativistic else "special-relativistic"


def _relativistic_totals(p: Particles) -> dict[str, float]:
    """sum nu, sum nu epsilon, sum nu S and (3D) sum nu (x S_y - y S_x): the
    conserved totals of SR, and of GR on a static (axisymmetric) metric, where
    sum nu S is not conserved but its z angular momentum is."""
    totals = {"mass": float(p.mass.sum()), "energy": float(np.sum(p.mass * p.energy))}
    momentum = (p.mass[:, None] * p.momentum).sum(axis=0)
    for axis, name in enumerate("xyz"[: p.ndim]):
        totals[f"momentum_{name}"] = float(momentum[axis])
    if p.ndim == 3:
        totals["angular_momentum_z"] = float(np.sum(
            p.mass * (p.x[:, 0] * p.momentum[:, 1] - p.x[:, 1] * p.momentum[:, 0])))
    return totals


def _points(x, name: str = "x") -> np.ndarray:
    x = np.array(x, dtype=np.float64, ndmin=2)
    if x.shape[1] != 3:
        raise SphInputError(1, f"{name} must have shape (n, 3), got {x.shape}")
    return x


def metric_values(x, metric: str, mass: float = 1.0, spin: float = 0.0,
                  frame_velocity=(0.0, 0.0, 0.0)) -> dict[str, np.ndarray]:
    """The background metric at points ``x`` (n, 3) (``fortran/metric.f90``):
    ``g`` and ``g_inverse`` (n, 4, 4) with index 0 = t, ``sqrt_minus_g`` (n,),
    ``dg`` (n, 3, 4, 4) = d g_mu_nu / d x^i, and the spheroidal ``radius`` (n,)."""
    x = _points(x)
    n = x.shape[0]
    g, g_inverse, sqrt_minus_g, dg, radius, status, message = _api.gr_metric(
        _choice("metric", metric, METRICS), float(mass), float(spin), _frame(frame_velocity),
        np.asfortranarray(x.T))
    _raise_for_status(status, message)
    return {"g": np.moveaxis(g, 2, 0), "g_inverse": np.moveaxis(g_inverse, 2, 0),
            "sqrt_minus_g": sqrt_minus_g, "dg": np.transpose(dg, (3, 2, 0, 1)),
            "radius": radius} if n else {}


def _frame(frame_velocity) -> np.ndarray:
    velocity = np.asarray(frame_velocity, dtype=np.float64)
    if velocity.shape != (3,):
        raise SphInputError(1, f"frame_velocity needs three entries, got {frame_velocity!r}")
    return velocity


def gr_conserved(x, v, u, density, gamma: float, metric: str, mass: float = 1.0,
                 spin: float = 0.0, frame_velocity=(0.0, 0.0, 0.0)):
    """S_i (n, 3), epsilon and Theta from coordinate velocities v (n, 3), u and N*
    at positions x (``fortran/gr_primitives.f90``)."""
    x, v = _points(x), _points(v, "v")
    n = x.shape[0]
    momentum, energy, theta, status, message = _api.gr_conserved_values(
        _choice("metric", metric, METRICS), float(mass), float(spin), _frame(frame_velocity),
        float(gamma),
        np.asfortranarray(x.T), np.asfortranarray(v.T), _scalar_array(u, n, "u"),
        _scalar_array(density, n, "density"))
    _raise_for_status(status, message, setup=False)
    return np.ascontiguousarray(momentum.T), energy, theta


def gr_primitives(x, momentum, energy, density, gamma: float, metric: str, mass: float = 1.0,
                  spin: float = 0.0, pressure_guess=None, frame_velocity=(0.0, 0.0, 0.0)):
    """(v, u, P, Theta, iterations) from S_i, epsilon and N* at positions x."""
    x, momentum = _points(x), _points(momentum, "momentum")
    n = x.shape[0]
    v = np.zeros((3, n), order="F")
    u = np.zeros(n)
    pressure = (np.zeros(n) if pressure_guess is None
                else _scalar_array(pressure_guess, n, "pressure_guess"))
    theta = np.ones(n)
    iterations, status, message = _api.gr_primitives(
        _choice("metric", metric, METRICS), float(mass), float(spin), _frame(frame_velocity),
        float(gamma),
        np.asfortranarray(x.T), np.asfortranarray(momentum.T), _scalar_array(energy, n, "energy"),
        _scalar_array(density, n, "density"), v, u, pressure, theta)
    _raise_for_status(status, message, setup=False)
    return np.ascontiguousarray(v.T), u, pressure, theta, iterations


def gr_primitives_at_entropy(x, momentum, entropy, density, gamma: float, metric: str,
                             mass: float = 1.0, spin: float = 0.0, theta_guess=None,
                             frame_velocity=(0.0, 0.0, 0.0)):
    """(v, u, P, Theta, epsilon) from S_i, the entropy K = P / n^Gamma and N* at
    positions x (``fortran/gr_primitives.f90``, gr_recover_entropy: the state the
    accretion boundary gives the gas it leaves behind)."""
    x, momentum = _points(x), _points(momentum, "momentum")
    n = x.shape[0]
    v = np.zeros((3, n), order="F")
    u, pressure, energy = np.zeros(n), np.zeros(n), np.zeros(n)
    theta = (np.ones(n) if theta_guess is None
             else _scalar_array(theta_guess, n, "theta_guess"))
    status, message = _api.gr_primitives_at_entropy(
        _choice("metric", metric, METRICS), float(mass), float(spin), _frame(frame_velocity),
        float(gamma), np.asfortranarray(x.T), np.asfortranarray(momentum.T),
        _scalar_array(entropy, n, "entropy"), _scalar_array(density, n, "density"), v, u,
        pressure, theta, energy)
    _raise_for_status(status, message, setup=False)
    return np.ascontiguousarray(v.T), u, pressure, theta, energy


def kernel_values(kernel: str, ndim: int, r, h: float):
    """W, dW/dr and dW/dh of a kernel (thin wrapper for tests and plots)."""
    r = np.ascontiguousarray(r, dtype=np.float64)
    w, dwdr, dwdh, status, message = _api.kernel_values(
        _choice("kernel", kernel, KERNELS), ndim, r, float(h))
    _raise_for_status(status, message)
    return w, dwdr, dwdh


def gradient_estimate(options: Options, x, h, volume, field, method: str = "kernel"):
    """Gradient of ``field`` at fixed smoothing lengths ``h`` and particle
    volumes ``volume``, by the kernel or the matrix estimate, with the kernel
    and boundaries of ``options`` (see ``fortran/gradients.f90``)."""
    options.configure()
    n = np.shape(x)[0]
    x = _vector_array(x, n, options.ndim, "x")
    h = _scalar_array(h, n, "h")
    volume = _scalar_array(volume, n, "volume")
    field = _scalar_array(field, n, "field")
    gradient, status, message = _api.gradient_estimate(
        x.T, h, volume, field, _choice("gradient", method, GRADIENTS))
    _raise_for_status(status, message)
    return np.ascontiguousarray(gradient.T)


def sr_primitives(momentum, energy, density, gamma: float, pressure_guess=None):
    """Recover (v, u, P, Lorentz factor, iterations) from the canonical momentum
    S (n, ndim), canonical energy epsilon (n,) and computing-frame density N
    (n,) of an ideal gas (see ``fortran/sr_primitives.f90``); raises
    :class:`SphError` naming the first particle that has no physical state."""
    momentum = np.array(momentum, dtype=np.float64, order="C", copy=True)
    if momentum.ndim == 1:
        momentum = momentum.reshape(-1, 1)
    n, ndim = momentum.shape
    energy = _scalar_array(energy, n, "energy")
    density = _scalar_array(density, n, "density")
    v = np.zeros((n, ndim))
    u = np.zeros(n)
    pressure = (np.zeros(n) if pressure_guess is None
                else _scalar_array(pressure_guess, n, "pressure_guess"))
    lorentz = np.ones(n)
    iterations, status, message = _api.sr_primitives(
        float(gamma), momentum.T, energy, density, v.T, u, pressure, lorentz)
    _raise_for_status(status, message, setup=False)
    return v, u, pressure, lorentz, iterations


def morton_order(x) -> np.ndarray:
    """The permutation that sorts the positions ``x`` (n, ndim) along the
    Z-curve: the core's Morton order (``fortran/ordering.f90``, also sphcore's
    ``reorder_every``), stable for equal keys.  Rows of positions quantised
    over their bounding box to 2^52, 2^31 or 2^21 cells per axis in 1, 2 or
    3 dimensions, the bits interleaved with the first axis lowest."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or not 1 <= x.shape[1] <= 3:
        raise ValueError(f"positions must be (n, ndim) with ndim 1-3, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("positions must be finite to be ordered")
    return _api.morton_order(np.ascontiguousarray(x).T).astype(np.intp) - 1


def softened_kernel(kernel: str, q):
    """phi~(q) and phi~'(q) of the kernel-softened potential of a unit mass
    (``fortran/softening.f90``): phi(r, h) = phi~(r/h) / h, d phi/dr = phi~'(r/h) / h^2
    (G = 1; -1/q and 1/q^2 beyond the support)."""
    q = np.ascontiguousarray(q, dtype=np.float64)
    potential, force, status, message = _api.softened_kernel(
        _choice("kernel", kernel, KERNELS), q)
    _raise_for_status(status, message)
    return potential, force


@dataclass
class GravityField:
    """Result of :func:`gravity_field`."""

    acc: np.ndarray
    potential: np.ndarray
    nodes: int
    leaves: int
    multipole_interactions: int
    particle_interactions: int


def gravity_field(x, mass, softening, zeta_over_omega=None, kernel: str = "M4",
                  opening_angle: float = 0.5, gravitational_constant: float = 1.0,
                  wanted=None) -> GravityField:
    """Self-gravity of 3D particles by the core's tree alone (tests, benchmarks):
    acceleration and potential per unit mass, with kernel softening lengths
    ``softening`` and the zeta/Omega terms of Price & Monaghan (2007).  With
    ``wanted`` (booleans), only those particles get their field (the others
    zero), as an MPI rank of sphcore evaluates its own."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise SphInputError(1, f"gravity_field needs positions of shape (n, 3), got {x.shape}")
    n = x.shape[0]
    mass = _scalar_array(mass, n, "mass")
    softening = _scalar_array(softening, n, "softening")
    zeta = np.zeros(n) if zeta_over_omega is None else _scalar_array(
        zeta_over_omega, n, "zeta_over_omega")
    flags = np.ones(n, dtype=np.int32)
    if wanted is not None:
        wanted = np.asarray(wanted)
        if wanted.shape != (n,) or wanted.dtype != bool:
            raise SphInputError(1, f"wanted must be {n} booleans, got {wanted.dtype} of shape "
                                   f"{wanted.shape}")
        flags = wanted.astype(np.int32)
    acc, potential, counts, status, message = _api.gravity_field(
        x.T, mass, softening, zeta, flags, _choice("kernel", kernel, KERNELS),
        float(gravitational_constant), float(opening_angle))
    _raise_for_status(status, message)
    return GravityField(np.ascontiguousarray(acc.T), potential, int(counts[0]), int(counts[1]),
                        int(counts[2]), int(counts[3]))


def exact_sum(values, parts: int = 1) -> float:
    """The core's exact, order-independent sum of ``values`` (the totals
    sphcore sums over MPI ranks), taken in ``parts`` parts then merged."""
    values = np.ascontiguousarray(values, dtype=np.float64)
    if values.ndim != 1 or not np.all(np.isfinite(values)):
        raise SphInputError(1, "exact_sum needs a 1-D array of finite values")
    return float(_api.exact_total(values, int(parts)))


def set_threads(threads: int) -> None:
    """Number of OpenMP threads of the core for the rest of the process."""
    if int(threads) < 1:
        raise SphInputError(1, f"threads must be >= 1, got {threads}")
    _api.set_threads(int(threads))


def max_threads() -> int:
    return int(_api.max_threads())
