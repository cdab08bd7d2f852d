"""The scheme comparison matrix (seed lecture: "best / best but std. gradient /
best but std. volume / worst = std. approach"): every named scheme on the
catalogue cases that probe accuracy, at the cases' resolutions, with the
metrics, fitted orders and side-by-side figures.

    sphbench schemes --out reports/schemes            # all cases, all resolutions
    sphbench schemes --tier quick --cases gresho sod  # default resolutions only

Every run is one process with one thread; a failed run is recorded with its
reason and the matrix goes on.  Each run's result.json is written as it
finishes, so ``--reuse`` picks up an interrupted matrix where it stopped; a
run whose recorded parameters differ from what the case and scheme give now
(a scheme redefined since) is run again, not reused.  The check covers the
parameters, not the version of the core.  Results: ``matrix.json``,
``matrix.md`` and PNG figures in the output folder, runs (result.json, final
snapshot) under ``runs/``.
"""

from __future__ import annotations

import json
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from sphbench.cases import load_case
from sphbench.metrics import fit_convergence
from sphbench.processes import end_with_parent, worker_context
from sphbench.schemes import SCHEMES

#: (case, dimension, metrics shown) of the matrix.
MATRIX_CASES: list[tuple[str, int, tuple[str, ...]]] = [
    ("gresho", 2, ("l1_vphi", "l1_vphi_binned")),
    ("sod", 1, ("l1_rho", "l1_v", "l1_P")),
    ("sod", 2, ("l1_rho", "l1_v", "l1_P")),
    ("sine_advection", 1, ("l1_rho",)),
    ("sine_advection", 2, ("l1_rho",)),
    ("kh_triggered", 2, ("growth_rate", "growth_deficit")),
    ("kh_untriggered", 2, ("amplitude_max",)),
    ("square_careful", 2, ("pressure_noise", "dense_outside_fraction")),
    ("square_careless", 2, ("pressure_noise", "dense_outside_fraction")),
    ("rayleigh_taylor", 2, ("growth_rate", "growth_deficit", "amplitude_end",
                            "mixing_height")),
    ("kh_untriggered_glass", 2, ("amplitude_max", "amplitude_end")),
    # Unequal masses, so that the volume element matters (every other case
    # has equal-mass particles, where X = P^k hardly differs from m/rho).
    ("contact_unequal_mass", 2, ("pressure_blip_initial", "pressure_blip_max", "l1_P",
                                 "v_rms", "dense_outside_fraction")),
    # The seed lecture's blast wave on a dense bubble: differences from the mesh reference.
    ("shock_bubble", 2, ("velocity_error", "compression_difference", "pole_velocity_ratio")),
]

#: Cases the issue asks for that the catalogue does not yet hold validated.
NOT_YET: dict[str, str] = {}


def _run_one(case_name: str, dim: int, scheme: str, resolution: int, run_dir: str) -> dict:
    from sphbench.runner import run_case
    entry = {"case": case_name, "dim": dim, "scheme": scheme, "resolution": resolution}
    start = time.perf_counter()
    try:
        case = load_case(case_name)
        result = run_case(case, dim, resolution=resolution, threads=1,
                          overrides={"scheme": scheme}, out_dir=run_dir)
        result.pop("simulation")
        entry.update(metrics=result["metrics"], n_gas=result["n_gas"], steps=result["steps"],
                     wall_time_s=result["wall_time_s"], run_dir=run_dir)
    except Exception as error:  # recorded; the matrix goes on
        entry.update(error=f"{type(error).__name__}: {error}",
                     wall_time_s=time.perf_counter() - start)
    return entry


def plan(cases: list[str] | None = None, schemes: list[str] | None = None,
         tier: str = "full") -> list[tuple[str, int, str, int]]:
    """(case, dim, scheme, resolution) of every run of the matrix."""
    schemes = list(schemes or SCHEMES)
    unknown = [s for s in schemes if s not in SCHEMES]
    if unknown:
        raise ValueError(f"unknown scheme(s) {unknown}; known: {', '.join(SCHEMES)}")
    if tier not in ("quick", "full"):
        raise ValueError(f"tier must be quick or full, got {tier!r}")
    selected = [entry for entry in MATRIX_CASES if cases is None or entry[0] in cases]
    if cases is not None:
        missing = set(cases) - {entry[0] for entry in MATRIX_CASES}
        if missing:
            known = ", ".join(sorted({entry[0] for entry in MATRIX_CASES}))
            raise ValueError(f"case(s) {sorted(missing)} are not in the matrix; known: {known}")
    runs = []
    for name, dim, _ in selected:
        case = load_case(name)
        resolutions = case.resolutions(dim) if tier == "full" else []
        for resolution in resolutions or [case.default_resolution(dim)]:
            for scheme in schemes:
                runs.append((name, dim, scheme, resolution))
    return runs


def _run_dir(out: Path, name: str, dim: int, scheme: str, resolution: int) -> Path:
    return out / "runs" / f"{name}-{dim}d-{scheme}-r{resolution}"


def _expected_parameters(name: str, dim: int, scheme: str, resolution: int) -> dict:
    """The parameters the run would record now, as they come back from JSON."""
    from sphbench.runner import recorded_parameters
    case = load_case(name)
    params = case.with_overrides({"scheme": scheme}, dim)
    record = recorded_parameters(case, params, dim, resolution)
    return json.loads(json.dumps(record, default=str))


def _finished(run_dir: Path, name: str, dim: int, scheme: str, resolution: int) -> dict | None:
    """The entry of a run whose result.json (written last, atomically) exists;
    with ``stale`` naming the changed parameters where they differ from what
    the case and scheme give now."""
    path = run_dir / "result.json"
    if not path.is_file():
        return None
    result = json.loads(path.read_text())
    expected = _expected_parameters(name, dim, scheme, resolution)
    recorded = result.get("parameters", {})
    changed = sorted(k for k in set(expected) | set(recorded)
                     if expected.get(k) != recorded.get(k))
    if changed:
        return {"stale": ", ".join(f"{k}: {recorded.get(k)!r} -> {expected.get(k)!r}"
                                   for k in changed)}
    return {"case": name, "dim": dim, "scheme": scheme, "resolution": resolution,
            "metrics": result["metrics"], "n_gas": result["n_gas"], "steps": result["steps"],
            "wall_time_s": result["wall_time_s"], "run_dir": str(run_dir), "reused": True}


def run_matrix(out_dir: str | Path, cases: list[str] | None = None,
               schemes: list[str] | None = None, tier: str = "full", jobs: int = 2,
               progress=print, reuse: bool = False) -> dict:
    """Run the matrix and write matrix.json, matrix.md and the figures.

    With ``reuse``, a run whose result.json is already in the output folder
    (from an interrupted or earlier matrix) is taken as it is."""
    out = Path(out_dir)
    runs = plan(cases, schemes, tier)
    schemes = list(schemes or SCHEMES)
    entries = []
    todo = []
    stale = []
    for run in runs:
        entry = _finished(_run_dir(out, *run), *run) if reuse else None
        if entry is None or entry.get("stale"):
            todo.append(run)
            if entry is not None:
                stale.append(f"{run[0]} {run[1]}D {run[2]} r{run[3]} ({entry['stale']})")
        else:
            entries.append(entry)
    if progress and entries:
        progress(f"reusing {len(entries)} finished run(s) from {out / 'runs'}")
    if progress and stale:
        progress(f"running again {len(stale)} finished run(s) whose parameters changed: "
                 + "; ".join(stale))
    # Largest runs first, so that the pool ends with the short ones.
    order = sorted(todo, key=lambda r: -r[3] ** r[1])
    with ProcessPoolExecutor(max_workers=max(1, jobs), initializer=end_with_parent,
                             initargs=(os.getpid(),), mp_context=worker_context()) as pool:
        futures = [pool.submit(_run_one, name, dim, scheme, resolution,
                               str(_run_dir(out, name, dim, scheme, resolution)))
                   for name, dim, scheme, resolution in order]
        for done, future in enumerate(as_completed(futures), 1):
            entry = future.result()
            entries.append(entry)
            if progress:
                state = entry.get("error", f"{entry['wall_time_s']:.1f} s")
                progress(f"[{done}/{len(futures)}] {entry['case']} {entry['dim']}D "
                         f"{entry['scheme']} r{entry['resolution']}: {state}")
    matrix = assemble(entries, schemes)
    out.mkdir(parents=True, exist_ok=True)
    (out / "matrix.json").write_text(json.dumps(matrix, indent=2, sort_keys=True))
    figures = make_figures(matrix, out)
    (out / "matrix.md").write_text(markdown(matrix, figures))
    return matrix


def assemble(entries: list[dict], schemes: list[str]) -> dict:
    """Per (case, dim): each scheme's metrics at every resolution, the fitted
    orders, and the lecture's claims checked where they apply."""
    table = {}
    for name, dim, metrics in MATRIX_CASES:
        rows = [e for e in entries if e["case"] == name and e["dim"] == dim]
        if not rows:
            continue
        block = {"metrics": list(metrics), "schemes": {}}
        for scheme in schemes:
            runs = sorted((e for e in rows if e["scheme"] == scheme),
                          key=lambda e: e["resolution"])
            good = [e for e in runs if "error" not in e]
            orders = {}
            if len(good) >= 2:
                spacing = 1.0 / np.array([e["resolution"] for e in good], dtype=float)
                # Orders only for error norms: a growth rate or a noise level
                # has no exact value to converge to.
                for metric in (m for m in metrics if m.startswith("l1_")):
                    values = np.array([e["metrics"][metric] for e in good])
                    try:
                        fit = fit_convergence(spacing, values)
                        # Two points fit exactly: no standard error (None, not NaN).
                        stderr = fit.stderr if np.isfinite(fit.stderr) else None
                        orders[metric] = {"order": fit.order, "stderr": stderr}
                    except ValueError as error:
                        orders[metric] = {"order": None, "error": str(error)}
            block["schemes"][scheme] = {"runs": runs, "orders": orders}
        table[f"{name}-{dim}d"] = block
    return {"schemes": schemes, "cases": table, "claims": check_claims(table),
            "not_run": NOT_YET}


def _final(block: dict, scheme: str, metric: str) -> tuple[int, float] | None:
    runs = [e for e in block["schemes"].get(scheme, {}).get("runs", []) if "error" not in e]
    if not runs:
        return None
    last = runs[-1]
    return last["resolution"], last["metrics"][metric]


def check_claims(table: dict) -> list[dict]:
    """The issue's measurable claims that the matrix itself can decide."""
    claims = []
    gresho = table.get("gresho-2d")
    if gresho and {"best", "standard"} <= set(gresho["schemes"]):
        order = gresho["schemes"]["best"]["orders"].get("l1_vphi", {}).get("order")
        n_res = len([e for e in gresho["schemes"]["best"]["runs"] if "error" not in e])
        claims.append({
            "claim": "Gresho-Chan: best converges with order >= 1 over three resolutions",
            "value": order, "holds": bool(order is not None and n_res >= 3 and order >= 1.0)})
        best, standard = _final(gresho, "best", "l1_vphi"), _final(gresho, "standard", "l1_vphi")
        if best and standard and best[0] == standard[0]:
            ratio = best[1] / standard[1]
            claims.append({
                "claim": f"Gresho-Chan at resolution {best[0]}: L1(best) <= L1(standard) / 5",
                "value": ratio, "holds": bool(ratio <= 0.2)})
    contact = table.get("contact_unequal_mass-2d")
    if contact:
        # The volume element X = P^k against m/rho where masses differ (the
        # lecture: pressure in the volume element, "much better at fluid
        # instabilities"; Saitoh & Makino 2013, Hopkins 2013).
        for scheme in ("best", "best-stdgrad", "best-lincond"):
            blip = _final(contact, scheme, "pressure_blip_initial")
            if blip:
                claims.append({
                    "claim": f"Unequal-mass contact: {scheme} starts with max abs(P - P0) / P0 "
                             "<= 1e-3 (no blip)", "value": blip[1],
                    "holds": bool(blip[1] <= 1e-3)})
            kept = _final(contact, scheme, "l1_P")
            if kept:
                claims.append({
                    "claim": f"Unequal-mass contact: {scheme} keeps L1 of (P - P0) / P0 "
                             "<= 1e-3 at t_end", "value": kept[1],
                    "holds": bool(kept[1] <= 1e-3)})
    return claims


def _format(value) -> str:
    return "-" if value is None else f"{value:.3e}"


def table_rows(block: dict, schemes: list[str]) -> list[tuple[str, str, list[str]]]:
    """(metric, resolution or "order", one cell per scheme) of a case's table:
    the metric at each resolution, then the fitted order where there is one."""
    rows = []
    resolutions = sorted({e["resolution"] for s in block["schemes"].values() for e in s["runs"]})
    for metric in block["metrics"]:
        for resolution in resolutions:
            cells = []
            for scheme in schemes:
                runs = [e for e in block["schemes"][scheme]["runs"]
                        if e["resolution"] == resolution]
                if not runs:
                    cells.append("")
                elif "error" in runs[0]:
                    cells.append("error: " + runs[0]["error"].replace("|", "/")[:80])
                else:
                    cells.append(_format(runs[0]["metrics"][metric]))
            rows.append((metric, str(resolution), cells))
        if any(block["schemes"][s]["orders"] for s in schemes):
            cells = []
            for scheme in schemes:
                fit = block["schemes"][scheme]["orders"].get(metric, {})
                order = fit.get("order")
                stderr = fit.get("stderr")
                cells.append("-" if order is None else f"{order:.2f}" if stderr is None
                             else f"{order:.2f} +- {stderr:.2f}")
            rows.append((metric, "order", cells))
    return rows


def markdown(matrix: dict, figures: list[str]) -> str:
    schemes = matrix["schemes"]
    lines = ["# Scheme comparison matrix", "",
             "Metric at each resolution (errors: smaller is better; growth_rate, "
             "amplitude_end and mixing_height: larger is better), and for the L1 errors "
             "the fitted order where there are two or more resolutions.", ""]
    for key, block in matrix["cases"].items():
        lines += [f"## {key}", "", "| metric | resolution | " + " | ".join(schemes) + " |",
                  "|---|---|" + "---|" * len(schemes)]
        for metric, resolution, cells in table_rows(block, schemes):
            lines.append(f"| {metric} | {resolution} | " + " | ".join(cells) + " |")
        lines.append("")
    if matrix["claims"]:
        lines += ["## Claims", "", "| claim | value | holds |", "|---|---|---|"]
        for claim in matrix["claims"]:
            lines.append(f"| {claim['claim']} | {_format(claim['value'])} | "
                         f"{'yes' if claim['holds'] else 'NO'} |")
        lines.append("")
    if matrix["not_run"]:
        lines += ["## Not run", ""]
        lines += [f"- {name}: {why}" for name, why in matrix["not_run"].items()]
        lines.append("")
    if figures:
        lines += ["## Figures", ""] + [f"![{name}]({name})" for name in figures] + [""]
    return "\n".join(lines)


def _final_snapshot(block: dict, scheme: str) -> Path | None:
    runs = [e for e in block["schemes"].get(scheme, {}).get("runs", []) if "error" not in e]
    if not runs:
        return None
    path = Path(runs[-1]["run_dir"]) / "snapshot_final.h5"
    return path if path.is_file() else None


def make_figures(matrix: dict, out: Path) -> list[str]:
    """Gresho v_phi profiles and density maps side by side at equal times."""
    import h5py
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sphbench.problems.gresho import azimuthal_velocity

    schemes = matrix["schemes"]
    written = []
    gresho = matrix["cases"].get("gresho-2d")
    if gresho:
        fig, axes = plt.subplots(1, len(schemes), figsize=(3.2 * len(schemes), 3.0),
                                 sharey=True, squeeze=False)
        for ax, scheme in zip(axes[0], schemes, strict=True):
            path = _final_snapshot(gresho, scheme)
            ax.set_title(scheme)
            ax.set_xlabel("r")
            if path is None:
                ax.text(0.5, 0.5, "no run", ha="center", transform=ax.transAxes)
                continue
            with h5py.File(path, "r") as f:
                x = f["PartType0/Coordinates"][:, :2]
                v = f["PartType0/Velocities"][:, :2]
            r = np.hypot(x[:, 0], x[:, 1])
            vphi = (x[:, 0] * v[:, 1] - x[:, 1] * v[:, 0]) / np.where(r > 0, r, 1.0)
            ax.plot(r, vphi, ",", color="tab:blue", alpha=0.5)
            grid = np.linspace(0.0, 0.5, 200)
            ax.plot(grid, azimuthal_velocity(grid), color="k", lw=1)
            ax.set_xlim(0.0, 0.5)
        axes[0][0].set_ylabel("v_phi")
        fig.tight_layout()
        fig.savefig(out / "gresho_vphi.png", dpi=110)
        plt.close(fig)
        written.append("gresho_vphi.png")

    for key in ("kh_triggered-2d", "kh_untriggered-2d", "kh_untriggered_glass-2d",
                "square_careful-2d", "square_careless-2d", "contact_unequal_mass-2d",
                "rayleigh_taylor-2d"):
        block = matrix["cases"].get(key)
        if not block:
            continue
        fig, axes = plt.subplots(1, len(schemes), figsize=(3.0 * len(schemes), 3.0),
                                 squeeze=False)
        for ax, scheme in zip(axes[0], schemes, strict=True):
            path = _final_snapshot(block, scheme)
            ax.set_title(scheme)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            if path is None:
                ax.text(0.5, 0.5, "no run", ha="center", transform=ax.transAxes)
                continue
            with h5py.File(path, "r") as f:
                x = f["PartType0/Coordinates"][:, :2]
                rho = f["PartType0/Density"][:]
                time_ = float(np.ravel(f["Header"].attrs["Time"])[0])
            ax.scatter(x[:, 0], x[:, 1], c=rho, s=1.0, cmap="viridis", linewidths=0)
            ax.set_xlabel(f"t = {time_:.2f}")
        fig.tight_layout()
        name = f"{key}_density.png"
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        written.append(name)
    return written
