"""How many internal steps a communication step takes: one rule for the models and the cores
(pure Python)."""

from __future__ import annotations

import math


def step_count(ratio: float) -> float:
    """⌈ratio⌉ (at least 1) steps of a length that fits `ratio` times; inf when the ratio
    overflowed."""
    if not math.isfinite(ratio):
        return math.inf
    return float(max(1, math.ceil(ratio - 1e-9)))
