"""The paper's case that both FMUs default to (Jiang, Cui & Lou 2014, Sect. 4)."""

from __future__ import annotations

import numpy as np


def paper_positions(n: int) -> tuple[float, ...]:
    """θ0 = (0.2, 0.8) for two agents, as in the paper; evenly spread on [0.2, 0.8] otherwise."""
    return (0.5,) if n == 1 else tuple(float(v) for v in np.linspace(0.2, 0.8, n))
