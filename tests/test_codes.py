"""Code adapters (sphbench.codes): a case run by sphcore through its adapter
gives, scored, the metrics of the Python run bit for bit; unsupported cases
and missing executables are clear errors."""

import json
import os
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest

from sphbench.cases import load_case
from sphbench.codes import CodeError, adapter, run_with_code
from sphbench.history import History
from test_nightly import TUBE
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
    ("sr_shock_tube_1", 1, 200, {"t_end": 0.1}),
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
    assert sphcore.unsupported(load_case("sr_shock_tube_1"), 1) is None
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


@needs_sphcore
def test_nightly_runs_two_codes_side_by_side(tmp_path):
    """`nightly --code sphbench,sphcore`: both codes' cases in one run of the
    history, each compared with its own baseline, and the report's table of
    the codes side by side with the speed ratio and the overlaid profiles."""
    (tmp_path / "cases").mkdir()
    (tmp_path / "cases" / "b_tube.toml").write_text(TUBE)
    env = dict(os.environ, SPHBENCH_CASES=str(tmp_path / "cases"),
               SPHBENCH_DB=str(tmp_path / "history.sqlite"))
    args = ("nightly", "--code", "sphbench,sphcore", "--code-path", f"sphcore={SPHCORE}",
            "--no-pdf")
    first = _cli(*args, "--report-dir", str(tmp_path / "report1"), env=env)
    assert first.returncode == 0, first.stdout + first.stderr
    assert "1 (case, dim) run by sphcore" in first.stdout
    with History(tmp_path / "history.sqlite") as history:
        cases = history.cases_frame(1).set_index("code")
        assert sorted(cases.index) == ["sphbench", "sphcore"]
        assert cases.loc["sphcore", "code_version"] and cases.loc["sphbench", "status"] == "passed"
        metrics = history.metrics_frame(1)
        values = metrics[metrics.metric == "l1_rho"].set_index("code").value
        assert values["sphbench"] == values["sphcore"]    # the same Fortran, bit for bit
        assert history.accept(1) > 0
        assert {key[0] for key in history.baselines()} == {"sphbench", "sphcore"}
    html = (tmp_path / "report1" / "index.html").read_text()
    section = html[html.index('<section id="codes"'):]
    section = section[:section.index("</section>")]
    assert "<th>sphbench</th><th>sphcore</th>" in section and "x)" in section
    assert (tmp_path / "report1" / "figures" / "case-b_tube-1d-codes.png").is_file()
    second = _cli(*args, "--no-report", env=env)
    assert second.returncode == 0, second.stdout + second.stderr
    with History(tmp_path / "history.sqlite") as history:
        verdicts = history.comparisons_frame(2)
        assert set(verdicts.verdict) == {"unchanged"}
        assert set(verdicts.code) == {"sphbench", "sphcore"}
        assert all(verdicts.baseline_run_id == 1)


@pytest.mark.parametrize("args,message", [
    (("--code", "gadget"), "unknown code 'gadget'"),
    (("--code", "sphbench", "--code-path", "/x"), "needs exactly one code other than sphbench"),
    (("--code", "sphcore", "--code-path", "swift=/x"), "swift is not among the codes"),
])
def test_code_options_are_checked(args, message):
    result = _cli("suite", "--cases", "sod", *args)
    assert result.returncode == 2 and message in result.stderr, result.stderr


# --- SWIFT ---------------------------------------------------------------------

SWIFT = os.environ.get("SWIFT") or shutil.which("swift")
needs_swift = pytest.mark.skipif(SWIFT is None, reason="no SWIFT executable ($SWIFT)")


def test_swift_offers_what_it_can_express():
    swift = adapter("swift")
    assert swift.unsupported(load_case("sedov_3d"), 3) is None
    assert swift.unsupported(load_case("sod_wide"), 3) is None
    assert "3-D" in swift.unsupported(load_case("sod"), 1)
    assert "time series" in swift.unsupported(load_case("kh_triggered"), 2)
    assert "not mapped" in swift.unsupported(load_case("polytrope"), 3)
    assert "not mapped" in swift.unsupported(load_case("sr_shock_tube_1"), 1)
    with pytest.raises(CodeError, match="does not exist or cannot run"):
        swift.find_executable("/no/such/swift")


def test_swift_initial_conditions_and_the_way_back(tmp_path):
    """The particles SWIFT gets are the case's, shifted into SWIFT's box with
    the frozen walls first; the snapshot scored is shifted back and flags
    them again; a tube too narrow for SWIFT's cells is refused by name."""
    from sphbench.ic_export import set_up
    from sphbench.score import read_state
    swift = adapter("swift")

    ic = set_up(load_case("sod_wide"), 3, 24)
    box, shift, periodic = swift._domain(ic.options, ic.particles.x, ic.particles.h)
    assert periodic and box[0] >= 2 * np.ptp(ic.particles.x[:, 0])
    boundary = swift._write_initial_conditions(tmp_path / "ic.hdf5", ic.particles, box, shift)
    assert boundary == int(ic.particles.frozen.sum()) > 0
    with h5py.File(tmp_path / "ic.hdf5", "r") as f:
        x = f["PartType0/Coordinates"][...]
        ids = f["PartType0/ParticleIDs"][...]
        assert np.all((x >= 0) & (x < box))
    order = np.argsort(ic.particles.frozen == 0, kind="stable")
    assert np.all(ic.particles.frozen[order][ids <= boundary] == 1)
    assert np.all(ic.particles.frozen[order][ids > boundary] == 0)

    # SWIFT's names for the fields, as its snapshots have them.
    with h5py.File(tmp_path / "ic.hdf5", "r+") as f:
        gas = f["PartType0"]
        gas["Densities"] = ic.particles.rho[order]
        gas.move("InternalEnergy", "InternalEnergies")
        gas.move("SmoothingLength", "SmoothingLengths")
    back = swift._translate(tmp_path / "ic.hdf5", tmp_path / "scored.hdf5", shift, boundary)
    state = read_state(back, ic.options, 3)
    np.testing.assert_allclose(state.particles.x, ic.particles.x[order], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(state.particles.frozen, ic.particles.frozen[order])
    np.testing.assert_array_equal(state.particles.rho, ic.particles.rho[order])

    narrow = set_up(load_case("sod"), 3, 24)
    box, shift, periodic = swift._domain(narrow.options, narrow.particles.x, narrow.particles.h)
    with pytest.raises(CodeError, match="widen the tube: --set h_growth=2"):
        swift._check_cells(load_case("sod"), narrow, box, periodic)


@needs_swift
def test_swift_runs_the_sedov_blast_through_its_adapter(tmp_path):
    result = _cli("run", "sedov_3d", "--dim", "3", "--code", "swift", "--code-path", SWIFT,
                  "--threads", "2", "--out", str(tmp_path))
    assert result.returncode == 0, result.stdout + result.stderr
    written = json.loads((tmp_path / "result.json").read_text())
    assert written["code"] == "swift" and written["passed"]
    assert written["steps"] > 0 and written["particle_updates_per_s"] > 0


# --- PHANTOM -------------------------------------------------------------------

PHANTOM = os.environ.get("PHANTOM") or shutil.which("phantom")
needs_phantom = pytest.mark.skipif(PHANTOM is None, reason="no PHANTOM executable ($PHANTOM)")


def test_phantom_offers_what_it_can_express():
    phantom = adapter("phantom")
    assert phantom.unsupported(load_case("sod_wide"), 3) is None
    assert phantom.unsupported(load_case("sedov_3d"), 3) is None
    assert "3-D" in phantom.unsupported(load_case("sod"), 1)
    assert "not mapped" in phantom.unsupported(load_case("polytrope"), 3)
    with pytest.raises(CodeError, match="does not exist or cannot run"):
        phantom.find_executable("/no/such/phantom")


def test_phantom_dump_and_the_way_back(tmp_path):
    """The dump PHANTOM starts from holds the case's particles (sarracen
    reads them back: positions, velocities, u, h, the walls as boundary
    particles, a periodic box holding them); the dump read for scoring gives
    the particles in their order with PHANTOM's density from h; PHANTOM's
    input file gets the run's times."""
    pytest.importorskip("sarracen")
    import sarracen
    from sphbench.ic_export import set_up
    phantom = adapter("phantom")

    ic = set_up(load_case("sod_wide"), 3, 16)
    lower, upper = phantom._domain(ic.options, ic.particles.x, ic.particles.h,
                                   ic.options.support_radius)
    boundary = phantom._write_dump(tmp_path / "ic_00000.tmp", ic, lower, upper)
    assert boundary == int(ic.particles.frozen.sum()) > 0
    frame = sarracen.read_phantom(str(tmp_path / "ic_00000.tmp"))
    np.testing.assert_array_equal(frame[["x", "y", "z"]].to_numpy(), ic.particles.x)
    np.testing.assert_array_equal(frame["u"].to_numpy(), ic.particles.u)
    assert list(frame["itype"].value_counts().sort_index()) == [ic.particles.n - boundary,
                                                                boundary]
    assert frame.params["xmin"] < ic.particles.x[:, 0].min() - 0.4
    assert frame.params["xmax"] > ic.particles.x[:, 0].max() + 0.4
    assert (frame.params["ymin"], frame.params["ymax"]) == (ic.options.lower[1],
                                                            ic.options.upper[1])

    from sphbench.score import read_state
    scored = phantom._read_dump(tmp_path / "ic_00000.tmp", tmp_path / "scored.hdf5", ic)
    state = read_state(scored, ic.options, 3)
    np.testing.assert_array_equal(state.particles.x, ic.particles.x)
    np.testing.assert_array_equal(state.particles.frozen, ic.particles.frozen)
    # The core's h and PHANTOM's density from it agree: h = hfact (m / rho)^(1/3).
    np.testing.assert_allclose(state.particles.rho, ic.particles.rho, rtol=1e-12)

    # `sphbench score` reads a PHANTOM dump as it is (a file that is not HDF5),
    # as the adapter's translation of it (here a dump "at" t = 0.05).
    from sphbench.score import score
    phantom._write_dump(tmp_path / "ic_00001", ic, lower, upper, time=0.05)
    translated = phantom._read_dump(tmp_path / "ic_00001", tmp_path / "t.hdf5", ic)
    direct = score(load_case("sod_wide"), tmp_path / "ic_00001", 3, resolution=16)
    via = score(load_case("sod_wide"), translated, 3, resolution=16)
    assert direct["metrics"] == via["metrics"] and direct["t_end"] == 0.05

    template = "      dumpfile =  run_00000.tmp   ! dump\n tmax = 10.  ! end\n" \
               " dtmax = 1.000 ! between dumps\n nfulldump = 10 !\n logfile = run01.log !\n" \
               " hfact = 1.200 !\n"
    text = phantom._input_file(template, 0.2, 1.0)
    assert "dumpfile =  ic_00000.tmp" in text and "tmax = 0.2 " in text
    assert "nfulldump = 1 " in text and "hfact = 1.0 " in text
    with pytest.raises(Exception, match="no 'logfile' line"):
        phantom._input_file("dumpfile = x\n", 0.2, 1.0)


@needs_phantom
def test_phantom_runs_a_shock_tube_through_its_adapter(tmp_path):
    result = _cli("run", "sod_wide", "--dim", "3", "--resolution", "16", "--code", "phantom",
                  "--code-path", PHANTOM, "--threads", "2", "--out", str(tmp_path))
    assert result.returncode == 0, result.stdout + result.stderr
    written = json.loads((tmp_path / "result.json").read_text())
    assert written["code"] == "phantom" and written["steps"] > 0
    python = run_case(load_case("sod_wide"), 3, resolution=16, threads=1)
    # The same scheme (M6, alpha = 1, beta = 2, alpha_u = 1) on the same particles.
    assert written["metrics"]["l1_rho"] == pytest.approx(python["metrics"]["l1_rho"], rel=0.1)
