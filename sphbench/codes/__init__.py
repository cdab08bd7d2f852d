"""Code adapters: a catalogue case run by an SPH code's own executable and
scored with the case's analysis (:mod:`sphbench.score`).

One small module per code (``sphcore``, ``swift``, ``phantom``); each offers
``find_executable(path)`` (the path given, else its environment variable,
else where it is usually built or installed), ``unsupported(case, dim)``
(why a case cannot be run by it, or None), ``run(...)`` (write the case's
initial conditions and parameters in the code's formats, run it, return
the final snapshot and the number of steps) and ``version(executable)``.
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from sphbench.cases import Case
from sphbench.codes import phantom, sphcore, swift
from sphbench.runner import write_json_atomic
from sphbench.score import score

ADAPTERS = {"phantom": phantom, "sphcore": sphcore, "swift": swift}


class CodeError(ValueError):
    """A code that is not known or not found, or a case it cannot run."""


class CodeRunError(RuntimeError):
    """The code ran and failed (its exit status and last words)."""


@dataclass
class CodeRun:
    """What an adapter's run left: the final snapshot and the steps it took."""

    snapshot: Path
    steps: int | None


def adapter(name: str):
    try:
        return ADAPTERS[name]
    except KeyError:
        raise CodeError(f"unknown code {name!r}; known: {', '.join(sorted(ADAPTERS))}") from None


def run_with_code(case: Case, dim: int, code: str, resolution: int | None = None,
                  overrides: dict | None = None, out_dir: str | os.PathLike | None = None,
                  threads: int | None = None, executable: str | None = None,
                  keep_state: bool = False, ranks: int | None = None) -> dict:
    """Run ``case`` with ``code`` and score its final snapshot: the result of
    ``run_case`` with the code's name, version and executable added (and, with
    ``keep_state``, the snapshot's state under "simulation").  ``ranks``:
    MPI processes (sphcore only)."""
    module = adapter(code)
    if ranks is not None and code != "sphcore":
        raise CodeError(f"--ranks is for sphcore, not {code}")
    reason = module.unsupported(case, dim)
    if reason:
        raise CodeError(f"{code} cannot run case {case.name!r} in {dim}-D: {reason}")
    program = module.find_executable(executable)
    resolution = case.default_resolution(dim) if resolution is None else int(resolution)
    with tempfile.TemporaryDirectory(prefix=f"sphbench-{code}-") as scratch:
        work = Path(out_dir) / code if out_dir is not None else Path(scratch)
        work.mkdir(parents=True, exist_ok=True)
        start = time.perf_counter()
        if ranks is None:
            run = module.run(case, dim, resolution, overrides or {}, work, program, threads)
        else:
            run = module.run(case, dim, resolution, overrides or {}, work, program, threads,
                             ranks=ranks)
        wall = time.perf_counter() - start
        result = score(case, run.snapshot, dim, resolution=resolution, overrides=overrides,
                       keep_state=keep_state)
    n_gas = result["n_gas"]
    result.update(code=code, code_version=module.version(program), executable=str(program),
                  steps=run.steps, wall_time_s=wall, threads=threads, ranks=ranks,
                  particle_updates_per_s=(n_gas * run.steps / wall
                                          if run.steps and wall > 0 else None))
    if out_dir is not None:
        write_json_atomic(Path(out_dir) / "result.json",
                          {k: v for k, v in result.items() if k != "simulation"})
    return result
