"""Shock cases under option variants, side by side: issue 17's norms for each.

Runs catalogue cases (each at its default resolution, or ``--resolution``) with the case's own
numerics and with each variant (``--variant NAME key=value ...``, repeatable) in this process,
one thread per run, and prints the density, velocity and pressure L1 errors (l1pp_rho is the
per-particle mean of |rho - exact|, issue 17's norm for 3D Sod and Sedov) and, for the Sedov
blast, the shortfall of the peak density (``peak_rho_deficit``).  For example, the lead of the
note of 2026-12-18, and issue 17's 3D Sedov at its own norm (t = 0.1, r < 1.5 R):

    python benchmarks/shock_options_scan.py --cases sod,toro3,toro5 --dim 1 \\
        --variant vel cond_signal=velocity --variant au0 alpha_u=0.0
    python benchmarks/shock_options_scan.py --cases sod --dim 3 --resolution 140 \\
        --variant vel cond_signal=velocity
    python benchmarks/shock_options_scan.py --cases sedov_3d --dim 3 --resolution 36 \\
        --variant issue t_end=0.1 analysis_radius=0.6878 \\
        --variant issue-textbook t_end=0.1 analysis_radius=0.6878 reconstruction=none \\
        alpha_u=1.0 cond_signal=price2008

Not a timed test; a failed run is printed and the scan goes on.
"""

from __future__ import annotations

import argparse

from sphbench.cases import load_case
# the parser of `sphbench run --set`, so that a variant means what the same --set means there
from sphbench.cli import _parse_sets
from sphbench.runner import run_case

NORMS = ("l1_rho", "l1pp_rho", "l1_v", "l1_P", "peak_rho_deficit")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cases", required=True, help="comma-separated catalogue names")
    parser.add_argument("--dim", type=int, required=True)
    parser.add_argument("--resolution", type=int)
    parser.add_argument("--variant", nargs="+", action="append", default=[],
                        metavar=("NAME", "KEY=VALUE"), help="a name and its option settings")
    args = parser.parse_args()
    variants = {"catalogue": {}}
    for name, *settings in args.variant:
        variants[name] = _parse_sets(settings)
    width = max(len(n) for n in variants) + 2
    print(f"{'case':<14}{'variant':<{width}}" + "".join(f"{n:>18}" for n in NORMS))
    for name in args.cases.split(","):
        case = load_case(name)
        for label, overrides in variants.items():
            try:
                result = run_case(case, args.dim, resolution=args.resolution, threads=1,
                                  overrides=overrides)
            except Exception as error:   # recorded; the scan goes on
                print(f"{name:<14}{label:<{width}}FAILED: {type(error).__name__}: {error}")
                continue
            metrics = result["metrics"]
            print(f"{name:<14}{label:<{width}}"
                  + "".join(f"{metrics[n]:>18.4e}" if n in metrics else f"{'-':>18}"
                            for n in NORMS), flush=True)


if __name__ == "__main__":
    main()
