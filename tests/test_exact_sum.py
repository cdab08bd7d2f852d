"""The core's exact sums (fortran/exact_sum.f90): the totals sphcore takes
over MPI ranks (the potential energy) must not depend on how the terms are
shared out, so each term is added exactly into a fixed-point accumulator.
Checked against Python's math.fsum (Shewchuk's exact summation, correctly
rounded): within one unit in the last place, and the same bits for any
order and any split into parts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sphbench.core import SphInputError, exact_sum


def test_against_fsum_over_wide_ranges():
    rng = np.random.default_rng(3)
    for _ in range(100):
        values = rng.standard_normal(500) * 10.0 ** rng.integers(-30, 30, 500)
        total, reference = exact_sum(values), math.fsum(values)
        assert abs(total - reference) <= math.ulp(reference)


@pytest.mark.parametrize("values, expected", [
    ([1.0, 2.0**-60, -1.0], 2.0**-60),               # naive summation gives 0
    ([1e300, 1e300, -1e300, -1e300, 3.0], 3.0),       # no overflow on the way
    ([5e-324, 5e-324, -1e-323], 0.0),                 # subnormals, exactly
    ([2.0**-1074] * 7, 7 * 2.0**-1074),
    ([-0.5, -0.25], -0.75),
    ([], 0.0),
])
def test_cancellation_extremes_and_subnormals(values, expected):
    assert exact_sum(np.array(values, dtype=float)) == expected


def test_any_order_and_any_split_give_the_same_bits():
    rng = np.random.default_rng(4)
    values = rng.standard_normal(10_001) * 10.0 ** rng.integers(-8, 8, 10_001)
    total = exact_sum(values)
    naive = [float(np.sum(values[rng.permutation(values.size)])) for _ in range(5)]
    assert len(set(naive)) > 1, "floating-point sums of these values depend on the order"
    for parts in (1, 2, 3, 7, 64):
        assert exact_sum(values[rng.permutation(values.size)], parts=parts) == total


def test_non_finite_values_are_refused():
    with pytest.raises(SphInputError, match="finite"):
        exact_sum(np.array([1.0, np.nan]))
