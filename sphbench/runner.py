"""Run one case: setup -> core -> analysis -> gates, with files on disk."""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from sphbench.cases import Case
from sphbench.core import Simulation, max_threads, set_threads
from sphbench.ics.budget import ParticleBudgetError
from sphbench.problems import family
from sphbench.snapshot import write_snapshot


def write_json_atomic(path: Path, data: dict) -> None:
    """Write JSON under a temporary name and rename it into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.tmp{os.getpid()}")
    temporary.write_text(json.dumps(data, indent=2, sort_keys=True, default=_jsonable))
    os.replace(temporary, path)


def _jsonable(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"cannot serialise {type(value).__name__}")


def conservation_errors(initial: dict, final: dict, gravitating: bool = False,
                         external: bool = False) -> dict:
    """Changes of the totals: energy relative to |E0|, momentum relative to
    sqrt(2 M |E0|).  With gravity |E0| may be near zero for a bound system, so
    the scale is the larger of |E0| and |W0| (the potential energy), and the
    mass (accretion moves it to sinks) and the angular momentum (relative to
    the largest |L0| component, or the momentum scale when that is zero) are
    recorded too.  An external potential or a curved metric exerts a net
    force: then momentum is not conserved and not recorded (angular momentum
    about its centre, the origin in the catalogue, is, and so is the mass,
    which an accretion radius moves to ``Simulation.absorbed``)."""
    scale = abs(initial["energy"])
    if gravitating:
        scale = max(scale, abs(initial["potential_energy"]))
    scale = max(scale, 1e-300)
    errors = {"energy_relative": (final["energy"] - initial["energy"]) / scale}
    momentum_scale = max(np.sqrt(2.0 * initial["mass"] * scale), 1e-300)
    for key in final:
        if key.startswith("momentum_") and not external:
            errors[key] = (final[key] - initial[key]) / momentum_scale
    if gravitating or external:
        errors["mass_relative"] = (final["mass"] - initial["mass"]) / initial["mass"]
        angular = [k for k in initial if k.startswith("angular_momentum_")]
        angular_scale = max([abs(initial[k]) for k in angular] + [momentum_scale])
        for key in angular:
            errors[key] = (final[key] - initial[key]) / angular_scale
    return errors


def gravitating(options, sinks) -> bool:
    """Whether a run has gravity beyond a uniform field (self-gravity, an
    external potential or point masses)."""
    return (options.self_gravity != "none" or options.external_potential != "none"
            or (sinks is not None and sinks.n > 0))


def external_field(options) -> bool:
    """Whether a field that is not the particles' own acts on them (an external
    potential, or a curved metric), so that linear momentum is not conserved."""
    return (options.external_potential != "none"
            or (options.general_relativistic and options.metric in ("schwarzschild", "kerr")))


def gate_results(case: Case, dim: int, metrics: dict, conservation: dict) -> list[dict]:
    """The case's gates in ``dim`` applied to ``metrics`` (a gate on
    "conservation_<name>" bounds |the change of that total|); a metric that
    is missing or not finite fails its gate."""
    gates = []
    for gate in case.gates(dim):
        value = metrics.get(gate.metric)
        if value is None and gate.metric.startswith("conservation_"):
            change = conservation.get(gate.metric.removeprefix("conservation_"))
            value = None if change is None else abs(change)
        passed = value is not None and bool(np.isfinite(value)) and value <= gate.threshold
        gates.append({"metric": gate.metric, "value": value, "threshold": gate.threshold,
                      "passed": passed})
    return gates


def setup_problem(module, params: dict, options, resolution: int):
    """A family's set-up: (particles, options, sinks); a family whose problem
    has point masses returns them as a third item (else there are none)."""
    try:
        made = module.setup(params, options, resolution)
    except ParticleBudgetError as error:
        raise error.with_resolution(resolution, options.ndim) from None
    if len(made) == 3:
        return made
    particles, options = made
    return particles, options, None


def recorded_parameters(case: Case, params: dict, dim: int, resolution: int) -> dict:
    """The parameters a run records in its result and snapshots: the case's
    parameters with the overrides applied, and what ran (case, dim, resolution)."""
    record = dict(params)
    record.update(case=case.name, dim=dim, resolution=resolution)
    return record


def run_case(case: Case, dim: int, resolution: int | None = None, threads: int | None = None,
             overrides: dict | None = None, out_dir: str | os.PathLike | None = None,
             snapshot_times: tuple[float, ...] = (),
             progress: Callable[[float], None] | None = None) -> dict:
    """Set up, evolve to t_end, analyse and gate one case; returns the result.

    ``progress(fraction)`` is called after every step with sim.time / t_end."""
    params = case.with_overrides(overrides or {}, dim)
    resolution = case.default_resolution(dim) if resolution is None else int(resolution)
    module = family(case.family)
    options = case.options(params, dim)
    t_end = params["t_end"]
    if not (isinstance(t_end, (int, float)) and not isinstance(t_end, bool)
            and np.isfinite(t_end) and t_end >= 0):
        raise ValueError(f"t_end must be a finite, non-negative number (0: analyse the "
                         f"initial state), got {t_end!r}")
    t_end = float(t_end)
    # The set-up (a relaxation, a glass) runs on the threads the run is given:
    # `converge --jobs 2` gives each worker one.
    previous = max_threads()
    if threads is not None:
        set_threads(threads)
    try:
        particles, options, sinks = setup_problem(module, params, options, resolution)
    finally:
        set_threads(previous)

    out = Path(out_dir) if out_dir is not None else None
    record = recorded_parameters(case, params, dim, resolution)
    box = tuple(float(hi - lo) for lo, hi in zip(options.lower, options.upper, strict=True))

    sim = Simulation(particles, options, threads=threads, sinks=sinks)
    written = []
    # A family with a `monitor` records a time series (one entry per step),
    # which its `analyze` receives; e.g. the growth of an instability.  One
    # with `make_monitor(params)` gets a monitor of its own state, which
    # records an entry only when it returns one (e.g. at each periapsis).
    monitor = getattr(module, "monitor", None)
    if hasattr(module, "make_monitor"):
        own = module.make_monitor(params)
        monitor = lambda s, _params: own(s)   # noqa: E731
    history = []

    def observe(s: Simulation) -> None:
        entry = monitor(s, params)
        if entry is not None:
            history.append(dict(t=s.time, **entry))

    if monitor:
        observe(sim)

    def snapshot(s: Simulation) -> None:
        if progress is not None and t_end > 0:
            progress(min(s.time / t_end, 1.0))
        if monitor:
            observe(s)
        if out is not None and any(abs(s.time - t) < 1e-12 for t in snapshot_times):
            path = out / f"snapshot_{len(written):04d}.h5"
            written.append(str(write_snapshot(path, s.particles, s.time, record, box,
                                              relativistic=options.relativistic,
                                              sinks=s.sinks, lower=options.lower,
                                              boundary=options.boundary)))

    start = time.perf_counter()
    sim.run(t_end, callback=snapshot, stop_times=tuple(snapshot_times))
    wall = time.perf_counter() - start

    metrics = module.analyze(sim, params, history) if monitor else module.analyze(sim, params)
    # Gates hold for the case as catalogued: its default resolution and
    # parameters; a run with overrides is measured but not gated.
    gated = resolution == case.default_resolution(dim) and not overrides
    conservation = conservation_errors(sim.initial, sim.conserved(), gravitating(options, sinks),
                                        external_field(options))
    gates = gate_results(case, dim, metrics, conservation) if gated else []
    n_gas = int(particles.gas.sum())
    result = {
        "case": case.name,
        "family": case.family,
        "dim": dim,
        "resolution": resolution,
        "n_particles": int(particles.n),
        "n_gas": n_gas,
        "steps": sim.steps,
        "t_end": sim.time,
        "wall_time_s": wall,
        "particle_updates_per_s": n_gas * sim.steps / wall if wall > 0 else None,
        "threads": threads if threads is not None else max_threads(),
        "metrics": metrics,
        "conservation": conservation,
        "history": history,
        "gated": gated,
        "gates": gates,
        "passed": all(g["passed"] for g in gates),
        "parameters": record,
        "machine": platform.node(),
    }
    if out is not None:
        final = out / "snapshot_final.h5"
        written.append(str(write_snapshot(final, sim.particles, sim.time, record, box,
                                          relativistic=options.relativistic,
                                          sinks=sim.sinks, lower=options.lower,
                                          boundary=options.boundary)))
        result["snapshots"] = written
        write_json_atomic(out / "result.json", result)
    result["simulation"] = sim
    return result
