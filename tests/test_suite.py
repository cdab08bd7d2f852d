"""`sphbench suite`: a failing or crashing case is recorded and the suite goes on."""

import json
import os
import subprocess
import sys

GOOD = """name = "good"
family = "shock_tube"
[parameters]
t_end = 0.05
[dim.1]
resolution = 160
gate.l1_rho = { max = 1.0 }
"""
MISSED = GOOD.replace('"good"', '"missed"').replace("max = 1.0", "max = 1e-12")
CRASH = GOOD.replace('"good"', '"crash"').replace("t_end = 0.05", "t_end = 0.05\ndt_min = 0.5")


def test_suite_records_failures_and_goes_on(tmp_path):
    cases = tmp_path / "cases"
    cases.mkdir()
    for name, text in (("a_crash", CRASH), ("b_missed", MISSED), ("c_good", GOOD)):
        (cases / f"{name}.toml").write_text(text)
    out = tmp_path / "report"
    env = dict(os.environ, SPHBENCH_CASES=str(cases))
    proc = subprocess.run([sys.executable, "-m", "sphbench", "suite", "--out", str(out)],
                          capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    status = {e["case"]: e["status"] for e in summary["entries"]}
    assert status == {"crash": "error", "missed": "failed", "good": "passed"}
    crash = next(e for e in summary["entries"] if e["case"] == "crash")
    assert "time step collapse" in crash["reason"]
    assert (out / "summary.md").read_text().count("| good | 1 | sphbench | passed |") == 1
    assert (out / "good-1d" / "result.json").is_file()


def test_nightly_only_cases_stay_out_of_the_quick_tier(tmp_path):
    from sphbench.cases import load_case
    from sphbench.suite import work_units

    quick, long = tmp_path / "quick.toml", tmp_path / "long.toml"
    quick.write_text(GOOD)
    long.write_text(GOOD.replace('"good"', '"long"').replace("[parameters]",
                                                             'tier = "nightly"\n[parameters]'))
    cases = [load_case(quick), load_case(long)]
    assert [u.case for u in work_units("quick", cases=cases)] == ["good"]
    assert [u.case for u in work_units("nightly", cases=cases)] == ["good", "long"]


class Recorder:
    """An observer that keeps every call."""

    def __init__(self):
        self.calls = []

    def started(self, key):
        self.calls.append(("started", key))

    def advanced(self, key, fraction):
        self.calls.append(("advanced", key, fraction))

    def finished(self, entry):
        self.calls.append(("finished", entry["case"], entry["status"]))


def test_progress_per_case_and_for_the_suite(tmp_path):
    import io

    from sphbench.cases import load_case
    from sphbench.progress import SuiteProgress
    from sphbench.suite import run_suite, work_units

    slow = GOOD.replace("resolution = 160", "resolution = 1280").replace("t_end = 0.05",
                                                                         "t_end = 0.2")
    path = tmp_path / "slow.toml"
    path.write_text(slow.replace('"good"', '"slow"'))
    units = work_units("quick", cases=[load_case(path)])
    recorder = Recorder()
    entries = run_suite(units=units, observer=recorder)
    assert entries[0]["status"] == "passed"
    kinds = [c[0] for c in recorder.calls]
    assert kinds[0] == "started" and kinds[-1] == "finished"
    fractions = [c[2] for c in recorder.calls if c[0] == "advanced"]
    assert fractions, "no per-case progress arrived"
    assert all(0 < f <= 1 for f in fractions) and fractions == sorted(fractions)

    log = io.StringIO()
    with SuiteProgress(total=1, stream=log) as progress:   # not a terminal: lines only
        progress.started("slow-1d")
        progress.advanced("slow-1d", 0.5)
        progress.finished(entries[0])
    assert log.getvalue().startswith("slow") and "passed" in log.getvalue()


def test_a_family_history_with_events_passes_through_the_suite(tmp_path):
    """The geodesic orbits record events (lists) and their first state in
    their history beside no number: the suite keeps what is a time series and
    the case passes, as `sphbench run` has it (it was an error in `suite` and
    `nightly`, so in ./scripts/verify, until 2026-12-20)."""
    out = tmp_path / "report"
    proc = subprocess.run([sys.executable, "-m", "sphbench", "suite", "--cases",
                           "geodesic_schwarzschild", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert [e["status"] for e in summary["entries"]] == ["passed"], summary
