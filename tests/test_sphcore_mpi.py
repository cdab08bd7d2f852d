"""sphcore over MPI ranks (``mpirun -np R sphcore``): the same bits as one process.

Each rank owns the particles of a range of Morton keys and receives a halo
of the others' particles before each step (fortran/mpi_domain.f90).  The
central check: for the catalogue's cases in 1D, 2D and 3D, every particle's
data in the final snapshot, the step count and the logged conserved totals
are identical for 1 to 4 ranks (oversubscribed on this machine's 2 cores)
and any number of threads, Newtonian and relativistic alike.  Self-gravity
is a distributed tree with the one-process tree's nodes and interaction
lists (each rank builds its cells and receives what its walk may open of
the others') and sums the potential energy exactly; the totals of what the GR
accretion radius removes are exact sums over the ranks too.  Every rank
holds all the sinks; the gas's pull on them and the sums over what they
accrete are exact sums over the ranks, so every rank moves them the same.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import h5py
import numpy as np
import pytest

from sphbench.cases import catalogue, load_case
from sphbench.cli import main as sphbench_main
from sphbench.codes.sphcore import mpirun_command, mpirun_environment
from test_sphcore import SPHCORE, TIMEOUT, write_namelist
from test_sphcore_production import sod

pytestmark = [
    pytest.mark.skipif(SPHCORE is None, reason="sphcore is not built"),
    pytest.mark.skipif(shutil.which("mpirun") is None,
                       reason="mpirun is not installed (Debian: openmpi-bin)"),
]

#: Cases of the default run: every dimension, open, periodic and mirror
#: boundaries, frozen particles, uniform gravity, a point explosion,
#: self-gravity (with kernel softening), self-gravity in an external
#: potential, special relativity in 1D and 2D, and general relativity (the
#: metric of a moving frame).  Sinks with gas and accretion have their own
#: test below; the accretion radius (Bondi) and point masses alone are in
#: the nightly tier (14 s and 21 s on three layouts).
QUICK = {("sod", 1), ("sod", 3), ("wall_shock", 3), ("sedov", 2), ("kh_triggered", 2),
         ("rayleigh_taylor", 2), ("evrard", 3), ("polytrope", 3), ("tidal_disruption", 3),
         ("sr_shock_tube_1", 1), ("sr_square", 2), ("sr_shock_tube_moving", 1)}
#: (ranks, threads per rank) against one process on one thread: the default
#: run's, and the nightly tier's (up to 8 ranks, and 2 threads per rank).
QUICK_LAYOUTS = ((2, 1), (3, 1), (4, 1))
NIGHTLY_LAYOUTS = ((1, 1),) + QUICK_LAYOUTS + ((8, 1), (2, 2), (4, 2))

#: Steps a case's comparison takes at least (t_end grows until it does).
MIN_STEPS = 5


def run_ranks(param_file: Path, ranks: int | None, threads: int = 1) -> subprocess.CompletedProcess:
    env = mpirun_environment(dict(os.environ, OMP_NUM_THREADS=str(threads)))
    return subprocess.run(mpirun_command(SPHCORE, param_file.name, ranks), capture_output=True,
                          text=True, env=env, cwd=param_file.parent, timeout=TIMEOUT)


def final_state(path: Path) -> dict:
    """The particle fields in ParticleID order, the sinks' and the restart record."""
    with h5py.File(path, "r") as f:
        group = f["PartType0"]
        order = np.argsort(group["ParticleIDs"][...], kind="stable")
        state = {name: group[name][...][order] for name in group}
        if "PartType5" in f:
            state.update({f"PartType5/{k}": v[...] for k, v in f["PartType5"].items()})
        state.update({f"RestartData/{k}": v for k, v in f["RestartData"].attrs.items()})
        state["Header/Time"] = f["Header"].attrs["Time"]
    return state


def assert_identical(got: dict, expected: dict, label: str) -> None:
    assert set(got) == set(expected), label
    for name, value in expected.items():
        if not np.array_equal(got[name], value):
            difference = np.max(np.abs(np.asarray(got[name], float) - np.asarray(value, float)))
            pytest.fail(f"{label}: {name} differs from one process (max |diff| {difference:.3e})")


def case_params(tmp_path: Path, name: str, dim: int, fraction: float = 0.05,
                sets: tuple[str, ...] = ()) -> Path:
    """`sphbench ic` for the case (3D at half its resolution), run to
    `fraction` of its t_end, logging every step and with a snapshot every
    other step."""
    case = load_case(name)
    resolution = case.default_resolution(dim) // (2 if dim == 3 else 1)
    t_end = fraction*float(case.parameters["t_end"])
    argv = ["ic", name, "--dim", str(dim), "--resolution", str(resolution),
            "--set", f"t_end={t_end!r}", *[f"--set={item}" for item in sets],
            "--out", str(tmp_path / "ic.h5"),
            "--namelist", str(tmp_path / "params.nml")]
    assert sphbench_main(argv) == 0
    text = (tmp_path / "params.nml").read_text()
    (tmp_path / "params.nml").write_text(text.replace(
        "\n/\n", "\n  log_every = 1\n  log_file = 'log.csv'\n  snapshot_every_steps = 2\n"
        "  snapshot_prefix = 'snap'\n/\n"))
    return tmp_path / "params.nml"


def run_and_keep(param_file: Path, ranks: int | None, threads: int = 1) -> tuple[dict, str]:
    """Final state and conserved-quantity log of a run."""
    result = run_ranks(param_file, ranks, threads)
    assert result.returncode == 0, f"ranks {ranks}: " + result.stdout[-1500:] + result.stderr[-1500:]
    directory = param_file.parent
    final = next(directory.glob("*final.hdf5"))
    return final_state(final), (directory / "log.csv").read_text()


def _catalogue():
    for case in catalogue():
        for dim in sorted(case.dims):
            if not float(case.parameters["t_end"]) > 0.0:
                continue
            if (case.name, dim) in QUICK:
                yield pytest.param(case.name, dim, QUICK_LAYOUTS, id=f"{case.name}-{dim}d")
            yield pytest.param(case.name, dim, NIGHTLY_LAYOUTS, id=f"{case.name}-{dim}d-all",
                               marks=pytest.mark.nightly)


@pytest.mark.parametrize("name, dim, layouts", list(_catalogue()))
def test_catalogue_case_is_the_same_bits_on_any_number_of_ranks(tmp_path, name, dim, layouts):
    """Every field of every snapshot (one each other step and the final one)
    and the log of conserved totals, against one process on one thread."""
    fraction = 0.05
    while True:
        param_file = case_params(tmp_path, name, dim, fraction)
        alone = run_ranks(param_file, None)
        assert alone.returncode == 0, alone.stderr
        expected = final_state(next(tmp_path.glob("*final.hdf5")))
        if int(expected["RestartData/Step"]) >= MIN_STEPS or fraction >= 1.0:
            break
        fraction = min(1.0, 4.0*fraction)
    expected_log = (tmp_path / "log.csv").read_text()
    assert int(expected["RestartData/Step"]) >= 2, f"{name}: too few steps"
    numbered = sorted(tmp_path.glob("snap_*.hdf5"))
    assert len(numbered) >= 2
    snapshots = {path.name: final_state(path) for path in numbered}
    for ranks, threads in layouts:
        for path in numbered:
            path.unlink()
        result = run_ranks(param_file, ranks, threads)
        label = f"{name}-{dim}d on {ranks} ranks x {threads} threads"
        assert result.returncode == 0, f"{label}: {result.stderr[-2000:]}"
        assert_identical(final_state(next(tmp_path.glob("*final.hdf5"))), expected, label)
        assert sorted(p.name for p in tmp_path.glob("snap_*.hdf5")) == sorted(snapshots)
        for file_name, state in snapshots.items():
            assert_identical(final_state(tmp_path / file_name), state, f"{label}, {file_name}")
        # Totals summed in ID order on rank 0: the same numbers as one process.
        assert (tmp_path / "log.csv").read_text() == expected_log, f"log, {label}"


def test_ranks_and_threads_together(tmp_path):
    """2 ranks x 2 threads and 3 ranks x 1 thread against 1 x 1."""
    particles, options = sod(3, 24, pairs_per_thread=0.0)
    from test_sphcore import prepare
    param_file = prepare(tmp_path, particles, options, 0.02)
    expected = final_state(_run(param_file, None, 1))
    for ranks, threads in ((2, 2), (3, 1), (1, 2)):
        assert_identical(final_state(_run(param_file, ranks, threads)), expected,
                         f"{ranks} ranks x {threads} threads")


def _run(param_file: Path, ranks: int | None, threads: int) -> Path:
    result = run_ranks(param_file, ranks, threads)
    assert result.returncode == 0, result.stderr[-2000:]
    return param_file.parent / "final.hdf5"


def test_restart_on_another_number_of_ranks_continues_bit_for_bit(tmp_path):
    """Snapshots written on 3 ranks, restarted on 2 (and on one process):
    the end is that of the uninterrupted run on one process."""
    particles, options = sod(2, 32, av_switch="cullen-dehnen", cond_switch="price2008",
                             alpha_min=0.05)
    from test_sphcore import option_entries, prepare
    prepare(tmp_path, particles, options, 0.1)
    entries = dict(option_entries(options), ic_file="ic.hdf5", output_file="final.hdf5",
                   t_end=0.1, snapshot_interval=0.03125, snapshot_prefix="snap")
    param_file = write_namelist(tmp_path / "run.nml", entries)
    expected = final_state(_run(param_file, None, 1))
    final_state(_run(param_file, 3, 1))
    middle = tmp_path / "snap_0002.hdf5"
    assert middle.exists()
    restart = dict(entries, ic_file=middle.name, output_file="restarted.hdf5", restart=True,
                   snapshot_prefix="again")
    restart_file = write_namelist(tmp_path / "restart.nml", restart)
    for ranks in (2, None):
        result = run_ranks(restart_file, ranks)
        assert result.returncode == 0, result.stderr[-2000:]
        assert_identical(final_state(tmp_path / "restarted.hdf5"), expected,
                         f"restart on {ranks} ranks")


def test_relativistic_restart_on_another_number_of_ranks_continues_bit_for_bit(tmp_path):
    """A special-relativistic tube's snapshot written on 3 ranks (S and
    epsilon travel with the particles), restarted on 2 ranks and on one
    process: the end is that of the uninterrupted run on one process."""
    param_file = case_params(tmp_path, "sr_shock_tube_1", 1, fraction=0.1)
    expected = final_state(_run_to(param_file, None, "ic_final.hdf5"))
    assert int(expected["RestartData/Step"]) >= 8
    _run_to(param_file, 3, "ic_final.hdf5")
    middle = sorted(tmp_path.glob("snap_*.hdf5"))[1]
    text = param_file.read_text().replace("ic_file = 'ic.h5'", f"ic_file = '{middle.name}'")
    text = text.replace("output_file = 'ic_final.hdf5'", "output_file = 'restarted.hdf5'")
    text = text.replace("snapshot_prefix = 'snap'", "snapshot_prefix = 'again'\n  restart = .true.")
    restart_file = tmp_path / "restart.nml"
    restart_file.write_text(text)
    for ranks in (2, None):
        assert_identical(final_state(_run_to(restart_file, ranks, "restarted.hdf5")), expected,
                         f"relativistic restart on {ranks} ranks")


def _run_to(param_file: Path, ranks: int | None, output: str) -> Path:
    result = run_ranks(param_file, ranks)
    assert result.returncode == 0, result.stderr[-2000:]
    return param_file.parent / output


def test_input_error_ends_every_rank_with_one_message(tmp_path):
    param_file = write_namelist(tmp_path / "run.nml", {"ic_file": "missing.hdf5",
                                                       "output_file": "final.hdf5",
                                                       "t_end": 0.1})
    alone = run_ranks(param_file, None)
    result = run_ranks(param_file, 3)
    assert alone.returncode == 2 and result.returncode == 2, result.stderr
    message = [line for line in result.stderr.splitlines() if line.startswith("sphcore: error:")]
    assert message == [line for line in alone.stderr.splitlines()
                       if line.startswith("sphcore: error:")]


def test_failing_particle_on_one_rank_ends_every_rank(tmp_path):
    """A non-finite energy in the initial conditions: the exit status and
    message (naming the particle by its ID) of the single-process run."""
    particles, options = sod(1, 200)
    particles.u[90] = np.nan
    from test_sphcore import prepare
    param_file = prepare(tmp_path, particles, options, 0.05)
    alone = run_ranks(param_file, None)
    assert alone.returncode == 2
    expected = [line for line in alone.stderr.splitlines() if "error:" in line]
    assert expected and "particle 91" in expected[0], alone.stderr
    for ranks in (2, 4):
        result = run_ranks(param_file, ranks)
        assert result.returncode == 2, result.stderr
        assert [line for line in result.stderr.splitlines() if "error:" in line] == expected
        assert not (tmp_path / "final.hdf5").exists()


def test_sinks_with_gas_and_accretion_are_the_same_bits_on_any_number_of_ranks(tmp_path):
    """A rotating cloud with self-gravity falling onto two sinks that accrete,
    in an external point mass (tests/test_sphcore_gravity.py): gas, sinks
    (PartType5) and the log on 2 and 3 ranks are one process's, and the
    sinks did accrete."""
    from test_sphcore_gravity import _cloud_and_sinks, _write
    particles, sinks, options = _cloud_and_sinks(n=400, seed=6)
    param_file = _write(tmp_path, particles, sinks, options, 0.1, log_every=1,
                        log_file="log.csv")
    expected = final_state(_run(param_file, None, 1))
    expected_log = (tmp_path / "log.csv").read_text()
    accreted = int(expected_log.strip().splitlines()[-1].split(",")[-1])
    assert accreted >= 10 and len(expected["Masses"]) == particles.n - accreted
    for ranks, threads in ((2, 1), (3, 1), (2, 2)):
        label = f"sinks on {ranks} ranks x {threads} threads"
        assert_identical(final_state(_run(param_file, ranks, threads)), expected, label)
        assert (tmp_path / "log.csv").read_text() == expected_log, label


def test_symmetric_steps_are_the_same_bits_on_three_ranks(tmp_path):
    """Time-symmetric steps (symmetric_steps = 1): every rank takes the trial
    step from its copy of the state and the ranks agree on its end's time-step
    limits, so the run with gas, self-gravity and accreting sinks is one
    process's."""
    from test_sphcore_gravity import _cloud_and_sinks, _write
    particles, sinks, options = _cloud_and_sinks(n=300, seed=6)
    param_file = _write(tmp_path, particles, sinks, options.with_(symmetric_steps=1), 0.06,
                        log_every=1, log_file="log.csv")
    expected = final_state(_run(param_file, None, 1))
    expected_log = (tmp_path / "log.csv").read_text()
    assert_identical(final_state(_run(param_file, 3, 1)), expected, "symmetric, 3 ranks")
    assert (tmp_path / "log.csv").read_text() == expected_log


def test_best_scheme_is_the_same_bits_on_three_ranks(tmp_path):
    """The `best` scheme (C6, matrix gradients, pressure volumes X = P^k,
    reconstruction) on Gresho-Chan: pressure volumes read the halo's
    pressures, and the initial conditions hold none, so the first evaluation
    takes the preliminary density pass over the ranks."""
    param_file = case_params(tmp_path, "gresho", 2, fraction=0.02, sets=("scheme=best",))
    assert "volume = 'pressure'" in param_file.read_text()
    alone = run_ranks(param_file, None)
    assert alone.returncode == 0, alone.stderr
    expected = final_state(next(tmp_path.glob("*final.hdf5")))
    assert int(expected["RestartData/Step"]) >= 3
    result = run_ranks(param_file, 3)
    assert result.returncode == 0, result.stderr[-2000:]
    assert_identical(final_state(next(tmp_path.glob("*final.hdf5"))), expected, "best, 3 ranks")


def test_run_command_with_ranks_scores_the_same_run(tmp_path):
    """`sphbench run CASE --ranks 2` goes through mpirun and scores the same
    metrics as the single-process sphcore run."""
    from sphbench.codes import run_with_code
    case = load_case("sod")
    alone = run_with_code(case, 1, "sphcore", resolution=200)
    assert sphbench_main(["run", "sod", "--dim", "1", "--resolution", "200", "--ranks", "2",
                          "--out", str(tmp_path)]) in (0, 1)
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["code"] == "sphcore" and result["ranks"] == 2
    assert result["metrics"] == alone["metrics"] and result["steps"] == alone["steps"]
    # The run was distributed: sphcore's report of its two ranks.
    assert "2 ranks: halo per rank per step" in (tmp_path / "sphcore" / "sphcore.log").read_text()


def test_suite_units_with_ranks_cover_what_sphcore_runs():
    """sphcore distributes everything it runs: --ranks leaves no case out."""
    from sphbench.suite import work_units
    units = work_units("nightly", codes=["sphcore"], ranks=3)
    names = {(unit.case, unit.dim) for unit in units}
    assert all(unit.ranks == 3 for unit in units)
    alone = {(unit.case, unit.dim) for unit in work_units("nightly", codes=["sphcore"])}
    assert names == alone
    assert {("sod", 3), ("polytrope", 3), ("tidal_disruption", 3), ("sr_square", 2)} <= names


def test_balancing_changes_no_bit(tmp_path):
    """balance_threshold = 1 balances the key ranges every 10 steps (the
    slowest rank is never faster than the mean): the run still gives the
    single-process bits, and says how often it balanced."""
    particles, options = sod(2, 48)
    from test_sphcore import option_entries, prepare
    prepare(tmp_path, particles, options, 0.15)
    entries = dict(option_entries(options), ic_file="ic.hdf5", output_file="final.hdf5",
                   t_end=0.15, balance_threshold=1.0)
    param_file = write_namelist(tmp_path / "run.nml", entries)
    expected = final_state(_run(param_file, None, 1))
    assert int(expected["RestartData/Step"]) >= 25
    result = run_ranks(param_file, 3)
    assert result.returncode == 0, result.stderr[-2000:]
    balancings = int(re.search(r"(\d+) balancings", result.stdout).group(1))
    assert balancings >= 2, result.stdout[-1000:]
    assert_identical(final_state(tmp_path / "final.hdf5"), expected, "balanced every 10 steps")


@pytest.mark.parametrize("ranks", [3, 4])
def test_first_balance_shares_the_particles_equally(tmp_path, ranks):
    """The first balance weighs every particle alike: the key bounds, found
    by bisection over the ranks' own keys (no rank gathers them all), give
    each rank N / ranks particles to within one (the tube starts at rest, so
    a run of one short step ends with the first balance's shares)."""
    particles, options = sod(2, 48)
    from test_sphcore import prepare
    param_file = prepare(tmp_path, particles, options, 1e-9)
    result = run_ranks(param_file, ranks)
    assert result.returncode == 0, result.stderr[-2000:]
    shares = re.search(r"owned per rank at the end: fewest (\d+), most (\d+)", result.stdout)
    fewest, most = int(shares.group(1)), int(shares.group(2))
    assert most - fewest <= 1 and fewest == particles.n // ranks, result.stdout[-1000:]


#: The distributed gravity tree at a size where a rank's share is a fraction
#: of the set: (Evrard sphere's resolution, ranks, opening angle, largest
#: share of the others' particles a rank may receive).  Measured
#: (2026-12-24, one step):
#: evrard 24 (57764 particles) on 4 ranks, theta 0.5: 19620 (0.340), of
#: which the walk summed 10144 directly; on 3 ranks, theta 0.3: 37814
#: (0.655); on 2 ranks, theta 0.7: 15606 (0.270).  Gates 1.15 x those.
GRAVITY_TREES = [(24, 4, 0.5, 0.39), (24, 3, 0.3, 0.75), (24, 2, 0.7, 0.31)]


def _evrard_alone_and_on_ranks(tmp_path: Path, resolution: int, theta: float, t_end: float,
                               ranks: int) -> subprocess.CompletedProcess:
    """The Evrard sphere by `sphbench ic` at the opening angle, run on one
    process and on `ranks`: the ranks' final state must be one process's."""
    argv = ["ic", "evrard", "--dim", "3", "--resolution", str(resolution), "--set",
            f"t_end={t_end}", "--set", f"opening_angle={theta}", "--out", str(tmp_path / "ic.h5"),
            "--namelist", str(tmp_path / "params.nml")]
    assert sphbench_main(argv) == 0
    param_file = tmp_path / "params.nml"
    alone = run_ranks(param_file, None)
    assert alone.returncode == 0, alone.stderr[-2000:]
    expected = final_state(next(tmp_path.glob("*final.hdf5")))
    result = run_ranks(param_file, ranks)
    assert result.returncode == 0, result.stderr[-2000:]
    assert_identical(final_state(next(tmp_path.glob("*final.hdf5"))), expected,
                     f"evrard on {ranks} ranks, theta {theta}")
    return result


@pytest.mark.parametrize("resolution, ranks, theta, share", GRAVITY_TREES,
                         ids=[f"evrard-{g[0]}-{g[1]}ranks-theta{g[2]}" for g in GRAVITY_TREES])
def test_distributed_gravity_tree_gives_one_process_forces(tmp_path, resolution, ranks, theta,
                                                           share):
    """Each rank builds the cells it owns and receives of the others' only
    what its walk may open (fortran/gravity_mpi.f90): the state after a step
    is one process's, bit for bit, and no rank receives more than `share` of
    the others' particles."""
    result = _evrard_alone_and_on_ranks(tmp_path, resolution, theta, 0.01, ranks)
    line = re.search(r"particle records received mean (\d+), largest (\d+) \(of (\d+) particles\)"
                     r", summed directly mean (\d+)", result.stdout)
    assert line, result.stdout[-1500:]
    largest, total, used = int(line.group(2)), int(line.group(3)), int(line.group(4))
    assert largest <= share*total, f"a rank received {largest} of {total} particles"
    # What was sent covers what the walk summed, and is not all of it.
    assert 0 < used < int(line.group(1))


def test_direct_summation_is_one_process_sum_on_three_ranks(tmp_path):
    """opening_angle = 0 sums every pair directly: every node is opened for
    every rank, and the result is still one process's."""
    result = _evrard_alone_and_on_ranks(tmp_path, 6, 0.0, 0.02, 3)
    line = re.search(r"particle records received mean (\d+), largest (\d+) \(of (\d+)",
                     result.stdout)
    # Every rank receives every particle of the others.
    assert int(line.group(2)) > 0.6*int(line.group(3))


def test_more_ranks_than_particles(tmp_path):
    """19 particles on 22 ranks: ranks without particles take part in every
    exchange and reduction, and the result is still one process's."""
    particles, options = sod(1, 20)
    assert particles.n < 22
    from test_sphcore import prepare
    param_file = prepare(tmp_path, particles, options, 0.05)
    expected = final_state(_run(param_file, None, 1))
    result = run_ranks(param_file, 22)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "IEEE" not in result.stderr
    assert_identical(final_state(tmp_path / "final.hdf5"), expected, "22 ranks, 19 particles")
