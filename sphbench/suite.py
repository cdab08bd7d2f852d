"""Run a tier of the catalogue: every case and dimension, each recorded as
passed, xfailed (only gates the scheme is known to miss), failed (a gate
missed) or error (the run raised, or its process died, with the reason).
The suite always goes on to the next case.

Tiers.  ``quick``: each (case, dim) at its default resolution against its L1
gates.  ``nightly``: the quick run, the cases marked ``tier = "nightly"`` (long
runs), and, where a case declares at least two resolutions and order gates,
the convergence study against its minimum orders.

Executors.  Locally every work unit runs in a fresh (spawned) process, at
most ``jobs`` at a time, so that a crash of the core (a signal, a Fortran
``stop``) ends that unit only and is recorded as its error.  With a
scheduler address the units go to a Dask distributed cluster instead.
"""

from __future__ import annotations

import multiprocessing
import os
import platform
import queue as queue_module
import signal
import time
import traceback
from dataclasses import dataclass

import numpy as np

from sphbench.cases import catalogue, load_case
from sphbench.history import IN_PROCESS_CODE, case_key
from sphbench.problems import family
from sphbench.processes import end_with_parent

TIERS = ("quick", "nightly")
STATUSES = ("passed", "xfailed", "failed", "error")
#: Minimum interval between two progress messages of one worker, in seconds.
PROGRESS_INTERVAL_S = 0.25
#: How long to wait for a Dask scheduler to answer.
SCHEDULER_TIMEOUT = "15s"
#: How long the local executor blocks waiting for a message, in seconds.
POLL_INTERVAL_S = 0.2


@dataclass(frozen=True)
class WorkUnit:
    """One (case, dimension) of a tier."""

    case: str
    case_path: str
    dim: int
    tier: str = "quick"
    threads: int | None = None
    code: str | None = None
    """Run by this code's adapter (sphbench.codes) instead of the Python core."""
    code_path: str | None = None
    ranks: int | None = None
    """MPI ranks of a sphcore run (``mpirun -np ranks``); None: sphcore alone."""

    @property
    def code_name(self) -> str:
        return self.code or IN_PROCESS_CODE

    @property
    def key(self) -> str:
        return case_key(self.case, self.dim, self.code)


def work_units(tier: str = "quick", threads: int | None = None, cases=None,
               codes=None, code_paths: dict | None = None,
               ranks: int | None = None) -> list[WorkUnit]:
    """The (case, dim) pairs of ``tier`` for each of ``codes`` (default: the
    core in-process, ``sphbench``); ``cases`` defaults to the whole
    catalogue, of which the quick tier leaves out the nightly-only cases.
    For a code run by an adapter (``code_paths``: its executable, by code
    name), the (case, dim) pairs the adapter cannot run are left out.
    ``ranks``: sphcore's runs go over this many MPI ranks."""
    if tier not in TIERS:
        raise ValueError(f"unknown tier {tier!r}; known: {', '.join(TIERS)}")
    cases = catalogue() if cases is None else cases
    codes = [IN_PROCESS_CODE] if not codes else list(dict.fromkeys(codes))
    code_paths = code_paths or {}
    units = []
    for code in codes:
        if code == IN_PROCESS_CODE:
            supported, code, path = (lambda case, dim: True), None, None
        else:
            from sphbench.codes import adapter
            module = adapter(code)
            path = code_paths.get(code)

            def supported(case, dim, module=module):
                return module.unsupported(case, dim) is None
        units += [WorkUnit(case.name, str(case.path), dim, tier, threads, code, path,
                           ranks if code == "sphcore" else None)
                  for case in cases if tier == "nightly" or case.tier == "quick"
                  for dim in sorted(case.dims) if supported(case, dim)]
    # Catalogue order, the codes of one case side by side.
    order = {(case.name, dim): i for i, case in enumerate(cases) for dim in sorted(case.dims)}
    return sorted(units, key=lambda u: order[(u.case, u.dim)])


def _history_arrays(history: list[dict]) -> dict[str, np.ndarray]:
    """A family's per-step time series as one array per quantity: the
    quantities that are a number in every entry (a family may record other
    things there too, e.g. the geodesic orbits' events, which are no series)."""
    def number(value) -> bool:
        return isinstance(value, (int, float, np.number)) and not isinstance(value, bool)

    if not history:
        return {}
    keys = [key for key in history[0] if all(number(h.get(key)) for h in history)]
    return {key: np.array([h[key] for h in history], dtype=np.float64) for key in keys}


def _classify(gate_checks: list[dict], order_checks: list[dict]) -> str:
    missed = [c for c in gate_checks + order_checks if not c["passed"]]
    if any(not c["xfail"] for c in missed):
        return "failed"
    return "xfailed" if missed else "passed"


def run_unit(unit: WorkUnit, report=None) -> dict:
    """Run one work unit; never raises. ``report(fraction)`` follows its progress."""
    from sphbench.convergence import converge
    from sphbench.runner import run_case

    entry = {"case": unit.case, "dim": unit.dim, "code": unit.code_name, "tier": unit.tier,
             "pid": os.getpid(), "host": platform.node()}
    start = time.perf_counter()
    try:
        case = load_case(unit.case_path)
        entry.update(family=case.family, description=case.description)
        study_wanted = (unit.tier == "nightly" and len(case.resolutions(unit.dim)) >= 2
                        and bool(case.order_gates(unit.dim)))
        share = 0.2 if study_wanted else 1.0

        def quick_progress(fraction):
            if report is not None:
                report(share * fraction)

        if unit.code:
            from sphbench.codes import run_with_code
            # The code's own run is scored; convergence studies stay with the core.
            study_wanted = False
            result = run_with_code(case, unit.dim, unit.code, threads=unit.threads,
                                   executable=unit.code_path, keep_state=True,
                                   ranks=unit.ranks)
            entry["code_version"] = result["code_version"]
            if unit.ranks is not None:
                entry["ranks"] = unit.ranks
        else:
            result = run_case(case, unit.dim, threads=unit.threads, progress=quick_progress)
        sim = result.pop("simulation")
        xfail = {g.metric: g.xfail for g in case.gates(unit.dim)}
        gate_checks = [dict(g, xfail=xfail.get(g["metric"], "")) for g in result["gates"]]
        module = family(case.family)
        profiles = module.profiles(sim, case.parameters) if hasattr(module, "profiles") else {}
        entry.update(
            resolution=result["resolution"], n_gas=result["n_gas"],
            n_particles=result["n_particles"], steps=result["steps"],
            wall_time_s=result["wall_time_s"],
            particle_updates_per_s=result["particle_updates_per_s"],
            threads=result["threads"], metrics=result["metrics"], gates=gate_checks,
            conservation=result["conservation"], parameters=result["parameters"],
            profiles={k: np.asarray(v, dtype=np.float64) for k, v in profiles.items()},
            time_series=_history_arrays(result.get("history", [])),
            final_state={"particles": sim.particles, "sinks": sim.sinks, "time": sim.time,
                         "parameters": result["parameters"],
                         "box": tuple(float(hi - lo) for lo, hi in
                                      zip(sim.options.lower, sim.options.upper, strict=True)),
                         "lower": sim.options.lower, "boundary": sim.options.boundary},
        )
        order_checks = []
        if study_wanted:
            def study_progress(fraction):
                if report is not None:
                    report(share + (1.0 - share) * fraction)

            study = converge(case, unit.dim, threads=unit.threads, progress=study_progress)
            order_checks = study["order_gates"]
            entry["convergence"] = {
                "runs": [{k: run[k] for k in ("resolution", "metrics", "wall_time_s", "n_gas",
                                              "steps", "error") if k in run}
                         for run in study["runs"]],
                "fits": study["fits"], "order_gates": order_checks,
                "theory": {g.metric: g.theory for g in case.order_gates(unit.dim)},
            }
            failed_runs = [r for r in study["runs"] if "error" in r]
            if failed_runs:
                entry.update(status="error", reason="; ".join(
                    f"convergence run at resolution {r['resolution']}: {r['error']}"
                    for r in failed_runs))
        entry.setdefault("status", _classify(gate_checks, order_checks))
        if entry["status"] in ("failed", "xfailed"):
            entry["reason"] = "; ".join(
                (f"{c['metric']} = {c['value']:.4e} > {c['threshold']:.4e}" if "threshold" in c
                 else f"order of {c['metric']} = {c['order']:.2f} < {c['minimum']}")
                + (f" (known: {c['xfail']})" if c["xfail"] else "")
                for c in gate_checks + order_checks if not c["passed"])
    except Exception as error:  # recorded, never fatal to the suite
        entry.update(status="error", reason=f"{type(error).__name__}: {error}",
                     traceback=traceback.format_exc(limit=3))
    entry["unit_wall_time_s"] = time.perf_counter() - start
    entry.setdefault("wall_time_s", entry["unit_wall_time_s"])
    return entry


def public_entry(entry: dict) -> dict:
    """An entry without its arrays (for JSON summaries and terminal output)."""
    return {k: v for k, v in entry.items() if k not in ("profiles", "time_series", "final_state")}


# --- executors -----------------------------------------------------------------


def _worker(unit: WorkUnit, messages, parent_pid: int) -> None:
    """Body of a spawned worker process: progress and the entry go to ``messages``."""
    end_with_parent(parent_pid)
    last = [0.0]

    def report(fraction):
        now = time.monotonic()
        if now - last[0] >= PROGRESS_INTERVAL_S:
            last[0] = now
            messages.put(("progress", unit.key, fraction))

    messages.put(("started", unit.key, 0.0))
    messages.put(("done", unit.key, run_unit(unit, report)))


def _died(unit: WorkUnit, exitcode: int | None) -> dict:
    if exitcode is not None and exitcode < 0:
        try:
            cause = f"killed by signal {signal.Signals(-exitcode).name}"
        except ValueError:
            cause = f"killed by signal {-exitcode}"
    else:
        cause = f"exit status {exitcode}"
    return {"case": unit.case, "dim": unit.dim, "code": unit.code_name, "tier": unit.tier,
            "status": "error", "reason": f"worker process died ({cause}) before reporting a result",
            "wall_time_s": 0.0}


def _run_local(units: list[WorkUnit], jobs: int, observer) -> dict[str, dict]:
    context = multiprocessing.get_context("spawn")
    messages = context.Queue()
    pending = list(units)
    running: dict[str, tuple[WorkUnit, multiprocessing.Process]] = {}
    results: dict[str, dict] = {}

    def handle(message):
        kind, key, payload = message
        if kind == "started":
            observer.started(key)
        elif kind == "progress":
            observer.advanced(key, payload)
        elif kind == "done" and key in running:
            results[key] = payload
            observer.finished(payload)

    try:
        while pending or running:
            while pending and len(running) < jobs:
                unit = pending.pop(0)
                process = context.Process(target=_worker, args=(unit, messages, os.getpid()),
                                          daemon=True)
                process.start()
                running[unit.key] = (unit, process)
            try:
                handle(messages.get(timeout=POLL_INTERVAL_S))
            except queue_module.Empty:
                pass
            for key, (unit, process) in list(running.items()):
                if key in results:
                    process.join()
                    del running[key]
                elif not process.is_alive():
                    # Drain what it may have sent just before it exited.
                    while True:
                        try:
                            handle(messages.get(timeout=POLL_INTERVAL_S))
                        except queue_module.Empty:
                            break
                    if key not in results:
                        results[key] = _died(unit, process.exitcode)
                        observer.finished(results[key])
                    process.join()
                    del running[key]
    finally:
        for _, process in running.values():
            process.kill()
            process.join()
    return results


def _run_dask(units: list[WorkUnit], address: str, observer) -> dict[str, dict]:
    from distributed import Client, as_completed

    results: dict[str, dict] = {}
    try:
        client = Client(address, timeout=SCHEDULER_TIMEOUT)
    except (OSError, TimeoutError) as error:
        raise ValueError(f"cannot reach the Dask scheduler at {address!r}: {error}") from None
    with client:
        futures = {client.submit(run_unit, unit, key=f"sphbench-{unit.key}-{time.time_ns()}",
                                 pure=False): unit for unit in units}
        # The cluster reports no per-step progress: only the suite bar moves.
        for future in as_completed(futures):
            unit = futures[future]
            try:
                entry = future.result()
            except Exception as error:  # e.g. KilledWorker after repeated crashes
                entry = {"case": unit.case, "dim": unit.dim, "code": unit.code_name,
                         "tier": unit.tier,
                         "status": "error", "wall_time_s": 0.0,
                         "reason": f"dask task failed: {type(error).__name__}: {error}"}
            results[unit.key] = entry
            observer.finished(entry)
    return results


class SilentObserver:
    """Progress observer that ignores everything."""

    def started(self, key: str) -> None:
        pass

    def advanced(self, key: str, fraction: float) -> None:
        pass

    def finished(self, entry: dict) -> None:
        pass


def run_suite(tier: str = "quick", jobs: int = 1, scheduler: str | None = None,
              observer=None, units: list[WorkUnit] | None = None,
              on_entry=None) -> list[dict]:
    """Run ``units`` (default: the whole catalogue in ``tier``); returns the
    entries in catalogue order.  ``observer`` gets started/advanced/finished
    calls; ``on_entry(entry)`` runs in this process for each finished entry
    (e.g. to store it) before the next one is awaited."""
    if jobs < 1:
        raise ValueError(f"--jobs must be at least 1, got {jobs}")
    if units is None:
        units = work_units(tier, threads=1 if (jobs > 1 or scheduler) else None)
    observer = observer or SilentObserver()

    class Relay:
        started = staticmethod(observer.started)
        advanced = staticmethod(observer.advanced)

        @staticmethod
        def finished(entry):
            if on_entry is not None:
                on_entry(entry)
            observer.finished(entry)

    if scheduler:
        results = _run_dask(units, scheduler, Relay)
    else:
        results = _run_local(units, jobs, Relay)
    return [results[unit.key] for unit in units]


def status_counts(entries: list[dict]) -> dict[str, int]:
    return {s: sum(e["status"] == s for e in entries) for s in STATUSES}


def summary_markdown(entries: list[dict]) -> str:
    lines = ["| case | dim | code | status | N_gas | steps | wall s | gates |",
             "|---|---|---|---|---|---|---|---|"]
    for e in entries:
        if e["status"] == "error":
            gates = e["reason"].replace("|", "/")
        else:
            gates = ", ".join(f"{g['metric']} {g['value']:.3e} <= {g['threshold']:.3e}"
                              f"{'' if g['passed'] else ' MISSED'}" for g in e["gates"])
        lines.append(f"| {e['case']} | {e['dim']} | {e.get('code', IN_PROCESS_CODE)} | "
                     f"{e['status']} | {e.get('n_gas', '')} | "
                     f"{e.get('steps', '')} | {e['wall_time_s']:.1f} | {gates} |")
    return "\n".join(lines) + "\n"
