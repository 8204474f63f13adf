"""The cost model of the plant's sine transforms (fmus/plant/space.py, step_weight), which the
max_cell_steps limit counts internal steps by."""

from __future__ import annotations

import pytest

from fmus.plant.space import step_weight


@pytest.mark.parametrize(
    ("n_cells", "weight", "prime"),
    [
        (1200, 1.0, 5),  # the default: 2400 = 2^5·3·5^2
        (1_000_000, 1.0, 5),
        (999_999, 1.0, 37),  # 2·3^3·7·11·13·37: no factor above √L, within 2x of the fastest
        (1201, 4.0, 1201),  # prime: Bluestein's FFT
        (100_003, 4.0, 100_003),
        (974_271, 13.5, 324_757),  # 2·3·324757: measured 13.5x per step
        (4, 1.0, 2),
    ],
)
def test_a_step_at_a_slow_transform_length_weighs_more(n_cells, weight, prime):
    assert step_weight(n_cells) == (weight, prime)
