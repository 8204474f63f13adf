"""A ring buffer of past fields w(t_k, ·) with linear interpolation in time.

Memory: capacity × n_unknowns × 8 bytes, with capacity ≈ τ_max / dt + 3 for internal step dt,
i.e. about n_cells · τ_max / dt doubles. It is the only copy of the past: the current field is
its newest row.
"""

from __future__ import annotations

import math

import numpy as np


class HistoryBuffer:
    """Fields at increasing times; keeps what a delay of up to tau_max needs, and grows if asked."""

    def __init__(self, n_unknowns: int, tau_max: float, dt: float) -> None:
        self._tau_max = float(tau_max)
        cap = max(4, math.ceil(self._tau_max / dt) + 3) if self._tau_max > 0 else 4
        self._fields = np.zeros((cap, n_unknowns))
        self._times = np.full(cap, np.nan)
        self._start = 0
        self._count = 0

    @property
    def capacity(self) -> int:
        """Rows allocated."""
        return self._fields.shape[0]

    @property
    def nbytes(self) -> int:
        """Bytes held by the stored fields and times."""
        return self._fields.nbytes + self._times.nbytes

    def __len__(self) -> int:
        return self._count

    def _phys(self, i: int) -> int:
        return (self._start + i) % self.capacity

    def ordered_times(self) -> np.ndarray:
        """The stored times, oldest first (a copy)."""
        idx = (self._start + np.arange(self._count)) % self.capacity
        return self._times[idx]

    def ordered_fields(self) -> np.ndarray:
        """The stored fields, oldest first (a copy)."""
        idx = (self._start + np.arange(self._count)) % self.capacity
        return self._fields[idx]

    @property
    def latest(self) -> np.ndarray:
        """The newest field (a view; do not modify)."""
        return self._fields[self._phys(self._count - 1)]

    @property
    def latest_time(self) -> float:
        """The newest time [s]."""
        return float(self._times[self._phys(self._count - 1)])

    def push(self, t: float, w: np.ndarray) -> None:
        """Append w at time t (> every stored time), dropping rows no delay can reach."""
        # The oldest row is kept while the next one is still later than t − τ_max, so any
        # lookup in [t − τ_max, t] has a row on each side to interpolate between.
        while self._count >= 2 and self._times[self._phys(1)] <= t - self._tau_max:
            self._start = self._phys(1)
            self._count -= 1
        if self._count == self.capacity:
            self._grow()
        k = self._phys(self._count)
        self._fields[k] = w
        self._times[k] = t
        self._count += 1

    def _grow(self) -> None:
        fields = self.ordered_fields()
        times = self.ordered_times()
        cap = self.capacity + max(4, self.capacity // 2)
        self._fields = np.zeros((cap, fields.shape[1]))
        self._times = np.full(cap, np.nan)
        self._fields[: self._count] = fields
        self._times[: self._count] = times
        self._start = 0

    def at(self, t: float) -> np.ndarray:
        """w(t) by linear interpolation between the stored rows (clamped to the stored range)."""
        times = self.ordered_times()
        if self._count == 1 or t <= times[0]:
            return self._fields[self._phys(0)].copy()
        if t >= times[-1]:
            return self.latest.copy()
        i = int(np.searchsorted(times, t, side="right")) - 1
        s = (t - times[i]) / (times[i + 1] - times[i])
        a = self._fields[self._phys(i)]
        b = self._fields[self._phys(i + 1)]
        return (1.0 - s) * a + s * b

    def restore(self, times: np.ndarray, fields: np.ndarray) -> None:
        """Replace the contents by `fields` at `times` (oldest first), keeping the capacity."""
        n = times.size
        if n > self.capacity:
            self._fields = np.zeros((n + 4, fields.shape[1]))
            self._times = np.full(n + 4, np.nan)
        self._fields[:n] = fields
        self._times[:n] = times
        self._times[n:] = np.nan
        self._start = 0
        self._count = n
