"""The input checks the cores run every step."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from fmus.common.errors import InputError, all_finite, finite_inputs, finite_rows


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("size", [1, 2, 3, 7, 64, 1199])
def test_all_finite_finds_a_non_finite_value_wherever_it_is(size, bad):
    x = np.random.default_rng(size).normal(size=size)
    assert all_finite(x)
    for i in {0, size // 2, size - 1}:
        y = x.copy()
        y[i] = bad
        assert not all_finite(y), (size, i)
    y[:] = math.inf
    y[0] = -math.inf  # +inf and −inf together still read as not finite
    assert not all_finite(y)


def test_all_finite_accepts_the_largest_finite_values_and_never_warns():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no floating-point warning, wherever it runs
        assert all_finite(np.array([1e200, -1e300, 1.7e308, -1.7e308, 5e-324, -0.0]))
        assert not all_finite(np.array([1.0, math.inf, math.nan, -math.inf]))


def test_all_finite_reads_every_element_of_a_table_and_an_empty_array():
    table = np.ones((4, 3))
    assert all_finite(table) and all_finite(table.T) and all_finite(np.zeros(0))
    table[3, 1] = math.nan
    assert not all_finite(table) and not all_finite(table.T)


def test_finite_inputs_names_the_first_bad_element():
    with pytest.raises(InputError, match=r"u\[2\]: = inf is not finite"):
        finite_inputs("u", [0.0, math.inf, math.nan], 3)
    with pytest.raises(InputError, match=r"u: has shape \(2,\), expected \(3,\)"):
        finite_inputs("u", [0.0, 1.0], 3)


def test_finite_rows_stacks_float_arrays_and_leaves_anything_else_to_the_slow_path():
    a, b = np.array([1.0, 2.0]), np.array([3.0, -4.0])
    stack = finite_rows((a, b), 2)
    assert stack is not None and stack.tolist() == [[1.0, 2.0], [3.0, -4.0]]
    for other in (
        [3.0, 4.0],
        np.array([3, 4]),
        np.ones(3),
        np.ones((1, 2)),
        np.array([1.0, math.nan]),
    ):
        assert finite_rows((a, other), 2) is None, other
