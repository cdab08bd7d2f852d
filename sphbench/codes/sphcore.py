"""The sphcore adapter: ``sphbench ic`` writes the case's initial conditions
and namelist, ``sphcore run.nml`` evolves them (bit for bit the Python run),
and the final snapshot is scored."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import sphbench
from sphbench.cases import Case
from sphbench.provenance import git_state
from sphbench.score import unscorable

NAME = "sphcore"
#: Environment variable naming the executable.
ENVIRONMENT = "SPHCORE"
_REPOSITORY = Path(sphbench.__file__).resolve().parents[1]


def find_executable(path: str | None = None) -> Path:
    """``path``, else $SPHCORE, else the newest build/*/sphcore of the
    repository (an editable install rebuilds it with the sources), else PATH."""
    from sphbench.codes import CodeError

    candidate = path or os.environ.get(ENVIRONMENT)
    if candidate:
        found = Path(candidate)
        if not (found.is_file() and os.access(found, os.X_OK)):
            raise CodeError(f"sphcore executable {str(found)!r} does not exist or cannot run")
        return found
    built = [p for p in _REPOSITORY.glob("build/*/sphcore") if p.is_file()
             and os.access(p, os.X_OK)]
    if built:
        return max(built, key=lambda p: p.stat().st_mtime)
    on_path = shutil.which("sphcore")
    if on_path:
        return Path(on_path)
    raise CodeError("no sphcore executable: give its path (--code-path) or set $SPHCORE")


def mpirun_command(executable: Path, param_file: str | Path, ranks: int | None) -> list[str]:
    """The command that runs sphcore on ``ranks`` MPI processes (``mpirun -np
    ranks``, oversubscribed: more ranks than cores is allowed), or sphcore
    alone when ``ranks`` is None."""
    from sphbench.codes import CodeError

    if ranks is None:
        return [str(executable), str(param_file)]
    if int(ranks) < 1:
        raise CodeError(f"ranks must be at least 1, not {ranks}")
    mpirun = shutil.which("mpirun")
    if mpirun is None:
        raise CodeError("--ranks needs mpirun (Debian: openmpi-bin), which is not on PATH")
    return [mpirun, "--oversubscribe", "-np", str(int(ranks)), str(executable), str(param_file)]


def mpirun_environment(env: dict) -> dict:
    """``env`` with what OpenMPI's mpirun needs to start as root (CI runs as root)."""
    return dict(env, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")


def unsupported(case: Case, dim: int) -> str | None:
    """Why sphcore's run of the case cannot be scored, or None (on any
    number of MPI ranks: sphcore distributes everything it runs)."""
    if not float(case.parameters["t_end"]) > 0.0:
        return "t_end = 0: it analyses the initial state, there is nothing to run"
    return unscorable(case, dim)


def run(case: Case, dim: int, resolution: int, overrides: dict, work: Path, executable: Path,
        threads: int | None, ranks: int | None = None):
    """``sphcore run.nml`` in ``work``; with ``ranks``, ``mpirun -np ranks
    sphcore run.nml`` (the same bits for any number of ranks)."""
    from sphbench.codes import CodeRun, CodeRunError
    from sphbench.ic_export import export

    export(case, work / "ic.hdf5", dim=dim, resolution=resolution, overrides=overrides,
           namelist=work / "run.nml")
    env = dict(os.environ)
    if threads is not None:
        env["OMP_NUM_THREADS"] = str(int(threads))
    if ranks is not None:
        env = mpirun_environment(env)
    done = subprocess.run(mpirun_command(executable, "run.nml", ranks), cwd=work, env=env,
                          capture_output=True, text=True)
    (work / "sphcore.log").write_text(done.stdout + done.stderr)
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["(no message)"])[-1]
        raise CodeRunError(f"sphcore exited with status {done.returncode}: {last}")
    steps = re.search(r"done: (\d+) steps", done.stdout)
    return CodeRun(work / "ic_final.hdf5", int(steps.group(1)) if steps else None)


def version(executable: Path) -> str:
    """sphcore is built from this repository: its package version and revision."""
    revision, dirty = git_state()
    if revision is None:
        return sphbench.__version__
    return f"{sphbench.__version__}+g{revision[:12]}{'.dirty' if dirty else ''}"
