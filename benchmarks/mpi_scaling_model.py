"""A written scaling estimate of sphcore over MPI ranks, from measured inputs.

    .venv/bin/python benchmarks/mpi_scaling_model.py [--update-seconds S] [--halo-width W]
        [--bytes-per-halo-particle B] [--bandwidth GBPS] [--latency US]

A model, not a measurement: one rank per core, cubic domains of N_r
particles on a lattice, a halo of width W spacings on each face (measured:
about 3 for M4 at eta 1.2 in the periodic box, `benchmarks/test_bench_mpi.py`),
each halo particle costing B bytes per step (its state when the halo is built,
its density-pass fields when refreshed; measured about 300), and a network
of the given bandwidth per rank and latency per message.  Per step a rank
computes for its N_r particles (S seconds per particle update on one core,
measured 1x1 on the box), carries its halo (C updates each: the drift, the
grid and the copies, and here also the two ranks' contention for memory
and the decomposition's own work, so an upper bound: from the 2-rank box at
1e6, T(2x1) = S (N/2 + C H) gave C = 0.6 and 0.9 in two runs), exchanges the halo with its
26 neighbours (bandwidth and latency), and takes part in the step's
collectives (about 12 allreduce/allgather/alltoall, each 2 log2(R) latencies;
the alltoalls also R latencies).  The halo selection tests each owned
particle against the boxes of the neighbouring ranks only (the others are
skipped box against box): N_r min(R - 1, 26) tests of about 5 ns each, plus
R box-box tests.

Self-gravity (the distributed tree, fortran/gravity_mpi.f90) adds per
evaluation the records a rank receives of the others' cells, fitted to the
measured ones (sphcore's report, Evrard sphere at theta 0.5 on 4 ranks:
19620 particle and 5216 node records at 14441 particles per rank, 80751 and
22690 at 115820, i.e. L = k N_r^p with p = 0.68 and 0.71: surface terms),
doubled because a rank inside a large run has neighbours on every side (the
4-rank octants have an open outer face); every cell's root record to every
rank (cells_per_process = 16 per rank, 136 bytes each) and its box (56
bytes); about 5 all-to-all exchanges (R latencies each) and 8 reductions.
The walk's extra work on received particles (about half of them are summed
directly) is not modelled.

What the model leaves out, and which bounds the real scaling: load imbalance
(the ranges are balanced on measured times, at most every 10 steps), the
balancing itself (a bisection of the key range: 63 reductions at most), the
snapshots (printed apart: rank 0 writes every rank's share in turn, so the
write scales in memory, O(N / R) a rank, but not in time: beyond about 1e8
particles parallel HDF5 is what scales), and the
all-to-all exchanges' R latencies, which a sparse exchange between
neighbouring ranks would remove.
"""

from __future__ import annotations

import argparse
import math


def step_seconds(n_rank: float, ranks: int, update_seconds: float, halo_width: float,
                 bytes_per_halo: float, bandwidth: float, latency: float, halo_cost: float,
                 box_test_seconds: float = 5e-9) -> dict:
    side = n_rank ** (1.0 / 3.0)
    halo = (side + 2.0 * halo_width) ** 3 - n_rank if ranks > 1 else 0.0
    compute = update_seconds * (n_rank + halo_cost * halo)
    neighbours = min(26, ranks - 1)
    exchange = (halo * bytes_per_halo / bandwidth + 2 * neighbours * latency) if ranks > 1 else 0.0
    collectives = (12 * 2 * math.log2(ranks) * latency + 3 * ranks * latency) if ranks > 1 else 0.0
    selection = (n_rank * min(ranks - 1, 26) + ranks) * box_test_seconds
    total = compute + exchange + collectives + selection
    return {"halo_fraction": halo / n_rank, "compute": compute, "exchange": exchange,
            "collectives": collectives, "selection": selection, "total": total}


#: Records a rank receives of the others' cells per evaluation, L = k N_r^p
#: (fitted to the two measurements of the module's docstring).
LET_PARTICLES = (19620.0, 14441.0, 80751.0, 115820.0)
LET_NODES = (5216.0, 14441.0, 22690.0, 115820.0)
PARTICLE_RECORD_BYTES, NODE_RECORD_BYTES, BOX_BYTES = 48.0, 136.0, 56.0
CELLS_PER_RANK = 16


def _power_law(points, n_rank: float) -> float:
    y1, x1, y2, x2 = points
    exponent = math.log(y2 / y1) / math.log(x2 / x1)
    return y1 * (n_rank / x1) ** exponent


def gravity_seconds(n_rank: float, ranks: int, bandwidth: float, latency: float,
                    surrounded: float = 2.0) -> dict:
    """Communication of one distributed-tree evaluation on one rank."""
    if ranks == 1:
        return {"let_fraction": 0.0, "exchange": 0.0, "collectives": 0.0}
    particles = surrounded * _power_law(LET_PARTICLES, n_rank)
    nodes = surrounded * _power_law(LET_NODES, n_rank)
    roots = CELLS_PER_RANK * (ranks - 1)
    received = (particles * PARTICLE_RECORD_BYTES + nodes * NODE_RECORD_BYTES
                + roots * (NODE_RECORD_BYTES + BOX_BYTES))
    exchange = received / bandwidth
    collectives = 5 * ranks * latency + 8 * 2 * math.log2(ranks) * latency
    return {"let_fraction": particles / n_rank, "exchange": exchange, "collectives": collectives}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--update-seconds", type=float, default=5.7e-6,
                        help="seconds per particle update on one core (1x1 box 1e6, M4)")
    parser.add_argument("--halo-width", type=float, default=3.0,
                        help="halo width in particle spacings")
    parser.add_argument("--bytes-per-halo-particle", type=float, default=300.0)
    parser.add_argument("--halo-cost", type=float, default=0.9,
                        help="cost of a halo particle in particle updates")
    parser.add_argument("--bandwidth", type=float, default=12.5,
                        help="network bandwidth per rank, GB/s (100 Gb/s InfiniBand)")
    parser.add_argument("--latency", type=float, default=2.0, help="message latency, us")
    args = parser.parse_args(argv)
    common = dict(update_seconds=args.update_seconds, halo_width=args.halo_width,
                  bytes_per_halo=args.bytes_per_halo_particle, bandwidth=args.bandwidth * 1e9,
                  latency=args.latency * 1e-6, halo_cost=args.halo_cost)
    rank_counts = (1, 8, 64, 512, 1000)

    print("A model (no load imbalance, no balancing, no snapshots): an upper bound")
    print("Weak scaling, 1e6 particles per rank (efficiency = step time on 1 rank / on R)")
    print(f"{'R':>6} {'halo/N_r':>9} {'compute s':>10} {'exchange s':>11} {'collect. s':>11} "
          f"{'select. s':>10} {'efficiency':>10}")
    one = step_seconds(1e6, 1, **common)["total"]
    for ranks in rank_counts:
        r = step_seconds(1e6, ranks, **common)
        print(f"{ranks:6d} {r['halo_fraction']:9.3f} {r['compute']:10.3f} {r['exchange']:11.4f} "
              f"{r['collectives']:11.5f} {r['selection']:10.3f} {one / r['total']:10.2f}")

    print()
    print("Self-gravity, weak scaling at 1e6 particles per rank: the distributed tree's "
          "communication per evaluation")
    print(f"{'R':>6} {'LET/N_r':>8} {'exchange s':>11} {'collect. s':>11} {'of step':>8}")
    for ranks in rank_counts:
        g = gravity_seconds(1e6, ranks, common["bandwidth"], common["latency"])
        hydro = step_seconds(1e6, ranks, **common)["total"]
        print(f"{ranks:6d} {g['let_fraction']:8.3f} {g['exchange']:11.4f} "
              f"{g['collectives']:11.5f} {(g['exchange'] + g['collectives']) / hydro:8.3f}")

    print()
    print("Snapshots, weak scaling at 1e6 particles per rank: 180 bytes a particle (measured, "
          "sphcore's report); rank 0 writing every share in turn at 0.84 GB/s (measured here, "
          "into the page cache) against parallel HDF5 at 1 GB/s per rank up to a file system's "
          "100 GB/s (assumed)")
    print(f"{'R':>6} {'GB':>8} {'rank 0 s':>9} {'parallel s':>11} {'steps per rank-0 write':>23}")
    for ranks in rank_counts:
        size = 180.0 * 1e6 * ranks
        serial = size / 0.84e9
        parallel = size / min(ranks * 1e9, 100e9)
        hydro = step_seconds(1e6, ranks, **common)["total"]
        print(f"{ranks:6d} {size / 1e9:8.1f} {serial:9.1f} {parallel:11.2f} {serial / hydro:23.1f}")

    total = 1e8
    print()
    print(f"Strong scaling, {total:.0e} particles (efficiency = T(1) / (R T(R)))")
    print(f"{'R':>6} {'N_r':>9} {'halo/N_r':>9} {'step s':>9} {'efficiency':>10}")
    serial = step_seconds(total, 1, **common)["total"]
    for ranks in rank_counts:
        r = step_seconds(total / ranks, ranks, **common)
        print(f"{ranks:6d} {total / ranks:9.2e} {r['halo_fraction']:9.3f} {r['total']:9.3f} "
              f"{serial / (ranks * r['total']):10.2f}")
    print()
    print("Published, for comparison: SWIFT, over 60 % strong-scaling efficiency for a "
          "512-fold increase in cores (Schaller et al. 2016, PASC16, arXiv:1606.02738); weak "
          "scaling losing 25 % from 1 to 4096 cores (Borrow et al. 2018, arXiv:1807.01341).")


if __name__ == "__main__":
    main()
