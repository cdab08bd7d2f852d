"""Refuse initial conditions that cannot fit in memory, before building them.

Every lattice builder of :mod:`sphbench.ics` knows how many particles it
will make before it allocates them; :func:`check_particle_count` compares
what they will need with the memory this machine has available and raises
:class:`ParticleBudgetError` (a ValueError: the command line's exit 2) with
the count and the memory, instead of numpy's allocation failure or a run
that swaps for hours.  The runner adds the resolution that asked for them.
"""

from __future__ import annotations

import os

#: Peak memory of a run per particle, bytes.  Measured as the growth of the
#: peak resident set of `sphbench run` between two resolutions (`/usr/bin/time
#: -f %M`, t_end just after the start): 0.57 kB per particle for sedov_3d and
#: the 3D Sod tube, 1.3 kB for evrard (the gravity tree); the step alone 0.6 kB
#: (`benchmarks/memory_probe.py`, 1e5 particles).  Three times the largest,
#: for the analysis' copies and the snapshots.
BYTES_PER_PARTICLE = 4096


class ParticleBudgetError(ValueError):
    """More particles than the machine's memory holds."""

    def __init__(self, count: float, needed: float, available: float, asked_by: str = ""):
        self.count = count
        self.needed = needed
        self.available = available
        particles = (f"{asked_by}{count:.3g} particles, which need" if asked_by
                     else f"{count:.3g} particles need")
        super().__init__(f"{particles} about {format_bytes(needed)} ({BYTES_PER_PARTICLE} "
                         f"bytes each), but this machine has {format_bytes(available)} "
                         f"available")

    def with_resolution(self, resolution: int, ndim: int) -> "ParticleBudgetError":
        """The same error, naming the resolution that asked for the particles."""
        return ParticleBudgetError(self.count, self.needed, self.available,
                                   f"resolution {resolution} in {ndim}-D asks for ")


def format_bytes(count: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if count < 1024 or unit == "PiB":
            return f"{count:.3g} {unit}"
        count /= 1024
    raise AssertionError("unreachable")


def available_memory() -> float:
    """Bytes of memory available to a new allocation (Linux: MemAvailable)."""
    try:
        with open("/proc/meminfo") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return float("inf")


def check_particle_count(count: float) -> None:
    """Raise ParticleBudgetError when ``count`` particles cannot fit."""
    needed = float(count) * BYTES_PER_PARTICLE
    available = available_memory()
    if needed > available:
        raise ParticleBudgetError(float(count), needed, available)
