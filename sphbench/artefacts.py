"""Per-run HDF5 artefacts beside the history: for each case, ``profiles.h5``
(particle profiles against the exact solution, the family's time series,
the convergence study) and the final snapshot in the SWIFT/GADGET layout.

Files are written under a temporary name and renamed, so a killed nightly
never leaves a truncated artefact under its final name.
"""

from __future__ import annotations

import os
from pathlib import Path

import h5py
import numpy as np

from sphbench.history import case_key
from sphbench.snapshot import write_snapshot

PROFILES_FILE = "profiles.h5"
SNAPSHOT_FILE = "snapshot_final.h5"


def case_directory(run_directory: Path, case: str, dim: int, code: str | None = None) -> Path:
    return Path(run_directory) / case_key(case, dim, code)


def write_case_artefacts(run_directory: Path, entry: dict) -> Path | None:
    """Write what ``entry`` carries; returns the case's directory (None for
    an entry without results, e.g. a crashed case)."""
    if "metrics" not in entry:
        return None
    directory = case_directory(run_directory, entry["case"], entry["dim"], entry.get("code"))
    directory.mkdir(parents=True, exist_ok=True)
    temporary = directory / f".{PROFILES_FILE}.tmp{os.getpid()}"
    try:
        with h5py.File(temporary, "w") as f:
            f.attrs["case"] = entry["case"]
            f.attrs["dim"] = entry["dim"]
            f.attrs["status"] = entry["status"]
            profiles = f.create_group("profiles")
            for name, values in entry.get("profiles", {}).items():
                profiles.create_dataset(name, data=np.asarray(values, dtype=np.float64))
            series = f.create_group("time_series")
            for name, values in entry.get("time_series", {}).items():
                series.create_dataset(name, data=np.asarray(values, dtype=np.float64))
            study = entry.get("convergence")
            if study:
                group = f.create_group("convergence")
                good = [r for r in study["runs"] if "error" not in r]
                group.create_dataset("resolution", data=np.array(
                    [r["resolution"] for r in good], dtype=np.int64))
                for metric in (good[0]["metrics"] if good else {}):
                    group.create_dataset(metric, data=np.array(
                        [r["metrics"][metric] for r in good], dtype=np.float64))
        os.replace(temporary, directory / PROFILES_FILE)
    finally:
        if temporary.exists():
            temporary.unlink()
    state = entry.get("final_state")
    if state is not None:
        write_snapshot(directory / SNAPSHOT_FILE, state["particles"], state["time"],
                       state["parameters"], state["box"],
                       relativistic=state["parameters"].get("physics") == "special-relativistic",
                       sinks=state.get("sinks"), lower=state.get("lower", (0.0, 0.0, 0.0)),
                       boundary=state.get("boundary", ("open", "open", "open")))
    return directory


def read_profiles(directory: Path) -> dict[str, dict[str, np.ndarray]]:
    """{'profiles': {...}, 'time_series': {...}, 'convergence': {...}} of one case."""
    path = Path(directory) / PROFILES_FILE
    out = {"profiles": {}, "time_series": {}, "convergence": {}}
    if not path.is_file():
        return out
    with h5py.File(path, "r") as f:
        for group in out:
            if group in f:
                out[group] = {name: f[group][name][...] for name in f[group]}
    return out
