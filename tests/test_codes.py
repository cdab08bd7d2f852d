"""Code adapters (sphbench.codes): a case run by sphcore through its adapter
gives, scored, the metrics of the Python run bit for bit; unsupported cases
and missing executables are clear errors."""

import json
import os
import subprocess
import sys

import pytest

from sphbench.cases import load_case
from sphbench.codes import CodeError, adapter, run_with_code
from sphbench.runner import run_case
from test_sphcore import SPHCORE

needs_sphcore = pytest.mark.skipif(SPHCORE is None, reason="sphcore is not built")


def _cli(*args, env=None):
    return subprocess.run([sys.executable, "-m", "sphbench", *args], capture_output=True,
                          text=True, timeout=300, env=env)


@needs_sphcore
@pytest.mark.parametrize("name,dim,resolution,overrides", [
    ("sod", 1, None, {}),
    ("noh", 2, 16, {"t_end": 0.1}),
    ("polytrope", 3, 5, {"t_end": 0.5, "relax_time": 0.5}),
])
def test_sphcore_through_its_adapter_matches_the_python_run(tmp_path, name, dim, resolution,
                                                           overrides):
    case = load_case(name)
    through = run_with_code(case, dim, "sphcore", resolution=resolution, overrides=overrides,
                            out_dir=tmp_path, threads=1, executable=str(SPHCORE))
    python = run_case(case, dim, resolution=resolution, overrides=overrides, threads=1)
    assert through["metrics"] == python["metrics"]
    assert through["steps"] == python["steps"]
    assert through["gates"] == python["gates"]
    assert through["code"] == "sphcore" and through["code_version"]
    assert through["particle_updates_per_s"] > 0
    written = json.loads((tmp_path / "result.json").read_text())
    assert written["metrics"] == python["metrics"]
    assert (tmp_path / "sphcore" / "run.nml").is_file()


@needs_sphcore
def test_run_with_code_on_the_command_line(tmp_path):
    result = _cli("run", "sod", "--dim", "1", "--code", "sphcore", "--code-path", str(SPHCORE),
                  "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    assert "code sphcore" in result.stdout and "pass" in result.stdout


def test_unsupported_cases_and_missing_executables():
    with pytest.raises(CodeError, match="unknown code 'gadget'"):
        adapter("gadget")
    sphcore = adapter("sphcore")
    assert "time series" in sphcore.unsupported(load_case("kh_triggered"), 2)
    assert "t_end = 0" in sphcore.unsupported(load_case("lattice_density"), 1)
    assert "special-relativistic" in sphcore.unsupported(load_case("sr_shock_tube_1"), 1)
    assert sphcore.unsupported(load_case("sod"), 3) is None
    with pytest.raises(CodeError, match="does not exist or cannot run"):
        sphcore.find_executable("/no/such/sphcore")
    env = dict(os.environ, SPHCORE="/no/such/sphcore")
    result = _cli("run", "sod", "--dim", "1", "--code", "sphcore", env=env)
    assert result.returncode == 2 and "/no/such/sphcore" in result.stderr
    result = _cli("run", "kh_triggered", "--code", "sphcore")
    assert result.returncode == 2 and "cannot run case 'kh_triggered'" in result.stderr


@needs_sphcore
def test_suite_through_sphcore(tmp_path):
    """`suite --code sphcore`: the cases its adapter can run, scored, with the
    code recorded; the Kelvin-Helmholtz case (a time series) is left out."""
    result = _cli("suite", "--code", "sphcore", "--code-path", str(SPHCORE), "--cases",
                  "sine_advection,kh_triggered", "--jobs", "2", "--out", str(tmp_path))
    assert result.returncode == 0, result.stdout + result.stderr
    assert "2 (case, dim) run by sphcore" in result.stdout
    summary = json.loads((tmp_path / "summary.json").read_text())
    entries = {(e["case"], e["dim"]): e for e in summary["entries"]}
    assert set(entries) == {("sine_advection", 1), ("sine_advection", 2)}
    python = run_case(load_case("sine_advection"), 1, threads=1)
    entry = entries[("sine_advection", 1)]
    assert entry["status"] == "passed" and entry["code"] == "sphcore"
    assert entry["metrics"] == python["metrics"]
