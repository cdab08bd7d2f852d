"""Bad input is a clear error naming the problem, and the process survives."""

import math
import re
import subprocess
import sys
import time

import numpy as np
import pytest

from sphbench.cases import CaseError, load_case
from sphbench.core import Options, Particles, Simulation, SphError, SphInputError


def _box(n=32, **changes):
    x = (np.arange(n) + 0.5) / n
    p = Particles.create(x, np.zeros(n), 1.0 / n, 1.0, 1.0, eta=1.2)
    settings = {"ndim": 1, "boundary": ("periodic", "open", "open")}
    settings.update(changes)
    return p, Options(**settings)


@pytest.mark.parametrize("changes,pattern", [
    ({"kernel": "M7"}, "unknown kernel 'M7'"),
    ({"eta": 0.0}, "eta must be positive"),
    ({"eta": -1.2}, "eta must be positive"),
    ({"eta": math.nan}, "eta must be positive"),
    ({"gamma": 1.0}, "gamma must be > 1"),
    ({"gamma": 0.5}, "gamma must be > 1"),
    ({"courant": 0.0}, "courant must be positive"),
    ({"alpha_min": 2.0}, "alpha_min <= alpha_max"),
    ({"av_switch": "magic"}, "unknown viscosity switch 'magic'"),
    ({"cond_signal": "sqrt"}, "unknown cond_signal 'sqrt'"),
    ({"formulation": "best"}, "unknown formulation 'best'"),
    ({"boundary": ("periodic", "walls", "open")}, "unknown boundary 'walls'"),
])
def test_invalid_options(changes, pattern):
    p, o = _box(**changes)
    with pytest.raises(SphInputError, match=pattern):
        Simulation(p, o)


def test_no_particles():
    with pytest.raises(SphInputError, match="N >= 1"):
        Particles.create(np.zeros((0, 1)), np.zeros((0, 1)), 1.0, 1.0, 1.0)


@pytest.mark.parametrize("field,value,pattern", [
    ("rho", math.nan, "particle 5: density must be positive"),
    ("rho", -1.0, "particle 5: density must be positive"),
    ("rho", 0.0, "particle 5: density must be positive"),
    ("u", math.nan, "particle 5: internal energy must be non-negative"),
    ("u", -0.1, "particle 5: internal energy must be non-negative"),
    ("mass", 0.0, "particle 5: mass must be positive"),
    ("h", math.inf, "particle 5: smoothing length must be positive"),
])
def test_unphysical_initial_conditions(field, value, pattern):
    p, o = _box()
    getattr(p, field)[4] = value
    with pytest.raises(SphInputError, match=pattern):
        Simulation(p, o)


def test_nan_position():
    p, o = _box()
    p.x[7, 0] = math.nan
    with pytest.raises(SphInputError, match="particle 8: position is not finite"):
        Simulation(p, o)


def test_coincident_particles():
    p, o = _box()
    p.x[10] = p.x[11]
    with pytest.raises(SphInputError, match="coincides with another particle"):
        Simulation(p, o)


def test_time_step_collapse():
    p, o = _box(dt_min=1e-3)
    sim = Simulation(p, o)
    with pytest.raises(SphError, match="time step collapse"):
        sim.step(1e-4)


def test_particles_and_options_disagree_on_dimension():
    p, _ = _box()
    with pytest.raises(SphInputError, match="1-D but options say ndim=3"):
        Simulation(p, Options(ndim=3))


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "sphbench", *args], capture_output=True,
                          text=True, timeout=300)


def test_cli_unknown_set_key_exits_2_with_message():
    result = _cli("run", "sod", "--set", "gama=1.4")
    assert result.returncode == 2
    assert "unknown parameter 'gama'" in result.stderr
    assert "Traceback" not in result.stderr


def test_cli_bad_values_exit_2(tmp_path):
    for setting, pattern in (("kernel=M7", "unknown kernel 'M7'"),
                             ("eta=-1", "eta must be positive"),
                             ("gamma=1", "gamma must be > 1"),
                             ("eta=fast", "parameter 'eta' must be float")):
        result = _cli("run", "sod", "--set", setting)
        assert result.returncode == 2, setting
        assert pattern in result.stderr and "Traceback" not in result.stderr


def test_cli_unknown_case_and_malformed_file(tmp_path):
    result = _cli("run", "no-such-case")
    assert result.returncode == 2 and "no case 'no-such-case'" in result.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'bad'\nfamily = 'shock_tube'\n[parameters\n")
    result = _cli("run", str(bad))
    assert result.returncode == 2 and "malformed case file" in result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize("text,pattern", [
    ("name='x'\nfamily='nope'\n[parameters]\n[dim.1]\nresolution=10\n", "unknown problem family"),
    ("name='x'\nfamily='shock_tube'\n[parameters]\ngama=1.4\n[dim.1]\nresolution=10\n",
     "unknown parameter 'gama'"),
    ("name='x'\nfamily='shock_tube'\n[parameters]\n[dim.4]\nresolution=10\n", "dim.4"),
    ("name='x'\nfamily='shock_tube'\n[parameters]\n[dim.1]\nresolution=1.5\n", "resolution"),
    ("name='x'\nfamily='shock_tube'\n[parameters]\n", "missing required key 'dim'"),
    ("name='x'\nfamily='shock_tube'\ntier='weekly'\n[parameters]\n[dim.1]\nresolution=10\n",
     "tier must be one of quick, nightly, got 'weekly'"),
])
def test_malformed_case_files(tmp_path, text, pattern):
    path = tmp_path / "case.toml"
    path.write_text(text)
    with pytest.raises(CaseError, match=pattern):
        load_case(path)


@pytest.mark.parametrize("ndim,kernel,eta",
                         [(1, "M6", 1e6), (3, "M4", 4.0), (2, "WendlandC6", 20.0)])
def test_eta_implying_too_many_neighbours_is_an_error(ndim, kernel, eta):
    """eta = 1e6 once ran for minutes without a word (issue 21)."""
    with pytest.raises(SphInputError, match="eta too large: it implies about .* neighbours"):
        Options(ndim=ndim, kernel=kernel, eta=eta).configure()


def test_largest_eta_of_the_catalogue_is_allowed():
    """C6 at eta 2.2 in 3D (the `best` scheme): about 357 neighbours."""
    Options(ndim=3, kernel="WendlandC6", eta=2.2).configure()


@pytest.mark.parametrize("args", [
    ("run", "sod", "--dim", "1", "--resolution", "10000000000000"),
    ("run", "sod", "--dim", "3", "--resolution", "100000"),
    ("run", "polytrope", "--resolution", "5000"),
    ("run", "sr_square", "--resolution", "400000"),
    ("run", "sr_wall_shock", "--resolution", "10000000000000"),
    ("ic", "gresho", "--resolution", "1000000", "--out", "ic.hdf5"),
])
def test_resolution_beyond_memory_exits_2_before_allocating(args, tmp_path):
    """Once numpy's `Unable to allocate 36.4 TiB` (exit 1), or minutes of
    silence in 3D (issue 21): now the count and memory, before allocating."""
    start = time.monotonic()
    result = subprocess.run([sys.executable, "-m", "sphbench", *args], capture_output=True,
                            text=True, timeout=120, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert re.search(r"resolution \d+ in [123]-D asks for [0-9.e+]+ particles, which need",
                     result.stderr)
    assert "bytes each), but this machine has" in result.stderr
    assert "Traceback" not in result.stderr
    assert time.monotonic() - start < 60


@pytest.mark.parametrize("value", ["inf", "nan", "-1.0", "'soon'"])
def test_bad_t_end_exits_2(value):
    result = _cli("run", "sod", "--dim", "1", "--resolution", "40", "--set", f"t_end={value}")
    assert result.returncode == 2, result.stderr
    assert re.search(r"t_end'? must be a finite", result.stderr), result.stderr


@pytest.mark.parametrize("args,message", [
    (("suite", "--cases", "no_such_case"), "no case 'no_such_case'"),
    (("suite", "--cases", ","), "--cases needs at least one case name"),
    (("suite", "--cases", "kepler_binary_1000"), "run in the nightly tier only"),
    (("suite", "--jobs", "0", "--cases", "sod"), "--jobs must be at least 1"),
])
def test_bad_case_selection_exits_2(args, message):
    result = _cli(*args)
    assert result.returncode == 2, result.stderr
    assert message in result.stderr


def test_run_that_would_take_too_many_steps_is_refused():
    """gamma = 2^63 makes the sound speed 1e9 and the step 2.5e-12: 8e10 steps
    to t_end, which the fuzz test once waited on (issue 21)."""
    start = time.monotonic()
    result = _cli("run", "sod", "--dim", "1", "--resolution", "40",
                  "--set", "gamma=9223372036854775808")
    assert result.returncode == 1, result.stderr
    assert re.search(r"the time step collapsed to 2\.47e-12: about 8\.\de\+10 steps to "
                     r"reach t = 0\.2, more than max_steps = 10000000", result.stderr), \
        result.stderr
    assert time.monotonic() - start < 60
