"""The results history (SQLite) and regression detection, without running the core."""

import math
import sqlite3
from pathlib import Path

import pytest

from sphbench.cases import CaseError, load_case
from sphbench.history import SCHEMA_VERSION, History, HistoryError, read_frame
from sphbench.regress import Tolerance, compare_run, tolerance_for, verdict

PROVENANCE = {"git_revision": "abc", "git_dirty": False, "compiler": "gfortran 12",
              "compiler_flags": "-O3", "threads": 1, "machine": "test", "pid": 1}


def _entry(case="sod", dim=1, l1_rho=0.01, status="passed", order=None):
    entry = {"case": case, "dim": dim, "family": "shock_tube", "status": status,
             "resolution": 100, "n_gas": 50, "n_particles": 60, "steps": 10, "threads": 1,
             "wall_time_s": 0.5, "particle_updates_per_s": 1000.0,
             "metrics": {"l1_rho": l1_rho, "l1_v": 0.02},
             "gates": [{"metric": "l1_rho", "value": l1_rho, "threshold": 0.05,
                        "passed": l1_rho <= 0.05, "xfail": ""}],
             "conservation": {"energy_relative": 1e-8}}
    if order is not None:
        entry["convergence"] = {
            "runs": [{"resolution": 50, "metrics": {"l1_rho": 0.02}, "wall_time_s": 0.1},
                     {"resolution": 100, "metrics": {"l1_rho": 0.01}, "wall_time_s": 0.2}],
            "fits": {"l1_rho": {"order": order, "stderr": float("nan")}},
            "order_gates": [{"metric": "l1_rho", "order": order, "minimum": 0.8,
                             "theory": 1.0, "xfail": "", "passed": order >= 0.8}]}
    return entry


def _complete_run(history, *entries):
    run_id = history.begin_run("quick", PROVENANCE, 1, None)
    for entry in entries:
        history.record_case(run_id, entry)
    history.finish_run(run_id, compare_run(history, run_id))
    return run_id


def test_schema_rows_and_pandas_frames(tmp_path):
    db = tmp_path / "h.sqlite"
    with History(db) as history:
        run_id = _complete_run(history, _entry(order=1.0),
                               {"case": "noh", "dim": 2, "status": "error",
                                "reason": "SphError: boom", "wall_time_s": 0.1})
        counts = history.row_counts()
        assert counts["runs"] == 1 and counts["cases"] == 2
        # l1_rho, l1_v, order_l1_rho, conservation_energy_relative
        assert counts["metrics"] == 4
        assert counts["convergence"] == 2
        assert history.integrity() == "ok"
        run = history.run(run_id)
        assert run["status"] == "complete" and run["git_revision"] == "abc"
        metrics = history.metrics_frame(run_id)
        order = metrics[metrics.metric == "order_l1_rho"].iloc[0]
        assert order.kind == "order" and order.gate == "min" and order.threshold == 0.8
    frame = read_frame("cases", db)
    assert list(frame.status) == ["passed", "error"]
    assert frame.reason.iloc[1] == "SphError: boom"
    assert read_frame("SELECT count(*) AS n FROM timings", db).n.iloc[0] == 4


def test_a_failed_transaction_leaves_nothing(tmp_path):
    with History(tmp_path / "h.sqlite") as history:
        run_id = history.begin_run("quick", PROVENANCE, 1, None)
        bad = _entry()
        bad["status"] = "exploded"          # violates the CHECK constraint
        with pytest.raises(sqlite3.IntegrityError):
            history.record_case(run_id, bad)
        assert history.row_counts()["cases"] == 0
        assert history.row_counts()["metrics"] == 0


def test_stale_running_run_is_marked_aborted(tmp_path):
    with History(tmp_path / "h.sqlite") as history:
        gone = dict(PROVENANCE, pid=2**22 + 12345)     # beyond any live pid
        import platform
        gone["machine"] = platform.node()
        run_id = history.begin_run("quick", gone, 1, None)
        assert history.abort_stale_runs() == [run_id]
        assert history.run(run_id)["status"] == "aborted"
        with pytest.raises(HistoryError, match="is aborted"):
            history.accept(run_id)


def test_regression_against_the_accepted_baseline(tmp_path):
    with History(tmp_path / "h.sqlite") as history:
        first = _complete_run(history, _entry(l1_rho=0.010, order=1.0))
        # No baseline yet: everything is new.
        assert set(history.comparisons_frame(first).verdict) == {"new"}
        assert history.accept(first) == 4
        second = _complete_run(history, _entry(l1_rho=0.0104, order=0.95))  # +4 %, -0.05
        third = _complete_run(history, _entry(l1_rho=0.0110, order=0.85))   # +10 %, -0.15
        fourth = _complete_run(history, _entry(l1_rho=0.0090, order=1.2))
        verdicts = {run: dict(zip(f.metric, f.verdict, strict=True))
                    for run in (second, third, fourth)
                    for f in [history.comparisons_frame(run)]}
        assert verdicts[second]["l1_rho"] == "unchanged"
        assert verdicts[second]["order_l1_rho"] == "unchanged"
        assert verdicts[third]["l1_rho"] == "regressed"
        assert verdicts[third]["order_l1_rho"] == "regressed"
        assert verdicts[fourth]["l1_rho"] == "improved"
        assert verdicts[fourth]["order_l1_rho"] == "improved"
        # Accepting the worse run moves the baseline: the same values now hold.
        history.accept(third, case="sod")
        again = _complete_run(history, _entry(l1_rho=0.0110, order=0.85))
        assert set(history.comparisons_frame(again).verdict) == {"unchanged"}
        log = history.frame("SELECT run_id, case_name FROM acceptances ORDER BY acceptance_id")
        assert list(log.run_id) == [first, third] and log.case_name.iloc[1] == "sod"


def test_errors_name_what_is_missing(tmp_path):
    with pytest.raises(HistoryError, match="no results history"):
        History(tmp_path / "absent.sqlite", create=False)
    with History(tmp_path / "h.sqlite") as history:
        with pytest.raises(HistoryError, match="holds no complete run"):
            history.resolve_run("latest")
        run_id = _complete_run(history, _entry())
        assert history.resolve_run("latest") == run_id == history.resolve_run(str(run_id))
        with pytest.raises(HistoryError, match=r"no run 7 .*runs held: 1\.\.1"):
            history.resolve_run("7")
        with pytest.raises(HistoryError, match="a run id is a number"):
            history.resolve_run("yesterday")
        with pytest.raises(HistoryError, match="holds no case 'gresho'; it has: sod"):
            history.metric_history("gresho", "l1_rho")
        with pytest.raises(HistoryError, match="has no metric 'l1_x'"):
            history.metric_history("sod", "l1_x")
        with pytest.raises(HistoryError, match="in 1D only, not 3D"):
            history.metric_history("sod", "l1_rho", dim=3)
        frame = history.metric_history("sod", "l1_rho")
        assert list(frame.value) == [0.01]
        with pytest.raises(HistoryError, match="has no case 'noh'"):
            history.accept(run_id, case="noh")


def test_verdict_directions():
    lower = Tolerance(rtol=0.05, atol=1e-12, direction="lower")
    assert verdict(1.04, 1.0, lower) == "unchanged"
    assert verdict(1.06, 1.0, lower) == "regressed"
    assert verdict(-1.06, -1.0, lower) == "regressed"     # |value| is what counts
    assert verdict(0.9, 1.0, lower) == "improved"
    assert verdict(math.nan, 1.0, lower) == "regressed"
    assert verdict(None, 1.0, lower) == "regressed"
    assert verdict(1.0, None, lower) == "new"
    assert verdict(3e-13, 1e-16, lower) == "unchanged"    # round-off floor
    either = Tolerance(rtol=0.05, atol=0.0, direction="either")
    assert verdict(0.9, 1.0, either) == "regressed"
    assert verdict(1.1, 1.0, either) == "regressed"
    higher = Tolerance(rtol=0.0, atol=0.1, direction="higher")
    assert verdict(0.85, 1.0, higher) == "regressed"
    assert verdict(1.5, 1.0, higher) == "improved"


def test_tolerance_sources_in_order():
    assert tolerance_for("l1_rho", "accuracy") == Tolerance(0.05, 1e-12, "lower")
    family = {"growth_rate": {"direction": "either"}}
    case = {"growth_rate": {"rtol": 0.2}}
    assert tolerance_for("growth_rate", "accuracy", case, family) == \
        Tolerance(0.2, 1e-12, "either")
    kh = load_case("kh_triggered")
    from sphbench.problems import family as family_module
    regression = family_module(kh.family).REGRESSION
    assert tolerance_for("growth_rate", "accuracy", kh.regression, regression).direction == \
        "either"


CASE = """name = "t"
family = "shock_tube"
[parameters]
t_end = 0.05
[dim.1]
resolution = 160
gate.l1_rho = { max = 1.0 }
"""


def test_case_file_regression_tolerances(tmp_path):
    path = tmp_path / "t.toml"
    path.write_text(CASE + '[regression.l1_rho]\nrtol = 0.2\ndirection = "either"\n')
    assert load_case(path).regression == {"l1_rho": {"rtol": 0.2, "direction": "either"}}
    for text, pattern in [
        ('[regression.l1_rho]\nrtl = 0.2\n', r"unknown keys \['rtl'\] in \[regression.l1_rho\]"),
        ('[regression.l1_rho]\nrtol = -1\n', "must be a non-negative number"),
        ('[regression.l1_rho]\ndirection = "up"\n', "direction must be one of"),
        ('[regression]\nl1_rho = 0.2\n', "regression.l1_rho must be a table"),
    ]:
        path.write_text(CASE + text)
        with pytest.raises(CaseError, match=pattern):
            load_case(path)


def test_a_version_1_history_is_migrated(tmp_path):
    db = tmp_path / "h.sqlite"
    History(db).close()
    with sqlite3.connect(db) as connection:       # what version 1 wrote
        connection.execute("ALTER TABLE cases DROP COLUMN parameters")
        connection.execute("PRAGMA user_version = 1")
    with History(db) as history:
        assert history.connection.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
        run_id = history.begin_run("quick", PROVENANCE, 1, None)
        history.record_case(run_id, dict(_entry(), parameters={"kernel": "M6"}))
        assert history.cases_frame(run_id).parameters.iloc[0] == '{"kernel": "M6"}'
    with sqlite3.connect(db) as connection:
        connection.execute("PRAGMA user_version = 99")
    with pytest.raises(HistoryError, match="newer than this sphbench"):
        History(db)


def test_a_version_3_history_gains_the_ranks_of_each_case(tmp_path):
    db = tmp_path / "h.sqlite"
    with History(db) as history:
        kept = _complete_run(history, _entry())
    with sqlite3.connect(db) as connection:       # what version 3 wrote
        connection.execute("ALTER TABLE cases DROP COLUMN ranks")
        connection.execute("PRAGMA user_version = 3")
    with History(db) as history:
        assert history.connection.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
        run_id = _complete_run(history, dict(_entry(), code="sphcore", ranks=2))
        ranks = dict(history.connection.execute("SELECT run_id, ranks FROM cases").fetchall())
        assert ranks == {kept: None, run_id: 2}


def test_report_names_the_ranks_of_a_distributed_run(tmp_path):
    from sphbench.report import write_report
    with History(tmp_path / "h.sqlite") as history:
        run_id = _complete_run(history, _entry(), dict(_entry(), code="sphcore", ranks=2))
        report = write_report(history, run_id, tmp_path / "report", pdf=False)
    html = Path(report.html).read_text()
    assert "sphcore on 2 MPI ranks" in html
    assert "sphbench on" not in html


# The two tables whose keys version 3 changed, as version 2 wrote them.
VERSION_2_TABLES = """
CREATE TABLE cases (
    case_id INTEGER PRIMARY KEY AUTOINCREMENT,
    run_id INTEGER NOT NULL REFERENCES runs (run_id) ON DELETE CASCADE,
    name TEXT NOT NULL, dim INTEGER NOT NULL, family TEXT, description TEXT,
    status TEXT NOT NULL CHECK (status IN ('passed', 'xfailed', 'failed', 'error')),
    reason TEXT, resolution INTEGER, n_gas INTEGER, n_particles INTEGER, steps INTEGER,
    threads INTEGER, artefacts TEXT, parameters TEXT, UNIQUE (run_id, name, dim));
CREATE TABLE baselines (
    name TEXT NOT NULL, dim INTEGER NOT NULL, metric TEXT NOT NULL, value REAL,
    run_id INTEGER NOT NULL REFERENCES runs (run_id), accepted_at TEXT NOT NULL,
    PRIMARY KEY (name, dim, metric));
"""


def test_a_version_2_history_is_migrated_with_its_data(tmp_path):
    """Version 3 records the code of each case and keys the baselines by code:
    the rows of a version-2 file are kept (run by the core in-process), their
    metrics still belong to them, and the baselines still hold."""
    db = tmp_path / "h.sqlite"
    with History(db) as history:
        first = _complete_run(history, _entry(), _entry("noh", 2))
        history.accept(first)
        second = _complete_run(history, _entry(l1_rho=0.02))
        metrics_before = history.metrics_frame().drop(columns="code")
        baselines_before = {key[1:]: row["value"] for key, row in history.baselines().items()}
    with sqlite3.connect(db) as connection:       # rewrite the two tables as version 2 had them
        connection.execute("PRAGMA foreign_keys = OFF")
        rows = connection.execute("SELECT case_id, run_id, name, dim, family, description, "
                                  "status, reason, resolution, n_gas, n_particles, steps, "
                                  "threads, artefacts, parameters FROM cases").fetchall()
        accepted = connection.execute("SELECT name, dim, metric, value, run_id, accepted_at "
                                      "FROM baselines").fetchall()
        connection.execute("DROP TABLE cases")
        connection.execute("DROP TABLE baselines")
        connection.executescript(VERSION_2_TABLES)
        connection.executemany(f"INSERT INTO cases VALUES ({', '.join('?' * 15)})", rows)
        connection.executemany("INSERT INTO baselines VALUES (?, ?, ?, ?, ?, ?)", accepted)
        connection.execute("PRAGMA user_version = 2")
    with History(db) as history:
        assert history.connection.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
        assert history.integrity() == "ok"
        assert set(history.cases_frame().code) == {"sphbench"}
        assert history.metrics_frame().drop(columns="code").equals(metrics_before)
        assert {key[1:]: row["value"] for key, row in history.baselines().items()} == \
            baselines_before
        assert all(key[0] == "sphbench" for key in history.baselines())
        # The comparison of a new run still finds its baseline ...
        third = _complete_run(history, _entry(l1_rho=0.02))
        verdicts = history.comparisons_frame(third).set_index("metric").verdict
        assert verdicts["l1_rho"] == "regressed"
        # ... another code's case in the same run is a case of its own, with no
        # baseline yet, and can be accepted beside the core's.
        fourth = _complete_run(history, _entry(), dict(_entry(), code="sphcore",
                                                       code_version="sphcore 0.1"))
        frame = history.comparisons_frame(fourth)
        assert set(frame[frame.code == "sphcore"].verdict) == {"new"}
        assert set(frame[frame.code == "sphbench"].verdict) == {"unchanged"}
        history.accept(fourth)
        assert ("sphcore", "sod", 1, "l1_rho") in history.baselines()
        # Deleting a run still removes its cases and metrics (the references
        # survived the rebuild).
        history.connection.execute("DELETE FROM runs WHERE run_id = ?", (second,))
        assert second not in set(history.metrics_frame().run_id)
    with pytest.raises(HistoryError, match="run by sphbench, sphcore only, not by gadget"):
        with History(db) as history:
            history.metric_history("sod", "l1_rho", code="gadget")
