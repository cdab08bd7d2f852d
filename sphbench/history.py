"""The results history: one SQLite file (stdlib sqlite3), queryable with pandas.

Tables
  runs         one row per nightly: times, status, tier, git revision and
               dirty flag, compiler and flags, threads, machine ...
  cases        one row per (run, code, case, dim): status, reason, sizes,
               the code that ran it (sphbench: the core in-process) and its version
  metrics      accuracy metrics (L1 ...), fitted orders and conservation
               errors of a case, with the gate each was held to
  timings      wall times and particle updates per second of a case
  convergence  L1 errors at each resolution of a convergence study
  comparisons  each metric of a run against the baseline of its time
  baselines    the accepted value of each (code, case, dim, metric)
  acceptances  the log of `sphbench accept`

Every change is one transaction: a run row when a nightly starts, one
transaction per finished case, one to close the run.  A nightly killed
mid-way (even by SIGKILL) leaves the earlier runs and its own finished cases
intact; its run stays 'running' until the next nightly marks it 'aborted'.
The default (rollback-journal) mode keeps the history in one file.
"""

from __future__ import annotations

import json
import math
import os
import re
import sqlite3
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path

import pandas as pd

DB_ENVIRONMENT_VARIABLE = "SPHBENCH_DB"
DEFAULT_DB = Path("results") / "history.sqlite"
SCHEMA_VERSION = 4
#: The code that ran a case when none is named: the core in this process
#: (sphbench.codes.IN_PROCESS).
IN_PROCESS_CODE = "sphbench"


def case_key(case: str, dim: int, code: str | None = None) -> str:
    """``CASE-Dd``, and ``CASE-Dd-CODE`` for a case run by another code than
    the core in-process: a work unit's key and its artefacts' directory."""
    return f"{case}-{dim}d" + ("" if code in (None, IN_PROCESS_CODE) else f"-{code}")

#: What each schema version changed, applied in order to an older file:
#: statements, ("rebuild", table) for a table whose keys changed, which
#: SQLite can only alter by copying it into the table of SCHEMA (its columns
#: that the old one lacks take their defaults), or ("column", table,
#: definition) for a column added unless a rebuild already made it.
MIGRATIONS = {
    2: ["ALTER TABLE cases ADD COLUMN parameters TEXT"],
    # The code that ran each case: one run may hold several codes side by
    # side, and each code has its own baselines.
    3: [("rebuild", "cases"), ("rebuild", "baselines")],
    # MPI ranks of a sphcore run (sphbench nightly --ranks R); NULL: one process.
    4: [("column", "cases", "ranks INTEGER")],
}

SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    run_id INTEGER PRIMARY KEY AUTOINCREMENT,
    started_at TEXT NOT NULL,
    finished_at TEXT,
    status TEXT NOT NULL CHECK (status IN ('running', 'complete', 'aborted')),
    tier TEXT NOT NULL,
    git_revision TEXT,
    git_dirty INTEGER,
    compiler TEXT,
    compiler_flags TEXT,
    threads INTEGER,
    jobs INTEGER,
    scheduler TEXT,
    machine TEXT,
    platform TEXT,
    python TEXT,
    sphbench_version TEXT,
    pid INTEGER,
    artefacts TEXT
);
CREATE TABLE IF NOT EXISTS cases (
    case_id INTEGER PRIMARY KEY AUTOINCREMENT,
    run_id INTEGER NOT NULL REFERENCES runs (run_id) ON DELETE CASCADE,
    name TEXT NOT NULL,
    dim INTEGER NOT NULL,
    family TEXT,
    description TEXT,
    status TEXT NOT NULL CHECK (status IN ('passed', 'xfailed', 'failed', 'error')),
    reason TEXT,
    resolution INTEGER,
    n_gas INTEGER,
    n_particles INTEGER,
    steps INTEGER,
    threads INTEGER,
    artefacts TEXT,
    parameters TEXT,
    code TEXT NOT NULL DEFAULT 'sphbench',
    code_version TEXT,
    ranks INTEGER,
    UNIQUE (run_id, code, name, dim)
);
CREATE TABLE IF NOT EXISTS metrics (
    case_id INTEGER NOT NULL REFERENCES cases (case_id) ON DELETE CASCADE,
    name TEXT NOT NULL,
    kind TEXT NOT NULL CHECK (kind IN ('accuracy', 'order', 'conservation')),
    value REAL,
    gate TEXT CHECK (gate IN ('max', 'min')),
    threshold REAL,
    gate_passed INTEGER,
    xfail TEXT,
    PRIMARY KEY (case_id, name)
);
CREATE TABLE IF NOT EXISTS timings (
    case_id INTEGER NOT NULL REFERENCES cases (case_id) ON DELETE CASCADE,
    name TEXT NOT NULL,
    value REAL,
    PRIMARY KEY (case_id, name)
);
CREATE TABLE IF NOT EXISTS convergence (
    case_id INTEGER NOT NULL REFERENCES cases (case_id) ON DELETE CASCADE,
    resolution INTEGER NOT NULL,
    metric TEXT NOT NULL,
    value REAL,
    PRIMARY KEY (case_id, resolution, metric)
);
CREATE TABLE IF NOT EXISTS comparisons (
    case_id INTEGER NOT NULL REFERENCES cases (case_id) ON DELETE CASCADE,
    metric TEXT NOT NULL,
    value REAL,
    baseline_value REAL,
    baseline_run_id INTEGER,
    rtol REAL,
    atol REAL,
    direction TEXT,
    verdict TEXT NOT NULL CHECK (verdict IN ('regressed', 'improved', 'unchanged', 'new')),
    PRIMARY KEY (case_id, metric)
);
CREATE TABLE IF NOT EXISTS baselines (
    code TEXT NOT NULL DEFAULT 'sphbench',
    name TEXT NOT NULL,
    dim INTEGER NOT NULL,
    metric TEXT NOT NULL,
    value REAL,
    run_id INTEGER NOT NULL REFERENCES runs (run_id),
    accepted_at TEXT NOT NULL,
    PRIMARY KEY (code, name, dim, metric)
);
CREATE TABLE IF NOT EXISTS acceptances (
    acceptance_id INTEGER PRIMARY KEY AUTOINCREMENT,
    run_id INTEGER NOT NULL REFERENCES runs (run_id),
    case_name TEXT,
    accepted_at TEXT NOT NULL,
    metrics_accepted INTEGER NOT NULL
);
CREATE INDEX IF NOT EXISTS cases_by_name ON cases (name, dim);
"""

TABLES = ("runs", "cases", "metrics", "timings", "convergence", "comparisons", "baselines",
          "acceptances")


class HistoryError(ValueError):
    """A run, case or metric that the history does not hold."""


def default_db_path() -> Path:
    """``$SPHBENCH_DB``, else results/history.sqlite under the current directory."""
    env = os.environ.get(DB_ENVIRONMENT_VARIABLE)
    return Path(env) if env else DEFAULT_DB


def now_utc() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def _real(value) -> float | None:
    """A float for SQLite; None for missing or non-finite values (SQL NULL)."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def _plain(value):
    """JSON for numpy scalars and arrays in case parameters."""
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"cannot store {type(value).__name__} as JSON")


def _pid_alive(pid: int | None) -> bool:
    if not pid:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _table_definition(table: str) -> str:
    """The CREATE TABLE statement of ``table`` in SCHEMA."""
    match = re.search(rf"CREATE TABLE IF NOT EXISTS {table} \((.*?)\n\);", SCHEMA, re.S)
    return f"CREATE TABLE {{name}} ({match.group(1)}\n)"


def _migrate(db, change) -> None:
    """Apply one entry of MIGRATIONS inside the open transaction ``db``."""
    if isinstance(change, str):
        db.execute(change)
        return
    if change[0] == "column":
        _, table, definition = change
        present = {row[1] for row in db.execute(f"PRAGMA table_info({table})").fetchall()}
        if definition.split()[0] not in present:
            db.execute(f"ALTER TABLE {table} ADD COLUMN {definition}")
        return
    _, table = change
    kept = [row[1] for row in db.execute(f"PRAGMA table_info({table})").fetchall()]
    db.execute(_table_definition(table).format(name=f"{table}_new"))
    columns = ", ".join(kept)
    db.execute(f"INSERT INTO {table}_new ({columns}) SELECT {columns} FROM {table}")
    db.execute(f"DROP TABLE {table}")
    db.execute(f"ALTER TABLE {table}_new RENAME TO {table}")
    for statement in SCHEMA.split(";"):     # the table's indexes
        if "CREATE INDEX" in statement and f" ON {table} " in statement:
            db.execute(statement)


class History:
    """A results history file; create it on first use."""

    def __init__(self, path: str | os.PathLike | None = None, create: bool = True):
        self.path = Path(path) if path is not None else default_db_path()
        if not create and not self.path.is_file():
            raise HistoryError(f"no results history at {self.path} (run `sphbench nightly` "
                               f"first, or give --db / ${DB_ENVIRONMENT_VARIABLE})")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.connection = sqlite3.connect(self.path, timeout=30.0, isolation_level=None)
        self.connection.row_factory = sqlite3.Row
        self.connection.execute("PRAGMA synchronous = FULL")
        # Foreign keys are off while tables are rebuilt (dropping the old
        # table must not cascade into its dependants), on for everything else.
        self.connection.execute("PRAGMA foreign_keys = OFF")
        with self.transaction() as db:
            version = db.execute("PRAGMA user_version").fetchone()[0]
            if version > SCHEMA_VERSION:
                raise HistoryError(f"{self.path} has schema version {version}, newer than "
                                   f"this sphbench ({SCHEMA_VERSION})")
            fresh = version == 0 and not db.execute(
                "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'runs'").fetchone()
            for statement in SCHEMA.split(";"):
                if statement.strip():
                    db.execute(statement)
            if not fresh:
                for step in range(max(version, 1) + 1, SCHEMA_VERSION + 1):
                    for change in MIGRATIONS[step]:
                        _migrate(db, change)
                problems = db.execute("PRAGMA foreign_key_check").fetchall()
                if problems:
                    raise HistoryError(f"{self.path}: migration left dangling references "
                                       f"({len(problems)} rows)")
            db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
        self.connection.execute("PRAGMA foreign_keys = ON")

    @property
    def artefacts_root(self) -> Path:
        """Per-run HDF5 artefacts live in artefacts/ beside the database."""
        return self.path.parent / "artefacts"

    def close(self) -> None:
        self.connection.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    @contextmanager
    def transaction(self):
        """BEGIN IMMEDIATE ... COMMIT, or ROLLBACK on any exception."""
        cursor = self.connection.cursor()
        cursor.execute("BEGIN IMMEDIATE")
        try:
            yield _Cursor(cursor)
        except BaseException:
            cursor.execute("ROLLBACK")
            raise
        cursor.execute("COMMIT")

    # --- writing a run ----------------------------------------------------------

    def abort_stale_runs(self) -> list[int]:
        """Mark runs left 'running' by a process that no longer exists as 'aborted'."""
        import platform

        stale = []
        with self.transaction() as db:
            for row in db.execute("SELECT run_id, pid, machine FROM runs "
                                  "WHERE status = 'running'").fetchall():
                if row["machine"] != platform.node() or not _pid_alive(row["pid"]) \
                        or row["pid"] == os.getpid():
                    stale.append(row["run_id"])
            for run_id in stale:
                db.execute("UPDATE runs SET status = 'aborted', finished_at = ? "
                           "WHERE run_id = ?", (now_utc(), run_id))
        return stale

    def begin_run(self, tier: str, provenance: dict, jobs: int, scheduler: str | None) -> int:
        with self.transaction() as db:
            cursor = db.execute(
                "INSERT INTO runs (started_at, status, tier, git_revision, git_dirty, compiler, "
                "compiler_flags, threads, jobs, scheduler, machine, platform, python, "
                "sphbench_version, pid) "
                "VALUES (?, 'running', ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (now_utc(), tier, provenance.get("git_revision"),
                 None if provenance.get("git_dirty") is None else int(provenance["git_dirty"]),
                 provenance.get("compiler"), provenance.get("compiler_flags"),
                 provenance.get("threads"), jobs, scheduler, provenance.get("machine"),
                 provenance.get("platform"), provenance.get("python"),
                 provenance.get("sphbench_version"), provenance.get("pid")))
            run_id = cursor.lastrowid
            db.execute("UPDATE runs SET artefacts = ? WHERE run_id = ?",
                       (f"artefacts/run-{run_id:06d}", run_id))
        return run_id

    def run_artefacts(self, run_id: int) -> Path:
        return self.artefacts_root / f"run-{run_id:06d}"

    def record_case(self, run_id: int, entry: dict, artefacts: str | None = None) -> int:
        """Store one finished case (its row, metrics, timings, convergence) atomically."""
        with self.transaction() as db:
            cursor = db.execute(
                "INSERT INTO cases (run_id, name, dim, family, description, status, reason, "
                "resolution, n_gas, n_particles, steps, threads, artefacts, parameters, code, "
                "code_version, ranks) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (run_id, entry["case"], entry["dim"], entry.get("family"),
                 entry.get("description"), entry["status"], entry.get("reason"),
                 entry.get("resolution"), entry.get("n_gas"), entry.get("n_particles"),
                 entry.get("steps"), entry.get("threads"), artefacts,
                 json.dumps(entry["parameters"], sort_keys=True, default=_plain)
                 if entry.get("parameters") is not None else None,
                 entry.get("code") or IN_PROCESS_CODE, entry.get("code_version"),
                 entry.get("ranks")))
            case_id = cursor.lastrowid
            gates = {g["metric"]: g for g in entry.get("gates", [])}
            rows = []
            for name, value in entry.get("metrics", {}).items():
                gate = gates.get(name)
                rows.append((case_id, name, "accuracy", _real(value),
                             "max" if gate else None, gate["threshold"] if gate else None,
                             int(gate["passed"]) if gate else None,
                             gate["xfail"] if gate else None))
            convergence = entry.get("convergence", {})
            order_gates = {g["metric"]: g for g in convergence.get("order_gates", [])}
            for metric, fit in convergence.get("fits", {}).items():
                gate = order_gates.get(metric)
                rows.append((case_id, f"order_{metric}", "order", _real(fit["order"]),
                             "min" if gate else None, gate["minimum"] if gate else None,
                             int(gate["passed"]) if gate else None,
                             gate["xfail"] if gate else None))
            for name, value in entry.get("conservation", {}).items():
                rows.append((case_id, f"conservation_{name}", "conservation", _real(value),
                             None, None, None, None))
            db.executemany("INSERT INTO metrics VALUES (?, ?, ?, ?, ?, ?, ?, ?)", rows)
            timings = {name: entry.get(name) for name in
                       ("wall_time_s", "particle_updates_per_s", "unit_wall_time_s")}
            runs = convergence.get("runs", [])
            if runs:
                timings["convergence_wall_time_s"] = sum(r.get("wall_time_s", 0.0) for r in runs)
            db.executemany("INSERT INTO timings VALUES (?, ?, ?)",
                           [(case_id, k, _real(v)) for k, v in timings.items() if v is not None])
            db.executemany("INSERT INTO convergence VALUES (?, ?, ?, ?)",
                           [(case_id, r["resolution"], m, _real(v)) for r in runs
                            if "error" not in r for m, v in r["metrics"].items()])
        return case_id

    def finish_run(self, run_id: int, comparisons: list[dict]) -> None:
        """Store the comparisons with the baseline and close the run, in one transaction."""
        with self.transaction() as db:
            db.executemany(
                "INSERT INTO comparisons VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                [(c["case_id"], c["metric"], _real(c["value"]), _real(c["baseline_value"]),
                  c["baseline_run_id"], c["rtol"], c["atol"], c["direction"], c["verdict"])
                 for c in comparisons])
            db.execute("UPDATE runs SET status = 'complete', finished_at = ? WHERE run_id = ?",
                       (now_utc(), run_id))

    # --- baselines ----------------------------------------------------------------

    def accept(self, run_id: int, case: str | None = None) -> int:
        """Make the metrics of ``run_id`` (of one case, or all) the baseline
        of the code that ran each case.

        Cases that errored have no metrics and keep their previous baseline."""
        run = self.run(run_id)
        if run["status"] != "complete":
            raise HistoryError(f"run {run_id} is {run['status']}; only a complete run "
                               f"can become the baseline")
        query = ("SELECT c.code, c.name, c.dim, m.name AS metric, m.value FROM metrics m "
                 "JOIN cases c USING (case_id) WHERE c.run_id = ? AND c.status != 'error'")
        params: list = [run_id]
        if case is not None:
            if not self.connection.execute("SELECT 1 FROM cases WHERE run_id = ? AND name = ?",
                                           (run_id, case)).fetchone():
                raise HistoryError(f"run {run_id} has no case {case!r}")
            query += " AND c.name = ?"
            params.append(case)
        accepted_at = now_utc()
        with self.transaction() as db:
            rows = db.execute(query, params).fetchall()
            db.executemany(
                "INSERT INTO baselines (code, name, dim, metric, value, run_id, accepted_at) "
                "VALUES (?, ?, ?, ?, ?, ?, ?) ON CONFLICT (code, name, dim, metric) "
                "DO UPDATE SET value = excluded.value, run_id = excluded.run_id, "
                "accepted_at = excluded.accepted_at",
                [(r["code"], r["name"], r["dim"], r["metric"], r["value"], run_id, accepted_at)
                 for r in rows])
            db.execute("INSERT INTO acceptances (run_id, case_name, accepted_at, "
                       "metrics_accepted) VALUES (?, ?, ?, ?)",
                       (run_id, case, accepted_at, len(rows)))
        return len(rows)

    def baselines(self) -> dict[tuple[str, str, int, str], dict]:
        """The accepted values by (code, case, dim, metric)."""
        rows = self.connection.execute("SELECT * FROM baselines").fetchall()
        return {(r["code"], r["name"], r["dim"], r["metric"]): dict(r) for r in rows}

    # --- reading ------------------------------------------------------------------

    def resolve_run(self, text: str | int) -> int:
        """A run id from '12', 12, 'latest' (newest complete run) or 'last' (newest)."""
        if isinstance(text, str) and text in ("latest", "last"):
            condition = "WHERE status = 'complete'" if text == "latest" else ""
            row = self.connection.execute(
                f"SELECT max(run_id) FROM runs {condition}").fetchone()
            if row[0] is None:
                raise HistoryError(f"the history at {self.path} holds no "
                                   f"{'complete ' if text == 'latest' else ''}run yet")
            return int(row[0])
        try:
            run_id = int(text)
        except (TypeError, ValueError):
            raise HistoryError(f"a run id is a number, 'latest' or 'last', got {text!r}") from None
        if not self.connection.execute("SELECT 1 FROM runs WHERE run_id = ?",
                                       (run_id,)).fetchone():
            known = self.connection.execute("SELECT min(run_id), max(run_id) FROM runs").fetchone()
            span = "none" if known[0] is None else f"{known[0]}..{known[1]}"
            raise HistoryError(f"no run {run_id} in {self.path} (runs held: {span})")
        return run_id

    def run(self, run_id: int) -> dict:
        row = self.connection.execute("SELECT * FROM runs WHERE run_id = ?", (run_id,)).fetchone()
        if row is None:
            raise HistoryError(f"no run {run_id} in {self.path}")
        return dict(row)

    def frame(self, query: str, params=()) -> pd.DataFrame:
        """Any SQL query as a pandas DataFrame."""
        return pd.read_sql_query(query, self.connection, params=params)

    def runs_frame(self) -> pd.DataFrame:
        return self.frame("SELECT * FROM runs ORDER BY run_id")

    def cases_frame(self, run_id: int | None = None) -> pd.DataFrame:
        where = "WHERE run_id = ?" if run_id is not None else ""
        return self.frame(f"SELECT * FROM cases {where} ORDER BY run_id, case_id",
                          () if run_id is None else (run_id,))

    def metrics_frame(self, run_id: int | None = None) -> pd.DataFrame:
        """One row per metric value: run, time, revision, case, dim, metric, value, gate."""
        where = "WHERE c.run_id = ?" if run_id is not None else ""
        return self.frame(
            "SELECT c.run_id, r.started_at, r.git_revision, r.status AS run_status, "
            "c.case_id, c.name AS case_name, c.dim, c.code, c.status, m.name AS metric, m.kind, "
            "m.value, m.gate, m.threshold, m.gate_passed, m.xfail FROM metrics m "
            "JOIN cases c USING (case_id) JOIN runs r USING (run_id) "
            f"{where} ORDER BY c.run_id, c.case_id, m.name",
            () if run_id is None else (run_id,))

    def timings_frame(self, run_id: int | None = None) -> pd.DataFrame:
        where = "WHERE c.run_id = ?" if run_id is not None else ""
        frame = self.frame(
            "SELECT c.run_id, c.case_id, c.name AS case_name, c.dim, c.code, c.n_gas, c.steps, "
            "c.threads, t.name AS timing, t.value FROM timings t JOIN cases c USING (case_id) "
            f"{where} ORDER BY c.run_id, c.case_id", () if run_id is None else (run_id,))
        return frame

    def comparisons_frame(self, run_id: int) -> pd.DataFrame:
        return self.frame(
            "SELECT c.name AS case_name, c.dim, c.code, k.* FROM comparisons k "
            "JOIN cases c USING (case_id) WHERE c.run_id = ? ORDER BY c.case_id, k.metric",
            (run_id,))

    def convergence_frame(self, run_id: int) -> pd.DataFrame:
        return self.frame(
            "SELECT c.name AS case_name, c.dim, c.code, v.resolution, v.metric, v.value "
            "FROM convergence v JOIN cases c USING (case_id) WHERE c.run_id = ? "
            "ORDER BY c.case_id, v.metric, v.resolution", (run_id,))

    def metric_history(self, case: str, metric: str, dim: int | None = None,
                       code: str | None = None) -> pd.DataFrame:
        """A metric of a case over all runs (newest last), of one code or all;
        HistoryError when unknown."""
        dims = [r[0] for r in self.connection.execute(
            "SELECT DISTINCT dim FROM cases WHERE name = ? ORDER BY dim", (case,))]
        if not dims:
            known = [r[0] for r in self.connection.execute(
                "SELECT DISTINCT name FROM cases ORDER BY name")]
            raise HistoryError(f"the history holds no case {case!r}; it has: "
                               f"{', '.join(known) or 'none'}")
        if dim is not None and dim not in dims:
            raise HistoryError(f"the history holds case {case!r} in "
                               f"{', '.join(f'{d}D' for d in dims)} only, not {dim}D")
        frame = self.metrics_frame()
        frame = frame[(frame.case_name == case) & ((frame.dim == dim) if dim is not None
                                                   else True)]
        if code is not None:
            codes = sorted(set(frame.code))
            if code not in codes:
                raise HistoryError(f"the history holds case {case!r} run by "
                                   f"{', '.join(codes)} only, not by {code}")
            frame = frame[frame.code == code]
        if metric not in set(frame.metric):
            raise HistoryError(f"case {case!r} has no metric {metric!r}; it has: "
                               f"{', '.join(sorted(set(frame.metric)))}")
        columns = ["run_id", "started_at", "git_revision", "run_status", "dim", "code",
                   "status", "value", "threshold"]
        return frame[frame.metric == metric][columns].reset_index(drop=True)

    def row_counts(self) -> dict[str, int]:
        return {t: self.connection.execute(f"SELECT count(*) FROM {t}").fetchone()[0]
                for t in TABLES}

    def integrity(self) -> str:
        return self.connection.execute("PRAGMA integrity_check").fetchone()[0]


class _Cursor:
    """The cursor of an open transaction (execute / executemany only)."""

    def __init__(self, cursor: sqlite3.Cursor):
        self._cursor = cursor

    def execute(self, sql: str, params=()):
        return self._cursor.execute(sql, params)

    def executemany(self, sql: str, rows):
        return self._cursor.executemany(sql, rows)


def read_frame(table_or_query: str, db: str | os.PathLike | None = None) -> pd.DataFrame:
    """A table of the history (by name) or any SQL query, as a DataFrame.

    >>> read_frame("runs")                                # doctest: +SKIP
    >>> read_frame("SELECT * FROM metrics WHERE kind = 'order'")   # doctest: +SKIP
    """
    with History(db, create=False) as history:
        query = f"SELECT * FROM {table_or_query}" if table_or_query in TABLES else table_or_query
        return history.frame(query)
