"""Reports of a nightly run: one self-contained folder (index.html, figures/,
style.css) that opens from disk, and report.pdf rendered from the same HTML
by WeasyPrint.

Everything is read back from the history and the run's artefacts, so
``sphbench report RUN_ID`` rebuilds the report of any past run.  Texts from
case files (names, descriptions, reasons) go through Jinja2 with
autoescaping on.
"""

from __future__ import annotations

import json
import math
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

from jinja2 import Environment, FileSystemLoader, StrictUndefined

from sphbench.artefacts import read_profiles
from sphbench.history import IN_PROCESS_CODE, History, case_key, now_utc
from sphbench.regress import relative_change
from sphbench.report import figures

INDEX_FILE = "index.html"
PDF_FILE = "report.pdf"
STYLESHEET = "style.css"
#: Case parameters that make up a scheme, for the scheme comparison matrix.
SCHEME_PARAMETERS = ("formulation", "kernel", "eta", "av_switch", "cond_switch")
TEMPLATES = Path(__file__).resolve().parent / "templates"
#: Where the report looks for the matrix of `sphbench schemes --out DIR`
#: (matrix.md, matrix.json and its figures) by default, relative to the
#: working directory.
SCHEME_MATRIX_DIR = Path("reports") / "schemes"
#: How many past runs the trend figures show.
TREND_RUNS = 30


@dataclass(frozen=True)
class ReportFiles:
    directory: Path
    html: Path
    pdf: Path | None


def _environment() -> Environment:
    # Package data: installed with the package by meson's install_subdir('sphbench').
    environment = Environment(loader=FileSystemLoader(TEMPLATES),
                              autoescape=True, undefined=StrictUndefined,
                              trim_blocks=True, lstrip_blocks=True)
    environment.filters["number"] = _number
    environment.filters["percent"] = _percent
    return environment


def _number(value, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    value = float(value)
    if value != 0 and (abs(value) < 1e-3 or abs(value) >= 1e5):
        return f"{value:.{digits - 1}e}"
    return f"{value:.{digits}g}"


def _percent(value) -> str:
    if value is None:
        return "–"
    return f"{100.0 * value:+.1f} %"


def _anchor(case: str, dim: int, code: str = IN_PROCESS_CODE) -> str:
    return f"case-{case_key(case, dim, code)}".replace(" ", "-")


def _label(case: str, dim: int, code: str = IN_PROCESS_CODE) -> str:
    return f"{case} {dim}D" + ("" if code == IN_PROCESS_CODE else f" ({code})")


def _code_comparison(cases, metrics, timings, history: History, figure_dir: Path) -> dict | None:
    """The cases of the run that more than one code ran, side by side: the
    gated accuracy metrics, wall times and particle updates per second (and
    their ratios to the first code's, all measured in this run on this
    machine) and the
    particle profiles of every code overlaid on the exact solution."""
    codes = sorted(set(cases.code), key=lambda c: (c != IN_PROCESS_CODE, c))
    if len(codes) < 2:
        return None
    speed = timings[timings.timing == "particle_updates_per_s"].set_index("case_id").value
    walls = timings[timings.timing == "wall_time_s"].set_index("case_id").value
    blocks = []
    for (name, dim), group in cases.groupby(["name", "dim"], sort=False):
        by_code = {row.code: row for row in group.itertuples(index=False)}
        present = [c for c in codes if c in by_code]
        if len(present) < 2:
            continue
        mine = metrics[metrics.case_id.isin([by_code[c].case_id for c in present])]
        gated = sorted(set(mine[mine.gate.notna() & (mine.kind == "accuracy")].metric))
        rows = []
        for metric in gated:
            values = []
            for code in present:
                found = mine[(mine.case_id == by_code[code].case_id) & (mine.metric == metric)]
                value = float(found.value.iloc[0]) if not found.empty else None
                values.append(None if _missing(value) else value)
            rows.append({"metric": metric, "cells": values})
        updates = [None if _missing(speed.get(by_code[c].case_id)) else
                   float(speed.get(by_code[c].case_id)) for c in present]
        first = updates[0]
        ratios = [None if u is None or not first else u / first for u in updates]
        wall = [None if _missing(walls.get(by_code[c].case_id)) else
                float(walls.get(by_code[c].case_id)) for c in present]
        # How many times faster than the first code to the same end time.
        speedups = [None if w is None or not w or wall[0] is None else wall[0] / w
                    for w in wall]
        block = {"case": name, "dim": dim, "codes": present,
                 "statuses": [by_code[c].status for c in present], "rows": rows,
                 "updates": updates, "ratios": ratios, "wall": wall, "speedups": speedups,
                 "figures": []}
        profiles = {}
        for code in present:
            artefacts = by_code[code].artefacts
            if isinstance(artefacts, str):
                stored = read_profiles(history.path.parent / artefacts)["profiles"]
                if stored:
                    profiles[code] = stored
        if len(profiles) >= 2:
            path = figures.code_profiles_figure(
                profiles, f"{name} {dim}D: codes against the exact solution",
                figure_dir / f"{_anchor(name, dim)}-codes.png")
            if path:
                block["figures"].append({"src": f"figures/{path.name}",
                                         "caption": "Particle profiles of each code at the end "
                                         "time, overlaid on the exact solution."})
        blocks.append(block)
    return {"codes": codes, "blocks": blocks} if blocks else None


def _scheme_of(stored_parameters: str | None) -> tuple | None:
    """The scheme a case ran with, from the parameters stored with it."""
    import json

    from sphbench.core import Options

    if not stored_parameters:
        return None
    parameters = json.loads(stored_parameters)
    return tuple((k, parameters.get(k, getattr(Options, k))) for k in SCHEME_PARAMETERS)


def _scheme_matrix(cases, metrics) -> dict | None:
    """Rows: schemes; columns: (family, dim) run with more than one scheme;
    cells: the first gated metric of that case.  None when no family ran
    with two schemes."""
    columns: dict[tuple, dict[tuple, tuple[str, float | None]]] = {}
    for case in cases.itertuples(index=False):
        scheme = _scheme_of(case.parameters)
        if scheme is None or not case.family:
            continue
        rows = metrics[(metrics.case_id == case.case_id) & metrics.gate.notna()]
        if rows.empty:
            continue
        first = rows.iloc[0]
        columns.setdefault((case.family, case.dim), {})[scheme] = (
            f"{first.metric} ({case.name})", None if math.isnan(first.value) else first.value)
    columns = {k: v for k, v in columns.items() if len(v) >= 2}
    if not columns:
        return None
    schemes = sorted({s for cells in columns.values() for s in cells}, key=str)
    return {
        "columns": [f"{family} {dim}D" for family, dim in columns],
        "rows": [{"scheme": ", ".join(f"{k}={v}" for k, v in scheme),
                  "cells": [columns[c].get(scheme) for c in columns]} for scheme in schemes],
    }


def scheme_matrix_section(source: str | Path, figure_dir: Path) -> dict | None:
    """The matrix that `sphbench schemes` wrote into ``source``, for the report:
    None when there is no matrix.md there.  Its tables come from matrix.json
    (written beside matrix.md), its figures (the PNGs matrix.md shows) are
    copied into ``figure_dir``."""
    from datetime import datetime, timezone

    from sphbench.scheme_matrix import table_rows

    source = Path(source)
    text_path = source / "matrix.md"
    if not text_path.is_file():
        return None
    written = datetime.fromtimestamp(text_path.stat().st_mtime, timezone.utc)
    section = {"source": str(source), "written": written.strftime("%Y-%m-%d %H:%M UTC"),
               "schemes": [], "cases": [], "claims": [], "not_run": {}, "figures": [],
               "error": ""}
    try:
        matrix = json.loads((source / "matrix.json").read_text())
        schemes = list(matrix["schemes"])
        section.update(schemes=schemes, claims=list(matrix.get("claims", [])),
                       not_run=dict(matrix.get("not_run", {})),
                       cases=[{"key": key, "rows": table_rows(block, schemes)}
                              for key, block in matrix["cases"].items()])
    except (OSError, ValueError, KeyError, TypeError) as error:
        section["error"] = f"cannot read {source / 'matrix.json'}: {type(error).__name__}: {error}"
        return section
    # Only plain file names beside matrix.md (no paths out of the folder).
    for name in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text_path.read_text()):
        path = source / name
        if re.fullmatch(r"[\w.-]+\.png", name) and path.is_file():
            figure_dir.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(path, figure_dir / f"schemes-{name}")
            section["figures"].append({"src": f"figures/schemes-{name}", "caption": name})
    return section


def _with_none(frame):
    """SQL NULLs as None (pandas reads them as NaN in numeric columns)."""
    return frame.astype(object).where(frame.notna(), None)


def _missing(value) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def build_context(history: History, run_id: int, directory: Path,
                  scheme_matrix_dir: str | Path | None = None) -> dict:
    """Everything the template shows; draws the figures into directory/figures.
    ``scheme_matrix_dir``: the output folder of `sphbench schemes` to embed
    (default SCHEME_MATRIX_DIR; shown when it holds a matrix.md)."""
    run = history.run(run_id)
    # Catalogue order (the history keeps the order in which cases finished).
    cases = _with_none(history.cases_frame(run_id).sort_values(["name", "dim"], kind="stable"))
    metrics = history.metrics_frame(run_id)
    comparisons = _with_none(history.comparisons_frame(run_id))
    timings = history.timings_frame(run_id)
    convergence = history.convergence_frame(run_id)
    all_metrics = history.metrics_frame()
    recent_runs = sorted(set(all_metrics.run_id))[-TREND_RUNS:]
    all_metrics = all_metrics[all_metrics.run_id.isin(recent_runs)
                              & (all_metrics.run_status != "running")]
    figure_dir = directory / "figures"
    compared = {(r.case_id, r.metric): r for r in comparisons.itertuples(index=False)}
    baselines = history.baselines()

    summary, sections = [], []
    for case in cases.itertuples(index=False):
        anchor = _anchor(case.name, case.dim, case.code)
        rows = []
        for m in _with_none(metrics[metrics.case_id == case.case_id]).itertuples(index=False):
            comparison = compared.get((case.case_id, m.metric))
            value = None if _missing(m.value) else float(m.value)
            base = comparison.baseline_value if comparison is not None else None
            base = None if _missing(base) else float(base)
            rows.append({
                "metric": m.metric, "kind": m.kind, "value": value,
                "gate": None if _missing(m.gate) else
                f"{'≤' if m.gate == 'max' else '≥'} {_number(m.threshold)}",
                "gate_passed": None if _missing(m.gate_passed) else bool(m.gate_passed),
                "xfail": "" if _missing(m.xfail) else m.xfail,
                "baseline": base, "change": relative_change(value, base),
                "verdict": comparison.verdict if comparison is not None else "not compared"})
        regressed = [r["metric"] for r in rows if r["verdict"] == "regressed"]
        gated = [r for r in rows if r["gate"] is not None]
        ranks = getattr(case, "ranks", None)
        # sphcore over MPI ranks (nightly --ranks R): the same code, said so.
        code_text = case.code if _missing(ranks) else f"{case.code} on {int(ranks)} MPI ranks"
        summary.append({"anchor": anchor, "case": case.name, "dim": case.dim,
                        "code": code_text,
                        "status": case.status, "reason": case.reason or "",
                        "regressed": regressed,
                        "has_baseline": any(r["baseline"] is not None for r in rows),
                        "gated": gated})

        figure_list = []
        label = _label(case.name, case.dim, code_text)
        stored = (read_profiles(history.path.parent / case.artefacts)
                  if isinstance(case.artefacts, str) else None)
        if stored:
            path = figures.profiles_figure(stored["profiles"], f"{label}: SPH against exact",
                                           figure_dir / f"{anchor}-profiles.png")
            if path:
                figure_list.append({"path": path, "caption": "Particle profiles against the "
                                    "exact solution at the end time."})
            path = figures.time_series_figure(stored["time_series"], f"{label}: time series",
                                              figure_dir / f"{anchor}-series.png")
            if path:
                figure_list.append({"path": path, "caption": "Per-step record of the run."})
        study = convergence[(convergence.case_name == case.name)
                            & (convergence.dim == case.dim) & (convergence.code == case.code)]
        if not study.empty:
            from sphbench.cases import CaseError, load_case
            try:
                theory = {g.metric: g.theory for g in load_case(case.name).order_gates(case.dim)}
            except (CaseError, ValueError):
                theory = {}
            resolutions = sorted(set(study.resolution))
            errors = {metric: [float(group[group.resolution == r].value.iloc[0])
                               if (group.resolution == r).any() else float("nan")
                               for r in resolutions]
                      for metric, group in study.groupby("metric", sort=False)}
            path = figures.convergence_figure(resolutions, errors, theory,
                                              f"{label}: convergence",
                                              figure_dir / f"{anchor}-convergence.png")
            if path:
                figure_list.append({"path": path, "caption": "L1 errors against the particle "
                                    "spacing (log-log): points, least-squares fit (solid) and "
                                    "the theoretical order (dotted)."})
        past = all_metrics[(all_metrics.case_name == case.name) & (all_metrics.dim == case.dim)
                           & (all_metrics.code == case.code) & all_metrics.gate.notna()]
        if past.run_id.nunique() >= 1 and not past.empty:
            path = figures.trend_figure(
                past[["run_id", "metric", "value"]], f"{label}: trend over runs",
                figure_dir / f"{anchor}-trend.png",
                baselines={metric: baselines.get((case.code, case.name, case.dim, metric),
                                                 {}).get("value")
                           for metric in set(past.metric)},
                thresholds={r["metric"]: next(iter(metrics[(metrics.case_id == case.case_id)
                                                           & (metrics.metric == r["metric"])]
                                                   .threshold), None) for r in gated})
            if path:
                figure_list.append({"path": path, "caption": f"Gated metrics over the last "
                                    f"{past.run_id.nunique()} run(s): baseline dashed, "
                                    f"gate dotted."})
        sections.append({"anchor": anchor, "title": label, "case": case.name,
                         "description": case.description or "", "family": case.family or "",
                         "status": case.status, "reason": case.reason or "",
                         "resolution": case.resolution, "n_gas": case.n_gas,
                         "steps": case.steps, "metrics": rows,
                         "figures": [{"src": f"figures/{f['path'].name}",
                                      "caption": f["caption"]} for f in figure_list]})

    wide = (timings.pivot_table(index=["case_id", "case_name", "dim", "code", "n_gas", "steps",
                                      "threads"], columns="timing", values="value",
                               aggfunc="first").reset_index().sort_values(
                                   ["case_name", "dim"], kind="stable")
            if not timings.empty else None)
    performance_rows = []
    if wide is not None:
        for row in wide.to_dict("records"):
            performance_rows.append({
                "label": _label(row["case_name"], row["dim"], row["code"]), "n_gas": row["n_gas"],
                "steps": row["steps"], "threads": row["threads"],
                "wall_time_s": row.get("wall_time_s"),
                "updates_per_s": row.get("particle_updates_per_s"),
                "convergence_wall_time_s": row.get("convergence_wall_time_s")})
    performance_figures = []
    path = figures.performance_figure([r["label"] for r in performance_rows],
                                      [r["wall_time_s"] or 0.0 for r in performance_rows],
                                      [r["updates_per_s"] for r in performance_rows],
                                      figure_dir / "performance.png")
    if path:
        performance_figures.append({"src": f"figures/{path.name}",
                                    "caption": "Wall time of the evolution and particle "
                                    "updates per second (gas particles x steps / wall time)."})
    all_timings = history.timings_frame()
    all_timings = all_timings[(all_timings.timing == "wall_time_s")
                              & all_timings.run_id.isin(recent_runs)]
    path = figures.wall_time_trend_figure(all_timings, figure_dir / "wall-time-trend.png")
    if path:
        performance_figures.append({"src": f"figures/{path.name}",
                                    "caption": "Total wall time of the cases, past runs "
                                    "(runs of different tiers differ in what they contain)."})

    counts = {s: int((cases.status == s).sum()) for s in ("passed", "xfailed", "failed", "error")}
    return {
        "run": run, "generated_at": now_utc(), "counts": counts,
        "regressed_cases": sum(1 for s in summary if s["regressed"]),
        "has_any_baseline": bool(baselines),
        "summary": summary, "sections": sections,
        "performance_rows": performance_rows, "performance_figures": performance_figures,
        # Schemes are compared on the core's own runs.
        "scheme_matrix": _scheme_matrix(cases[cases.code == IN_PROCESS_CODE], metrics),
        "code_comparison": _code_comparison(cases, metrics, timings, history, figure_dir),
        "matrix_file": scheme_matrix_section(
            SCHEME_MATRIX_DIR if scheme_matrix_dir is None else scheme_matrix_dir,
            directory / "figures"),
        "stylesheet": STYLESHEET,
    }


def write_report(history: History, run_id: int, directory: str | Path,
                 pdf: bool = True, scheme_matrix_dir: str | Path | None = None) -> ReportFiles:
    """Write index.html, style.css, figures/ and (with ``pdf``) report.pdf;
    with the scheme matrix of ``scheme_matrix_dir`` (see build_context)."""
    directory = Path(directory)
    if directory.exists():
        shutil.rmtree(directory)
    directory.mkdir(parents=True)
    context = build_context(history, run_id, directory, scheme_matrix_dir)
    environment = _environment()
    html_path = directory / INDEX_FILE
    html_path.write_text(environment.get_template("report.html.j2").render(**context),
                         encoding="utf-8")
    (directory / STYLESHEET).write_text(
        environment.loader.get_source(environment, STYLESHEET)[0], encoding="utf-8")
    pdf_path = None
    if pdf:
        from weasyprint import HTML

        pdf_path = directory / PDF_FILE
        HTML(filename=str(html_path), base_url=str(directory)).write_pdf(str(pdf_path))
    return ReportFiles(directory, html_path, pdf_path)
