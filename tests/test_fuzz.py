"""Property-based fuzzing of everything a user types: case files, command
lines and sphcore namelists (Hypothesis).

Each example runs the real command in a fresh process, so that a crash of
the core, a signal or a hang is seen as such; it must end within
``TIME_LIMIT_S`` with exit status 0, 1 or 2, and a non-zero status must come
with a message on stderr and never a Python traceback or a Fortran
backtrace.  The mutations: values replaced by wrong types, signs, NaN and
infinity, huge and tiny numbers; keys deleted, duplicated and invented;
files cut short or with stray characters; options with junk values, missing
arguments and unknown flags.  Valid but enormous runs (t_end = 1e300) are
honoured requests, not bad input, so values that only make a run long are
left out of the parameters that set its length (t_end, resolutions).

The default suite runs a fixed (derandomised) slice; ``-m nightly`` runs a
longer random one.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TIME_LIMIT_S = 90
QUICK = settings(max_examples=12, deadline=None, derandomize=True, database=None,
                 suppress_health_check=list(HealthCheck))
LONG = settings(max_examples=150, deadline=None, database=None,
                suppress_health_check=list(HealthCheck))

#: Small, quick runs of each kind: (case, dim, resolution).
BASE_RUNS = [("sod", 1, 40), ("lattice_density", 2, 8), ("sine_advection", 1, 32),
             ("gresho", 2, 12), ("sr_shock_tube_1", 1, 40), ("polytrope", 3, 4)]

JUNK_NUMBERS = [float("nan"), float("inf"), float("-inf"), -1, 0, -1e300, 1e300, 1e-300,
                -0.5, 2**63, 3]
JUNK_VALUES = JUNK_NUMBERS + ["", "abc", "M7", True, False, [], [1.0], [1.0, "x", 2.0],
                              {"a": 1}]
#: Parameters whose valid large values only make a run long.
LENGTH_KEYS = {"t_end", "relax_time", "orbits", "resolution"}

TRACEBACK = re.compile(r"Traceback \(most recent call last\)|Backtrace for this error|"
                       r"Program received signal")


def _sphbench(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS="1", SPHBENCH_DB=str(cwd / "history.sqlite"))
    return subprocess.run([sys.executable, "-m", "sphbench", *args], capture_output=True,
                          text=True, timeout=TIME_LIMIT_S, cwd=cwd, env=env)


def _check(result: subprocess.CompletedProcess, what: str) -> None:
    """The contract: exit 0, 1 or 2; a message with every failure; no traceback."""
    context = f"{what}\nexit {result.returncode}\nstderr: {result.stderr[-3000:]}"
    assert result.returncode in (0, 1, 2), context
    assert not TRACEBACK.search(result.stderr), context
    if result.returncode != 0:
        assert result.stderr.strip() or result.stdout.strip(), context


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if value != value:
            return "nan"
        if value in (float("inf"), float("-inf")):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(value)


# --- case files ------------------------------------------------------------------


@st.composite
def mutated_case(draw):
    """(text of a mutated case file, dim, resolution, description)."""
    case, dim, resolution = draw(st.sampled_from(BASE_RUNS))
    text = (REPO / "cases" / f"{case}.toml").read_text()
    lines = text.splitlines()
    data = tomllib.loads(text)
    kind = draw(st.sampled_from(["value", "value", "value", "delete", "duplicate",
                                 "unknown", "truncate", "garble", "top"]))
    if kind == "value":
        key = draw(st.sampled_from(sorted(data["parameters"])))
        junk = JUNK_VALUES if key not in LENGTH_KEYS else [
            v for v in JUNK_VALUES if not (isinstance(v, (int, float)) and v == v and v > 1)]
        value = draw(st.sampled_from(junk))
        pattern = re.compile(rf"^{re.escape(key)}\s*=.*$")
        lines = [f"{key} = {_toml_value(value)}" if pattern.match(line) else line
                 for line in lines]
        what = f"{key} = {_toml_value(value)}"
    elif kind == "delete":
        index = draw(st.integers(0, len(lines) - 1))
        what = f"deleted line {lines[index]!r}"
        del lines[index]
    elif kind == "duplicate":
        index = draw(st.integers(0, len(lines) - 1))
        what = f"duplicated line {lines[index]!r}"
        lines.insert(index, lines[index])
    elif kind == "unknown":
        index = draw(st.integers(0, len(lines)))
        lines.insert(index, "mystery_key = 1.5")
        what = f"unknown key at line {index}"
    elif kind == "truncate":
        cut = draw(st.integers(0, len(text)))
        lines = text[:cut].splitlines()
        what = f"cut at character {cut}"
    elif kind == "garble":
        cut = draw(st.integers(0, len(text)))
        stray = draw(st.sampled_from(["[", "]", "=", '"', "{", "\x00", "é", "\\", "[[x]]"]))
        lines = (text[:cut] + stray + text[cut:]).splitlines()
        what = f"{stray!r} at character {cut}"
    else:
        key = draw(st.sampled_from(["family", "name", "dim", "parameters", "tier"]))
        value = draw(st.sampled_from(JUNK_VALUES + ["shock_tube", "nightly"]))
        lines = [line for line in lines if not line.startswith(f"{key} =")]
        if key in ("dim", "parameters"):
            text = "\n".join(lines)
            lines = text.replace(f"[{key}", f"[x{key}").splitlines()
        lines.insert(0, f"{key} = {_toml_value(value)}")
        what = f"top-level {key} = {_toml_value(value)}"
    return "\n".join(lines) + "\n", dim, resolution, f"{case}: {what}"


def _run_mutated_case(example) -> None:
    text, dim, resolution, what = example
    with tempfile.TemporaryDirectory() as directory:
        path = Path(directory) / "case.toml"
        path.write_text(text, errors="surrogateescape")
        result = _sphbench(["run", str(path), "--dim", str(dim), "--resolution",
                            str(resolution)], Path(directory))
        _check(result, what)


@QUICK
@given(mutated_case())
def test_mutated_case_files(example):
    _run_mutated_case(example)


@pytest.mark.nightly
@LONG
@given(mutated_case())
def test_mutated_case_files_long(example):
    _run_mutated_case(example)


# --- command lines ------------------------------------------------------------------

#: A cheap valid command line of each command ({db}: a history with one run).
BASE_COMMANDS = {
    "run": ["run", "sod", "--dim", "1", "--resolution", "40"],
    "converge": ["converge", "sod", "--dim", "1", "--resolutions", "20", "40"],
    "suite": ["suite", "--cases", "lattice_density"],
    "ic": ["ic", "sod", "--dim", "1", "--resolution", "40", "--out", "ic.hdf5"],
    "nightly": ["nightly", "--cases", "lattice_density", "--no-report"],
    "report": ["report", "latest", "--no-pdf", "--out", "report"],
    "history": ["history", "lattice_density", "density_error"],
    "accept": ["accept", "latest"],
    "score": ["score", "sod", "snapshot.h5", "--dim", "1", "--resolution", "40"],
}
OPTIONS = ["--dim", "--resolution", "--resolutions", "--threads", "--set", "--out", "--jobs",
           "--tier", "--cases", "--db", "--case", "--snapshot-times", "--no-pdf", "--csv",
           "--bogus", "-x"]
OPTION_VALUES = ["-1", "0", "4", "nan", "inf", "1e300", "10000000000000", "abc", "",
                 "eta=nan", "eta=1e6", "t_end=-1", "kernel=M7", "gamma=inf", "t_end=abc",
                 "/nonexistent/dir/file", "lattice_density", "nightly", "latest", "999",
                 "sod,nothing", ",", "snapshot.h5", "history.sqlite"]


@st.composite
def mutated_command(draw):
    name = draw(st.sampled_from(sorted(BASE_COMMANDS)))
    argv = list(BASE_COMMANDS[name])
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["replace", "append", "drop"]))
        if kind == "replace" and len(argv) > 1:
            index = draw(st.integers(1, len(argv) - 1))
            argv[index] = draw(st.sampled_from(OPTION_VALUES))
        elif kind == "append":
            argv += [draw(st.sampled_from(OPTIONS)), draw(st.sampled_from(OPTION_VALUES))]
        elif len(argv) > 1:
            del argv[draw(st.integers(1, len(argv) - 1))]
    # A suite of the whole catalogue is a valid, long request: keep a case filter.
    if argv[0] in ("suite", "nightly") and "--cases" not in argv:
        argv += ["--cases", "lattice_density"]
    return argv


@pytest.fixture(scope="module")
def history_directory(tmp_path_factory):
    """A directory whose history.sqlite holds one complete nightly run, and a
    snapshot of a small Sod run (for `score`)."""
    directory = tmp_path_factory.mktemp("fuzz-history")
    result = _sphbench(["nightly", "--cases", "lattice_density", "--no-report"], directory)
    assert result.returncode == 0, result.stderr
    result = _sphbench(["run", "sod", "--dim", "1", "--resolution", "40", "--out", "sod"],
                       directory)
    assert result.returncode in (0, 1), result.stderr
    return directory


def _run_mutated_command(argv, history_directory) -> None:
    with tempfile.TemporaryDirectory() as directory:
        work = Path(directory)
        (work / "history.sqlite").write_bytes((history_directory / "history.sqlite").read_bytes())
        (work / "snapshot.h5").write_bytes(
            (history_directory / "sod" / "snapshot_final.h5").read_bytes())
        _check(_sphbench(argv, work), "sphbench " + " ".join(map(repr, argv)))


@QUICK
@given(argv=mutated_command())
def test_mutated_command_lines(argv, history_directory):
    _run_mutated_command(argv, history_directory)


@pytest.mark.nightly
@LONG
@given(argv=mutated_command())
def test_mutated_command_lines_long(argv, history_directory):
    _run_mutated_command(argv, history_directory)


# --- sphcore namelists -------------------------------------------------------------

NAMELIST_VALUES = ["nan", "-nan", "inf", "-inf", "-1", "0", "1e300", "-1e300", "1e-300",
                   "'junk'", "''", "1.2.3", ".true.", "3*1.0", "1,", ",", "'M7'", "2147483648",
                   "1d400", "&", "/"]


def _sphcore():
    from test_sphcore import SPHCORE
    return SPHCORE


@pytest.fixture(scope="module")
def namelist_directory(tmp_path_factory):
    """An initial-conditions file and a namelist that runs it (sod, 1D, 40)."""
    if _sphcore() is None:
        pytest.skip("sphcore is not built")
    directory = tmp_path_factory.mktemp("fuzz-sphcore")
    result = _sphbench(["ic", "sod", "--dim", "1", "--resolution", "40", "--out", "ic.hdf5",
                        "--namelist", "run.nml"], directory)
    assert result.returncode == 0, result.stderr
    return directory


@st.composite
def mutated_namelist(draw, lines):
    lines = list(lines)
    body = [i for i, line in enumerate(lines) if "=" in line]
    kind = draw(st.sampled_from(["value", "value", "value", "delete", "duplicate",
                                 "unknown", "truncate"]))
    if kind == "value":
        index = draw(st.sampled_from(body))
        key = lines[index].split("=")[0].strip()
        values = NAMELIST_VALUES if key not in ("t_end", "log_every", "snapshot_every",
                                                "snapshot_interval") else [
            v for v in NAMELIST_VALUES if v not in ("1e300", "2147483648", "1d400", "3*1.0")]
        lines[index] = f"  {key} = {draw(st.sampled_from(values))}"
    elif kind == "delete":
        del lines[draw(st.integers(0, len(lines) - 1))]
    elif kind == "duplicate":
        index = draw(st.sampled_from(body))
        lines.insert(index, lines[index])
    elif kind == "unknown":
        lines.insert(draw(st.integers(1, len(lines) - 1)), "  mystery = 1")
    else:
        lines = lines[:draw(st.integers(0, len(lines) - 1))]
    return "\n".join(lines) + "\n"


def _run_mutated_namelist(data, namelist_directory) -> None:
    base = (namelist_directory / "run.nml").read_text().splitlines()
    text = data.draw(mutated_namelist(base))
    with tempfile.TemporaryDirectory() as directory:
        work = Path(directory)
        (work / "ic.hdf5").write_bytes((namelist_directory / "ic.hdf5").read_bytes())
        (work / "run.nml").write_text(text)
        result = subprocess.run([str(_sphcore()), "run.nml"], capture_output=True, text=True,
                                timeout=TIME_LIMIT_S, cwd=work,
                                env=dict(os.environ, OMP_NUM_THREADS="1"))
        _check(result, text)


@QUICK
@given(data=st.data())
def test_mutated_sphcore_namelists(data, namelist_directory):
    _run_mutated_namelist(data, namelist_directory)


@pytest.mark.nightly
@LONG
@given(data=st.data())
def test_mutated_sphcore_namelists_long(data, namelist_directory):
    _run_mutated_namelist(data, namelist_directory)
