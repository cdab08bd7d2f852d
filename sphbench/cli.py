"""The ``sphbench`` command.

Exit status: 0 when the gates held (and, for ``nightly``, nothing regressed),
1 when a gate was missed or a case crashed, 2 on a usage or input error (with
a message naming the problem and no traceback); ``nightly`` also returns 3
when the gates held but a metric regressed against the baseline, and 4 when
both happened.
"""

from __future__ import annotations

import argparse
import sys
import tomllib
from pathlib import Path

from sphbench.cases import CaseError, catalogue, load_case
from sphbench.core import SphError, SphInputError

from sphbench.nightly import EXIT_CODES, EXIT_GATE_FAILED, EXIT_OK, EXIT_USAGE


def _parse_value(text: str):
    """A --set value: TOML syntax (numbers, booleans, arrays), else a string."""
    try:
        return tomllib.loads(f"value = {text}")["value"]
    except tomllib.TOMLDecodeError:
        return text


def _parse_sets(items: list[str]) -> dict:
    overrides = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise CaseError(f"--set needs key=value, got {item!r}")
        overrides[key.strip()] = _parse_value(value.strip())
    return overrides


def _print_table(result: dict) -> None:
    code = f"  code {result['code']} {result['code_version']}" if "code" in result else ""
    print(f"case {result['case']}  dim {result['dim']}  resolution {result['resolution']}"
          f"  N_gas {result['n_gas']}  steps {result['steps']}"
          f"  wall {result['wall_time_s']:.2f} s  threads {result['threads']}{code}")
    _print_metrics(result)


def _print_metrics(result: dict) -> None:
    """The metrics and conservation figures of a result with their gates."""
    print(f"{'metric':<22}{'value':>14}{'gate':>14}  status")
    gates = {g["metric"]: g for g in result["gates"]}
    for name, value in result["metrics"].items():
        gate = gates.get(name)
        limit = f"{gate['threshold']:.4e}" if gate else "-"
        status = ("pass" if gate["passed"] else "FAIL") if gate else ""
        print(f"{name:<22}{value:>14.4e}{limit:>14}  {status}")
    for name, value in result["conservation"].items():
        gate = gates.get(f"conservation_{name}")
        limit = f"{gate['threshold']:.4e}" if gate else ""
        status = ("pass" if gate["passed"] else "FAIL") if gate else ""
        print(f"{'conservation ' + name:<22}{value:>14.3e}{limit:>14}  {status}".rstrip())
    if not result["gated"]:
        print("gates not applied: they hold for the case's default resolution and parameters")


def _cmd_run(args) -> int:
    case = load_case(args.case)
    dim = args.dim if args.dim is not None else min(case.dims)
    result = run_case_cli(case, dim, args)
    _print_table(result)
    if args.out:
        print(f"wrote {args.out}/result.json"
              + (f" and {len(result['snapshots'])} snapshot(s)" if "snapshots" in result else ""))
    return EXIT_OK if result["passed"] else EXIT_GATE_FAILED


def run_case_cli(case, dim, args) -> dict:
    from sphbench.runner import run_case
    overrides = _parse_sets(args.set or [])
    if getattr(args, "ranks", None) is not None:
        # MPI ranks are sphcore's: --ranks alone means --code sphcore.
        args.code = args.code or "sphcore"
    if args.code:
        from sphbench.codes import run_with_code
        if args.snapshot_times:
            raise ValueError("--snapshot-times is for the Python run, not for --code")
        return run_with_code(case, dim, args.code, resolution=args.resolution,
                             overrides=overrides, out_dir=args.out, threads=args.threads,
                             executable=args.code_path, ranks=args.ranks)
    return run_case(case, dim, resolution=args.resolution, threads=args.threads,
                    overrides=overrides, out_dir=args.out,
                    snapshot_times=tuple(args.snapshot_times or ()))


def _cmd_score(args) -> int:
    from sphbench.score import score
    case = load_case(args.case)
    dim = args.dim if args.dim is not None else min(case.dims)
    result = score(case, args.snapshot, dim, resolution=args.resolution,
                   overrides=_parse_sets(args.set or []), out_dir=args.out)
    print(f"case {case.name}  dim {dim}  resolution {result['resolution']}  N_gas "
          f"{result['n_gas']}  from {args.snapshot} (t = {result['t_end']:.6g})")
    _print_metrics(result)
    if result["gates_not_measured"]:
        print("not measured from a snapshot: " + ", ".join(result["gates_not_measured"]))
    if args.out:
        print(f"wrote {args.out}/result.json")
    return EXIT_OK if result["passed"] else EXIT_GATE_FAILED


def _cmd_converge(args) -> int:
    from sphbench.convergence import converge
    from sphbench.runner import write_json_atomic
    case = load_case(args.case)
    dim = args.dim if args.dim is not None else min(case.dims)
    study = converge(case, dim, resolutions=args.resolutions, jobs=args.jobs,
                     overrides=_parse_sets(args.set or []))
    metrics = list(study["fits"])
    print(f"case {case.name}  dim {dim}")
    widths = {m: max(13, len(m) + 2) for m in metrics}
    print(f"{'resolution':>10}{'N_gas':>9}{'steps':>8}{'wall s':>9}"
          + "".join(f"{m:>{widths[m]}}" for m in metrics))
    for run in study["runs"]:
        if "error" in run:
            print(f"{run['resolution']:>10}  FAILED: {run['error']}")
            continue
        print(f"{run['resolution']:>10}{run['n_gas']:>9}{run['steps']:>8}"
              f"{run['wall_time_s']:>9.1f}"
              + "".join(f"{run['metrics'][m]:>{widths[m]}.4e}" for m in metrics))
    gates = {g["metric"]: g for g in study["order_gates"]}
    for metric, fit in study["fits"].items():
        line = f"order {metric:<16} {fit['order']:6.2f} +- {fit['stderr']:.2f}"
        if fit.get("kind"):
            line += f" ({fit['kind']})"
        gate = gates.get(metric)
        if gate:
            status = "pass" if gate["passed"] else ("XFAIL" if gate["xfail"] else "FAIL")
            theory = f", theory {gate['theory']}" if gate["theory"] is not None else ""
            line += f"   (min {gate['minimum']}{theory}) {status}"
        print(line)
    if args.out:
        write_json_atomic(Path(args.out) / "convergence.json", study)
        print(f"wrote {args.out}/convergence.json")
    return EXIT_OK if study["passed"] else EXIT_GATE_FAILED


def _observer(total: int, label: str):
    from sphbench.progress import SuiteProgress
    return SuiteProgress(total, label)


def _tier_units(args):
    """The work units of ``--tier`` (and ``--cases``, when given)."""
    from sphbench.suite import work_units
    cases = None
    if args.cases:
        names = [name for item in args.cases for name in item.split(",") if name]
        if not names:
            raise ValueError("--cases needs at least one case name")
        cases = [load_case(name) for name in dict.fromkeys(names)]
        skipped = [case.name for case in cases if args.tier == "quick" and case.tier != "quick"]
        if skipped:
            raise ValueError(f"case(s) {', '.join(skipped)} run in the nightly tier only: "
                             f"add --tier nightly")
    if args.jobs < 1:
        raise ValueError(f"--jobs must be at least 1, got {args.jobs}")
    codes, paths = _codes(args)
    ranks = getattr(args, "ranks", None)
    if ranks is not None:
        if ranks < 1:
            raise ValueError(f"--ranks must be at least 1, got {ranks}")
        if not codes:
            codes = ["sphcore"]
        elif "sphcore" not in codes:
            raise ValueError("--ranks is for sphcore: add it to --code")
    units = work_units(args.tier, threads=1 if (args.jobs > 1 or args.scheduler) else None,
                       cases=cases, codes=codes, code_paths=paths, ranks=ranks)
    for code in codes:
        if not any(unit.code_name == code for unit in units):
            raise ValueError(f"{code} can run none of the cases asked for")
    return units


def _codes(args) -> tuple[list[str], dict[str, str]]:
    """The codes of ``--code A,B`` and their executables from ``--code-path
    [NAME=]PATH`` (a bare PATH when one code other than sphbench is named)."""
    from sphbench.codes import adapter
    from sphbench.history import IN_PROCESS_CODE

    codes = [name for item in (getattr(args, "code", None) or []) for name in item.split(",")
             if name]
    for code in codes:
        if code != IN_PROCESS_CODE:
            adapter(code)               # an unknown code is an error naming the known ones
    external = [code for code in codes if code != IN_PROCESS_CODE]
    paths = {}
    for item in getattr(args, "code_path", None) or []:
        name, _, path = item.rpartition("=")
        if not name:
            if len(external) != 1:
                raise ValueError("--code-path PATH needs exactly one code other than "
                                 f"{IN_PROCESS_CODE} in --code; give NAME=PATH")
            name = external[0]
        if name not in external:
            raise ValueError(f"--code-path {item}: {name} is not among the codes of --code")
        paths[name] = path
    return codes, paths


def _print_codes(units) -> None:
    codes = list(dict.fromkeys(unit.code_name for unit in units))
    for code in codes:
        if any(unit.code for unit in units if unit.code_name == code):
            count = sum(unit.code_name == code for unit in units)
            ranks = next((unit.ranks for unit in units if unit.code_name == code), None)
            on = f" on {ranks} MPI ranks" if ranks else ""
            print(f"{count} (case, dim) run by {code}{on}; the cases its adapter cannot run "
                  f"are left out (`sphbench run CASE --code {code}` says why)")


def _cmd_suite(args) -> int:
    from sphbench.runner import write_json_atomic
    from sphbench.suite import public_entry, run_suite, status_counts, summary_markdown

    units = _tier_units(args)
    _print_codes(units)
    store = None
    if args.out:
        from sphbench.artefacts import case_directory, write_case_artefacts

        def store(entry):
            # Per case: result.json, profiles.h5 and the final snapshot.
            write_case_artefacts(Path(args.out), entry)
            write_json_atomic(case_directory(Path(args.out), entry["case"], entry["dim"],
                                             entry.get("code")) / "result.json",
                              public_entry(entry))
    with _observer(len(units), f"{args.tier} tier") as observer:
        entries = run_suite(args.tier, jobs=args.jobs, scheduler=args.scheduler,
                            observer=observer, units=units, on_entry=store)
    counts = status_counts(entries)
    print(", ".join(f"{n} {s}" for s, n in counts.items()))
    if args.out:
        out = Path(args.out)
        write_json_atomic(out / "summary.json",
                          {"entries": [public_entry(e) for e in entries], "counts": counts})
        temporary = out / ".summary.md.tmp"
        temporary.write_text(f"# sphbench {args.tier} tier\n\n" + summary_markdown(entries))
        temporary.replace(out / "summary.md")
        print(f"summary: {out / 'summary.md'}")
    return EXIT_OK if counts["failed"] == counts["error"] == 0 else EXIT_GATE_FAILED


def _cmd_schemes(args) -> int:
    from sphbench.scheme_matrix import run_matrix
    matrix = run_matrix(args.out, cases=args.cases, schemes=args.schemes, tier=args.tier,
                        jobs=args.jobs, progress=lambda line: print(line, flush=True),
                        reuse=args.reuse)
    for claim in matrix["claims"]:
        print(f"{'holds' if claim['holds'] else 'FAILS'}: {claim['claim']} ({claim['value']})")
    print(f"report: {Path(args.out) / 'matrix.md'}")
    failed_runs = sum("error" in e for block in matrix["cases"].values()
                      for s in block["schemes"].values() for e in s["runs"])
    return EXIT_OK if failed_runs == 0 else EXIT_GATE_FAILED


def _cmd_ic(args) -> int:
    from sphbench.ic_export import export
    ic = export(args.case, args.out, dim=args.dim, resolution=args.resolution,
                overrides=_parse_sets(args.set or []), namelist=args.namelist)
    print(f"wrote {args.out}: case {ic.case.name}, {ic.dim}D, resolution {ic.resolution}, "
          f"{ic.particles.n} particles ({int(ic.particles.gas.sum())} gas)"
          + (f", {ic.sinks.n} sinks" if ic.sinks is not None and ic.sinks.n else ""))
    if args.namelist:
        print(f"wrote {args.namelist}: run `sphcore {Path(args.namelist).name}` in its directory")
    return EXIT_OK


def _history(args, create: bool = False):
    from sphbench.history import History
    return History(args.db, create=create)


def _cmd_nightly(args) -> int:
    from sphbench.nightly import run_nightly

    units = _tier_units(args)
    _print_codes(units)
    with _history(args, create=True) as history:
        # The report directory is only known once the run has its id.
        with _observer(len(units), f"nightly ({args.tier})") as observer:
            outcome = run_nightly(history, tier=args.tier, jobs=args.jobs,
                                  scheduler=args.scheduler, report_dir=None,
                                  observer=observer, units=units)
        if outcome.aborted_runs:
            print(f"marked interrupted run(s) {', '.join(map(str, outcome.aborted_runs))} "
                  f"as aborted")
        counts = outcome.counts
        print(f"run {outcome.run_id}: " + ", ".join(f"{n} {s}" for s, n in counts.items()))
        _print_regressions(outcome.comparisons)
        report = None
        if not args.no_report:
            from sphbench.report import write_report
            directory = Path(args.report_dir or Path("reports") / f"run-{outcome.run_id:06d}")
            report = write_report(history, outcome.run_id, directory, pdf=not args.no_pdf,
                                  scheme_matrix_dir=args.scheme_matrix)
        print(f"history: {history.path} (run {outcome.run_id})")
    if report is not None:
        print(f"report: {report.html}" + (f"  pdf: {report.pdf}" if report.pdf else ""))
    return outcome.exit_status


def _print_regressions(comparisons: list[dict]) -> None:
    from sphbench.regress import relative_change
    regressed = [c for c in comparisons if c["verdict"] == "regressed"]
    with_baseline = [c for c in comparisons if c["verdict"] != "new"]
    if not with_baseline:
        print("no accepted baseline for these cases yet (sphbench accept RUN_ID)")
        return
    if not regressed:
        print(f"no regression: {len(with_baseline)} metric(s) within tolerance of the baseline")
        return
    print(f"{len(regressed)} regression(s) against the baseline:")
    for c in regressed:
        change = relative_change(c["value"], c["baseline_value"])
        shown = "n/a" if change is None else f"{100 * change:+.1f} %"
        print(f"  {c['case']} {c['dim']}D {c['metric']}: {c['value']} (baseline "
              f"{c['baseline_value']} from run {c['baseline_run_id']}, {shown}; "
              f"rtol {c['rtol']}, atol {c['atol']}, {c['direction']} is better)")


def _cmd_report(args) -> int:
    from sphbench.report import write_report
    with _history(args) as history:
        run_id = history.resolve_run(args.run_id)
        directory = Path(args.out or Path("reports") / f"run-{run_id:06d}")
        files = write_report(history, run_id, directory, pdf=not args.no_pdf,
                             scheme_matrix_dir=args.scheme_matrix)
    print(f"report: {files.html}" + (f"  pdf: {files.pdf}" if files.pdf else ""))
    return EXIT_OK


def _cmd_compare(args) -> int:
    import math

    from sphbench.regress import relative_change
    with _history(args) as history:
        run_a, run_b = history.resolve_run(args.run_a), history.resolve_run(args.run_b)
        a = history.metrics_frame(run_a)
        b = history.metrics_frame(run_b)
        cases_a = history.cases_frame(run_a).set_index(["name", "dim", "code"]).status
        cases_b = history.cases_frame(run_b).set_index(["name", "dim", "code"]).status
    # A case run by two codes is two cases: each code is compared with itself.
    merged = a.merge(b, on=["case_name", "dim", "code", "metric"], how="outer",
                     suffixes=("_a", "_b"))
    print(f"run {run_a} -> run {run_b}")
    print(f"{'case':<18}{'dim':>4}  {'code':<10}{'metric':<30}{'run ' + str(run_a):>14}"
          f"{'run ' + str(run_b):>14}{'change':>10}")
    for row in merged.sort_values(["case_name", "dim", "code", "metric"]).itertuples(
            index=False):
        value_a = None if math.isnan(row.value_a) else row.value_a
        value_b = None if math.isnan(row.value_b) else row.value_b
        change = relative_change(value_b, value_a)
        text_a = "-" if value_a is None else f"{value_a:.4e}"
        text_b = "-" if value_b is None else f"{value_b:.4e}"
        print(f"{row.case_name:<18}{row.dim:>4}  {row.code:<10}{row.metric:<30}{text_a:>14}"
              f"{text_b:>14}"
              f"{'' if change is None else f'{100 * change:+.1f}%':>10}")
    changed = [(k, cases_a.get(k), cases_b.get(k)) for k in sorted(set(cases_a.index)
                                                                  | set(cases_b.index))
               if cases_a.get(k) != cases_b.get(k)]
    for (name, dim, code), status_a, status_b in changed:
        print(f"status {name} {dim}D ({code}): {status_a or 'absent'} -> "
              f"{status_b or 'absent'}")
    return EXIT_OK


def _cmd_history(args) -> int:
    with _history(args) as history:
        frame = history.metric_history(args.case, args.metric, dim=args.dim, code=args.code)
    if args.csv:
        print(frame.to_csv(index=False), end="")
        return EXIT_OK
    print(f"{args.case} {args.metric}")
    print(f"{'run':>5}  {'started (UTC)':<26}{'revision':<10}{'dim':>4}  {'code':<10}"
          f"{'status':<9}{'value':>13}{'gate':>13}")
    for row in frame.itertuples(index=False):
        revision = (row.git_revision or "")[:8]
        gate = "" if row.threshold is None or row.threshold != row.threshold \
            else f"{row.threshold:.4e}"
        value = "-" if row.value != row.value else f"{row.value:.4e}"
        print(f"{row.run_id:>5}  {row.started_at:<26}{revision:<10}{row.dim:>4}  "
              f"{row.code:<10}{row.status:<9}{value:>13}{gate:>13}")
    return EXIT_OK


def _cmd_accept(args) -> int:
    with _history(args) as history:
        run_id = history.resolve_run(args.run_id)
        if args.case is not None:
            from sphbench.cases import load_case
            load_case(args.case)  # a clear error for a name not in the catalogue
        count = history.accept(run_id, case=args.case)
    scope = f"case {args.case} of run {run_id}" if args.case else f"run {run_id}"
    print(f"accepted {scope} as the baseline ({count} metric value(s))")
    return EXIT_OK


def _cmd_list(args) -> int:
    cases = catalogue()
    name_width = max([16] + [len(case.name) + 2 for case in cases])
    family_width = max([14] + [len(case.family) + 2 for case in cases])
    for case in cases:
        dims = ", ".join(f"{d}D (res {case.default_resolution(d)}, "
                         f"{len(case.gates(d))} gate(s)"
                         + (f"; nightly: {len(case.resolutions(d))} resolutions, "
                            f"{len(case.order_gates(d))} order gate(s)"
                            if len(case.resolutions(d)) >= 2 and case.order_gates(d) else "")
                         + ")" for d in sorted(case.dims))
        only = "  [nightly only]" if case.tier == "nightly" else ""
        print(f"{case.name:<{name_width}}{case.family:<{family_width}}{dims}{only}")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sphbench", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run one case and compare it with its exact solution")
    run.add_argument("case", help="catalogue name (see `sphbench list`) or path to a .toml")
    run.add_argument("--dim", type=int, choices=(1, 2, 3))
    run.add_argument("--resolution", type=int, help="1 / particle spacing in the reference state")
    run.add_argument("--threads", type=int, help="OpenMP threads of the core")
    run.add_argument("--set", action="append", metavar="KEY=VALUE",
                     help="override a case parameter (repeatable)")
    run.add_argument("--out", help="directory for snapshots and result.json")
    run.add_argument("--snapshot-times", type=float, nargs="*", metavar="T",
                     help="extra snapshot times")
    run.add_argument("--code", metavar="NAME",
                     help="run the case with this code's executable and score its final "
                          "snapshot (sphcore)")
    run.add_argument("--code-path", metavar="PATH",
                     help="the code's executable (default: its environment variable, e.g. "
                          "$SPHCORE, else where it is built or on PATH)")
    run.add_argument("--ranks", type=int, metavar="R",
                     help="run sphcore on R MPI ranks (mpirun -np R; implies --code sphcore)")
    run.set_defaults(handler=_cmd_run)

    scoring = sub.add_parser("score", help="analyse a snapshot written by any code with a "
                                           "case's metrics and gates (SWIFT/GADGET layout)")
    scoring.add_argument("case", help="catalogue name or path to a .toml")
    scoring.add_argument("snapshot", help="HDF5 snapshot (SWIFT/GADGET layout)")
    scoring.add_argument("--dim", type=int, choices=(1, 2, 3))
    scoring.add_argument("--resolution", type=int,
                         help="the resolution the snapshot's run used (default: the case's)")
    scoring.add_argument("--set", action="append", metavar="KEY=VALUE",
                         help="a case parameter the run used (repeatable)")
    scoring.add_argument("--out", help="directory for result.json")
    scoring.set_defaults(handler=_cmd_score)

    conv = sub.add_parser("converge", help="run a case at several resolutions, fit orders")
    conv.add_argument("case")
    conv.add_argument("--dim", type=int, choices=(1, 2, 3))
    conv.add_argument("--resolutions", type=int, nargs="+", metavar="N",
                      help="default: the case's resolutions")
    conv.add_argument("--jobs", type=int, default=1, help="runs in parallel (1 thread each)")
    conv.add_argument("--set", action="append", metavar="KEY=VALUE")
    conv.add_argument("--out", help="directory for convergence.json")
    conv.set_defaults(handler=_cmd_converge)

    def add_tier_options(p):
        p.add_argument("--tier", choices=("quick", "nightly"), default="quick",
                       help="quick: each case at its default resolution; nightly: plus the "
                            "convergence studies (default: quick)")
        p.add_argument("--jobs", type=int, default=1,
                       help="cases in parallel, one thread each when > 1 (default 1)")
        p.add_argument("--cases", nargs="+", metavar="NAME",
                       help="run only these cases (names or .toml paths; commas also "
                            "separate them; default: the whole tier)")
        p.add_argument("--scheduler", metavar="ADDRESS",
                       help="run the cases on this Dask distributed scheduler "
                            "(e.g. tcp://127.0.0.1:8786) instead of local processes")

    def add_db_option(p):
        p.add_argument("--db", metavar="PATH",
                       help="results history (SQLite) file; default $SPHBENCH_DB, "
                            "else results/history.sqlite")

    def add_code_options(p):
        p.add_argument("--code", action="append", metavar="NAME[,NAME...]",
                       help="run the cases with these codes side by side: sphbench (the "
                            "core in this process, the default) and codes with an adapter "
                            "(sphcore), whose cases they cannot run are left out and which "
                            "run no convergence studies")
        p.add_argument("--code-path", action="append", metavar="[NAME=]PATH",
                       help="a code's executable (repeatable; default: its environment "
                            "variable, e.g. $SPHCORE, else where it is built or on PATH)")
        p.add_argument("--ranks", type=int, metavar="R",
                       help="run sphcore's cases on R MPI ranks (mpirun -np R; implies "
                            "--code sphcore when --code is not given); the cases it does "
                            "not distribute yet are left out")

    suite = sub.add_parser("suite", help="run a tier of the catalogue (no history)")
    add_tier_options(suite)
    add_code_options(suite)
    suite.add_argument("--out", help="directory for summary.json, summary.md and per case "
                                     "result.json, profiles.h5 and the final snapshot")
    suite.set_defaults(handler=_cmd_suite)

    schemes = sub.add_parser("schemes", help="the scheme comparison matrix (metrics, orders, "
                                              "figures)")
    schemes.add_argument("--out", required=True, help="directory for matrix.md/json, figures")
    schemes.add_argument("--cases", nargs="+", metavar="CASE", help="default: all of the matrix")
    schemes.add_argument("--schemes", nargs="+", metavar="SCHEME", help="default: all")
    schemes.add_argument("--tier", choices=("quick", "full"), default="full",
                         help="quick: default resolutions; full: every resolution (orders)")
    schemes.add_argument("--jobs", type=int, default=2, help="runs in parallel (1 thread each)")
    schemes.add_argument("--reuse", action="store_true",
                         help="keep the runs already finished in --out (resume a matrix)")
    schemes.set_defaults(handler=_cmd_schemes)

    ic = sub.add_parser("ic", help="write a case's initial conditions for sphcore")
    ic.add_argument("case", help="catalogue name (see `sphbench list`) or path to a .toml")
    ic.add_argument("--dim", type=int, choices=(1, 2, 3))
    ic.add_argument("--resolution", type=int, help="1 / particle spacing in the reference state")
    ic.add_argument("--set", action="append", metavar="KEY=VALUE",
                    help="override a case parameter (repeatable)")
    ic.add_argument("--out", required=True, help="HDF5 file (SWIFT/GADGET layout)")
    ic.add_argument("--namelist", help="also write a sphcore parameter file running the case")
    ic.set_defaults(handler=_cmd_ic)

    def add_matrix_option(p):
        p.add_argument("--scheme-matrix", metavar="DIR",
                       help="output folder of `sphbench schemes` whose matrix.md the report "
                            "embeds (default reports/schemes, when it holds one)")

    nightly = sub.add_parser(
        "nightly", help="suite + store in the history + compare with the baseline + report",
        epilog="exit status: " + "; ".join(f"{code} {text}" for code, text in EXIT_CODES.items()))
    add_tier_options(nightly)
    add_code_options(nightly)
    add_db_option(nightly)
    nightly.add_argument("--report-dir", metavar="DIR",
                         help="where the report goes (default reports/run-NNNNNN)")
    nightly.add_argument("--no-pdf", action="store_true", help="HTML report only")
    nightly.add_argument("--no-report", action="store_true", help="no report at all")
    add_matrix_option(nightly)
    nightly.set_defaults(handler=_cmd_nightly)

    report = sub.add_parser("report", help="(re)write the HTML and PDF report of a stored run")
    report.add_argument("run_id", metavar="RUN_ID", help="run number, 'latest' or 'last'")
    report.add_argument("--out", metavar="DIR", help="default reports/run-NNNNNN")
    report.add_argument("--no-pdf", action="store_true")
    add_matrix_option(report)
    add_db_option(report)
    report.set_defaults(handler=_cmd_report)

    compare = sub.add_parser("compare", help="metrics of two stored runs side by side")
    compare.add_argument("run_a", metavar="RUN_A")
    compare.add_argument("run_b", metavar="RUN_B")
    add_db_option(compare)
    compare.set_defaults(handler=_cmd_compare)

    history = sub.add_parser("history", help="one metric of one case over all stored runs")
    history.add_argument("case", metavar="CASE")
    history.add_argument("metric", metavar="METRIC", help="e.g. l1_rho, order_l1_rho")
    history.add_argument("--dim", type=int, choices=(1, 2, 3))
    history.add_argument("--code", metavar="NAME",
                         help="only the runs of the case by this code (default: all codes)")
    history.add_argument("--csv", action="store_true", help="CSV instead of a table")
    add_db_option(history)
    history.set_defaults(handler=_cmd_history)

    accept = sub.add_parser("accept", help="make a stored run the baseline for regressions")
    accept.add_argument("run_id", metavar="RUN_ID", nargs="?", default="latest",
                        help="run number or 'latest' (default: the newest complete run)")
    accept.add_argument("--case", help="accept only this case of the run")
    add_db_option(accept)
    accept.set_defaults(handler=_cmd_accept)

    listing = sub.add_parser("list", help="list the catalogue, with tiers and gates")
    listing.set_defaults(handler=_cmd_list)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.handler(args)
    except (CaseError, SphInputError, ValueError) as error:
        print(f"sphbench: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except SphError as error:
        print(f"sphbench: the core failed: {error}", file=sys.stderr)
        return EXIT_GATE_FAILED
    except RuntimeError as error:   # a code run through an adapter failed
        from sphbench.codes import CodeRunError
        if not isinstance(error, CodeRunError):
            raise
        print(f"sphbench: {error}", file=sys.stderr)
        return EXIT_GATE_FAILED
    except MemoryError:
        # The particle budget refuses what cannot fit before allocating; this
        # is the rest (e.g. another program took the memory meanwhile).
        print("sphbench: error: out of memory (try a lower --resolution)", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
