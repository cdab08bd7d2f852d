"""Named schemes and the scheme comparison matrix."""

import json

import pytest

from sphbench import scheme_matrix
from sphbench.cases import CaseError, load_case
from sphbench.cli import main
from sphbench.ic_export import set_up
from sphbench.schemes import DIMENSION_OPTIONS, SCHEMES, scheme_options


def test_every_scheme_gives_valid_core_options():
    case = load_case("gresho")
    for name in SCHEMES:
        options = case.options(case.with_overrides({"scheme": name}), 2)
        options.configure()
        for key, value in SCHEMES[name].items():
            assert getattr(options, key) == value, (name, key)


def test_single_ingredient_departures():
    best = SCHEMES["best"]
    for name, key in (("best-stdgrad", "gradient"), ("best-stdvol", "volume")):
        differing = {k for k in best if SCHEMES[name][k] != best[k]}
        assert differing == {key}
    assert SCHEMES["standard"]["kernel"] == "M4" and SCHEMES["standard"]["alpha"] == 1.0


def test_explicit_parameters_win_over_the_scheme():
    case = load_case("sod")
    params = case.with_overrides({"scheme": "best", "eta": 1.8})
    assert params["kernel"] == "WendlandC6" and params["eta"] == 1.8
    # The case's physics stays.
    assert params["gamma"] == case.parameters["gamma"]


def test_a_scheme_can_choose_its_options_per_dimension(tmp_path):
    case = load_case("sod")                       # scheme = "shock": M4 in 1D only
    assert [case.with_overrides({}, dim)["kernel"] for dim in (1, 2, 3)] == ["M4", "M6", "M6"]
    assert case.parameters["kernel"] == "M6"      # without a dimension: the scheme's entry
    # An explicit value wins in every dimension; another scheme brings its own.
    assert case.with_overrides({"kernel": "M5"}, 1)["kernel"] == "M5"
    assert case.with_overrides({"scheme": "best"}, 1)["kernel"] == "WendlandC6"
    assert case.with_overrides({"scheme": "shock"}, 1)["kernel"] == "M4"
    # So does a key the case file sets after its scheme.
    path = tmp_path / "sod_kernel.toml"
    path.write_text(case.path.read_text().replace('scheme = "shock"',
                                                  'scheme = "shock"\nkernel = "M5"'))
    assert load_case(path).with_overrides({}, 1)["kernel"] == "M5"
    # What runs (and what sphcore's namelist gets) is the dimension's value.
    assert set_up("sod", dim=1, resolution=64).options.kernel == "M4"
    assert set_up("sod", dim=2, resolution=20).options.kernel == "M6"


def test_dimension_options_name_known_schemes_and_options():
    options = load_case("gresho").options({}, 2)
    for name, by_dim in DIMENSION_OPTIONS.items():
        assert name in SCHEMES
        for dim, values in by_dim.items():
            assert dim in (1, 2, 3)
            for key, value in values.items():
                assert key in SCHEMES[name], (name, key)
                assert type(getattr(options, key)) is type(value), (name, key)


def test_unknown_scheme_is_a_case_error():
    with pytest.raises(CaseError, match="unknown scheme 'bestest'"):
        load_case("sod").with_overrides({"scheme": "bestest"})
    with pytest.raises(ValueError, match="unknown scheme"):
        scheme_options("nope")


def test_a_case_file_can_select_a_scheme(tmp_path):
    text = (load_case("sine_advection").path.read_text()
            .replace("[parameters]", '[parameters]\nscheme = "best"'))
    path = tmp_path / "sine_best.toml"
    path.write_text(text)
    case = load_case(path)
    assert case.parameters["gradient"] == "matrix"
    # Keys the file sets after the scheme win (the file's kernel here).
    assert case.parameters["kernel"] == "M6"


def test_plan_rejects_unknown_names():
    with pytest.raises(ValueError, match="unknown scheme"):
        scheme_matrix.plan(schemes=["fastest"])
    with pytest.raises(ValueError, match="not in the matrix"):
        scheme_matrix.plan(cases=["sod_cubic"])
    quick = scheme_matrix.plan(cases=["gresho"], tier="quick")
    assert [r[2] for r in quick] == list(SCHEMES) and {r[3] for r in quick} == {32}
    assert len(scheme_matrix.plan(cases=["gresho"])) == 3 * len(SCHEMES)


def test_small_matrix_end_to_end(tmp_path, monkeypatch):
    """Two tiny cases through the whole command: runs, fits, claims, figures."""
    cases = tmp_path / "cases"
    cases.mkdir()
    (cases / "gresho.toml").write_text(
        (load_case("gresho").path.read_text()
         .replace("t_end = 1.0", "t_end = 0.02")
         .replace("resolution = 32", "resolution = 12")
         .replace("resolutions = [32, 64, 128]", "resolutions = [10, 12, 14]")))
    (cases / "broken.toml").write_text(
        (load_case("gresho").path.read_text()
         .replace('name = "gresho"', 'name = "broken"')
         .replace("resolution = 32", "resolution = 12")
         .replace("t_end = 1.0", "t_end = 0.02\ncourant = 1e-9\ndt_min = 1e-3")))
    monkeypatch.setenv("SPHBENCH_CASES", str(cases))
    monkeypatch.setattr(scheme_matrix, "MATRIX_CASES",
                        [("gresho", 2, ("l1_vphi",)), ("broken", 2, ("l1_vphi",))])
    out = tmp_path / "matrix"
    status = main(["schemes", "--out", str(out), "--schemes", "standard", "best",
                   "--jobs", "2"])
    assert status == 1     # the broken case failed, and was recorded
    matrix = json.loads((out / "matrix.json").read_text())
    broken = matrix["cases"]["broken-2d"]["schemes"]["best"]["runs"][0]
    assert "time step collapsed" in broken["error"]
    gresho = matrix["cases"]["gresho-2d"]["schemes"]
    assert [r["resolution"] for r in gresho["best"]["runs"]] == [10, 12, 14]
    assert "order" in gresho["best"]["orders"]["l1_vphi"]
    assert {c["claim"].split(":")[0] for c in matrix["claims"]} == {"Gresho-Chan",
                                                                    "Gresho-Chan at resolution 14"}
    text = (out / "matrix.md").read_text()
    assert "| l1_vphi | order |" in text and "gresho_vphi.png" in text
    assert (out / "gresho_vphi.png").stat().st_size > 10_000

    # Resuming: finished runs are kept, only the failed ones run again.
    lines = []
    main_matrix = scheme_matrix.run_matrix(out, schemes=["standard", "best"], jobs=1,
                                           progress=lines.append, reuse=True)
    assert lines[0] == f"reusing 6 finished run(s) from {out / 'runs'}"
    assert len(lines) == 1 + 6      # the six broken runs again
    again = main_matrix["cases"]["gresho-2d"]["schemes"]["best"]["runs"]
    assert [r["metrics"] for r in again] == [r["metrics"] for r in gresho["best"]["runs"]]

    # A finished run whose parameters no longer match the case is run again,
    # never reused (here the case file changed its binning since).
    (cases / "gresho.toml").write_text(
        (cases / "gresho.toml").read_text().replace("[parameters]", "[parameters]\nbins = 7"))
    lines = []
    scheme_matrix.run_matrix(out, cases=["gresho"], schemes=["standard", "best"], jobs=1,
                             progress=lines.append, reuse=True)
    assert lines[0].startswith("running again 6 finished run(s) whose parameters changed: ")
    assert "gresho 2D best r10 (bins: 20 -> 7)" in lines[0]
    assert len(lines) == 1 + 6
    rerun = json.loads((out / "runs" / "gresho-2d-best-r10" / "result.json").read_text())
    assert rerun["parameters"]["bins"] == 7


@pytest.fixture(scope="module")
def gresho_matrix(tmp_path_factory):
    """Gresho-Chan at 32, 64, 128 for standard and best (about 25 min on 2 cores)."""
    out = tmp_path_factory.mktemp("gresho_matrix")
    return scheme_matrix.run_matrix(out, cases=["gresho"], schemes=["standard", "best"],
                                    jobs=2, progress=None)


@pytest.mark.nightly
def test_gresho_best_converges_at_first_order_per_particle(gresho_matrix):
    """Measured 2026-12-14 (best with its floor alpha_min = 0.25): per-particle
    L1(v_phi) 3.79e-2, 1.89e-2, 8.52e-3 at 32, 64, 128, order 1.08 +- 0.04
    (without the floor: 4.9e-2, 3.2e-2, 2.5e-2, order 0.48, the particle
    scatter limiting it).  The lecture's bound, order >= 1."""
    best = gresho_matrix["cases"]["gresho-2d"]["schemes"]["best"]["orders"]
    assert best["l1_vphi"]["order"] >= 1.0


@pytest.mark.nightly
def test_gresho_best_binned_profile_converges_and_beats_standard(gresho_matrix):
    """Measured 2026-12-14: binned order 1.01 +- 0.08 (standard 0.36; without
    best's floor 1.28); per-particle L1 ratio best / standard at 128 = 0.063,
    the lecture's claim being <= 1/5."""
    block = gresho_matrix["cases"]["gresho-2d"]["schemes"]
    assert block["best"]["orders"]["l1_vphi_binned"]["order"] >= 1.0
    best = block["best"]["runs"][-1]["metrics"]["l1_vphi"]
    standard = block["standard"]["runs"][-1]["metrics"]["l1_vphi"]
    assert best <= standard / 5


@pytest.fixture(scope="module")
def contact_metrics():
    """The unequal-mass contact (4 : 1 masses on one lattice) with every scheme
    at its default resolution (about 10 s on one thread)."""
    from sphbench.runner import run_case
    case = load_case("contact_unequal_mass")
    return {scheme: run_case(case, 2, threads=1, overrides={"scheme": scheme})["metrics"]
            for scheme in SCHEMES}


def test_pressure_volumes_remove_the_unequal_mass_contact_blip(contact_metrics):
    """Measured 2026-12-14 (max |P - P0| / P0 at t = 0): standard 0.468, best-stdvol
    0.669, best and best-stdgrad 1.10e-4 (the uniform lattice density error of
    Wendland C6 at eta = 2.2, on every particle).  Bounds: 3x below the smallest
    m/rho blip and 9x above the X = P^k value."""
    for scheme in ("standard", "best-stdvol"):
        assert contact_metrics[scheme]["pressure_blip_initial"] > 0.3, scheme
    for scheme in ("best", "best-stdgrad"):
        assert contact_metrics[scheme]["pressure_blip_initial"] < 1e-3, scheme


@pytest.mark.xfail(strict=True, reason="measured 2026-12-14: best's L1 of (P - P0)/P0 at t = 1 "
                   "is 0.134 (largest blip 0.86, 16 % of the dense phase outside the square; 0.137 "
                   "before best's alpha_min floor): "
                   "the Price (2008) conductivity, v_sig = sqrt(|P_a - P_b| / rho), acts on the "
                   "step in u that pressure volumes need, starting from a 1e-4 difference in P, "
                   "and grows into a blip; with alpha_u = 0 (next test) or with the linear signal "
                   "speed (best-lincond, below) P stays uniform")
def test_best_keeps_the_unequal_mass_contact_in_equilibrium(contact_metrics):
    assert contact_metrics["best"]["l1_P"] < 1e-3


def test_best_without_conductivity_keeps_the_unequal_mass_contact_in_equilibrium():
    """Measured 2026-12-14 with alpha_u = 0: l1_P = 1.0956e-4 (the uniform offset,
    unchanged from t = 0), v_rms = 2.5e-14 c_out, no dense phase outside.  Bounds:
    l1_P + 20 %, v_rms at round-off (1e-12)."""
    from sphbench.runner import run_case
    metrics = run_case(load_case("contact_unequal_mass"), 2, threads=1,
                       overrides={"scheme": "best", "alpha_u": 0.0})["metrics"]
    assert metrics["l1_P"] < 1.315e-4
    assert metrics["v_rms"] < 1e-12
    assert metrics["dense_outside_fraction"] == 0.0


def test_best_with_the_linear_conductivity_signal_keeps_the_contact(contact_metrics):
    """best-lincond: best with cond_signal = "linear" (conductivity on, alpha_u = 1
    under the Price switch).  Measured 2026-12-14: l1_P = 1.0956e-4 (the offset
    of t = 0), v_rms 2.8e-10 c_out, no dense phase outside.  Bounds: l1_P + 20 %,
    v_rms 1e-9 (conduction at round-off pressure differences, finite gain)."""
    metrics = contact_metrics["best-lincond"]
    assert metrics["l1_P"] < 1.315e-4
    assert metrics["v_rms"] < 1e-9
    assert metrics["dense_outside_fraction"] == 0.0


def test_matrix_checks_the_unequal_mass_contact_claims(contact_metrics):
    entries = [{"case": "contact_unequal_mass", "dim": 2, "scheme": scheme, "resolution": 32,
                "metrics": metrics, "n_gas": 1024, "steps": 1, "wall_time_s": 1.0,
                "run_dir": "nowhere"} for scheme, metrics in contact_metrics.items()]
    claims = {c["claim"]: c for c in scheme_matrix.assemble(entries, list(SCHEMES))["claims"]}
    no_blip = claims["Unequal-mass contact: best starts with max abs(P - P0) / P0 <= 1e-3 "
                     "(no blip)"]
    assert no_blip["holds"] and no_blip["value"] < 1e-3
    # Measured 0.134 at t = 1: the conductivity (see the xfail above).
    kept = claims["Unequal-mass contact: best keeps L1 of (P - P0) / P0 <= 1e-3 at t_end"]
    assert not kept["holds"] and kept["value"] > 1e-3
    linear = claims["Unequal-mass contact: best-lincond keeps L1 of (P - P0) / P0 <= 1e-3 "
                    "at t_end"]
    assert linear["holds"]
