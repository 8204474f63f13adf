"""A ring buffer of past states (rows, e.g. the field's sine coefficients) with linear
interpolation in time.

Memory: capacity × row length × 8 bytes, with capacity ≈ τ_max / dt + 3 for internal step dt,
i.e. about n_cells · τ_max / dt doubles. It is the only copy of the past: the current state is
its newest row.

A checkpoint (`HistoryBuffer.checkpoint`, what an FMU state holds) costs no copy of the rows:
it keeps the ring's indices and times, and the buffer copies a row into every live checkpoint
just before it overwrites it (copy on write). Rolling back writes those rows back. So saving
the state before every communication step costs O(rows written since), not the whole history.
"""

from __future__ import annotations

import math
import weakref
from bisect import bisect_right

import numpy as np


class BufferCheckpoint:
    """The contents of a HistoryBuffer at one moment, kept by copy on write."""

    def __init__(self, buffer: HistoryBuffer) -> None:
        self._buffer: HistoryBuffer | None = buffer
        self.start, self.count, self.capacity = buffer._start, buffer._count, buffer.capacity
        self.times = list(buffer._times)
        #: the rows overwritten since, by slot, as they were
        self.journal: dict[int, np.ndarray] = {}
        self._arrays: dict[str, np.ndarray] | None = None

    def covers(self, slot: int) -> bool:
        """The slot held one of the checkpoint's rows."""
        return (slot - self.start) % self.capacity < self.count

    def keep(self, slot: int, row: np.ndarray) -> None:
        """Called by the buffer before it overwrites `slot`."""
        if slot not in self.journal and self.covers(slot):
            self.journal[slot] = row.copy()

    def attached_to(self, buffer: HistoryBuffer) -> bool:
        return self._buffer is buffer

    def detach(self) -> None:
        """Copy every row out (before the buffer's ring is reallocated or replaced)."""
        if self._buffer is not None:
            self._arrays = self.to_arrays()
            self._buffer = None
            self.journal = {}

    def to_arrays(self) -> dict[str, np.ndarray]:
        """{"times", "coefficients"}: the rows oldest first, as full copies."""
        if self._buffer is None:
            assert self._arrays is not None
            return {k: v.copy() for k, v in self._arrays.items()}
        order = (self.start + np.arange(self.count)) % self.capacity
        fields = self._buffer._fields[order]
        for i, slot in enumerate(order.tolist()):
            row = self.journal.get(slot)
            if row is not None:
                fields[i] = row
        return {"times": np.array(self.times, dtype=float)[order], "coefficients": fields}


def history_rows(tau_max: float, dt: float) -> float:
    """Rows a HistoryBuffer for delays up to tau_max at internal step dt allocates:
    ⌈τ_max/dt⌉ + 3, at least 4 (4 without a delay); inf when τ_max/dt overflows."""
    if tau_max <= 0:
        return 4.0
    ratio = tau_max / dt
    if not math.isfinite(ratio):
        return math.inf
    return max(4.0, float(math.ceil(ratio)) + 3.0)


class HistoryBuffer:
    """Rows at increasing times; keeps what a delay of up to tau_max needs, and grows if asked."""

    def __init__(self, n_unknowns: int, tau_max: float, dt: float) -> None:
        self._tau_max = float(tau_max)
        cap = int(history_rows(self._tau_max, dt))
        self._fields = np.zeros((cap, n_unknowns))
        # The times as a Python list ring (bisect on it needs no array temporaries).
        self._times: list[float] = [math.nan] * cap
        self._start = 0
        self._count = 0
        self._live: weakref.WeakSet[BufferCheckpoint] = weakref.WeakSet()
        #: the slot `next_row` handed out (None once pushed, grown, rolled back or restored)
        self._next: np.ndarray | None = None

    def checkpoint(self) -> BufferCheckpoint:
        """The contents now, restorable by `rollback` (copy on write: no rows copied yet)."""
        cp = BufferCheckpoint(self)
        self._live.add(cp)
        return cp

    def rollback(self, cp: BufferCheckpoint) -> None:
        """Return to the contents of `cp` (bit-exact); `cp` stays usable."""
        self._next = None
        if not cp.attached_to(self):
            arrays = cp.to_arrays()
            self.restore(arrays["times"], arrays["coefficients"])
            return
        for slot, row in cp.journal.items():
            self._keep(slot, skip=cp)
            self._fields[slot] = row
        cp.journal.clear()
        self._start, self._count = cp.start, cp.count
        self._times = list(cp.times)

    def _keep(self, slot: int, skip: BufferCheckpoint | None = None) -> None:
        """Before slot is overwritten: copy it into the live checkpoints that need it."""
        if self._live:
            row = self._fields[slot]
            for cp in self._live:
                if cp is not skip:
                    cp.keep(slot, row)

    def _detach_all(self) -> None:
        for cp in list(self._live):
            cp.detach()
        self._live = weakref.WeakSet()

    @property
    def capacity(self) -> int:
        """Rows allocated."""
        return self._fields.shape[0]

    @property
    def nbytes(self) -> int:
        """Bytes held by the stored rows and times."""
        return self._fields.nbytes + 8 * len(self._times)

    def __len__(self) -> int:
        return self._count

    def _phys(self, i: int) -> int:
        return (self._start + i) % self.capacity

    def _order(self) -> np.ndarray:
        return (self._start + np.arange(self._count)) % self.capacity

    def ordered_times(self) -> np.ndarray:
        """The stored times, oldest first (a copy)."""
        return np.array(self._times, dtype=float)[self._order()]

    def ordered_fields(self) -> np.ndarray:
        """The stored rows, oldest first (a copy)."""
        return self._fields[self._order()]

    @property
    def latest(self) -> np.ndarray:
        """The newest row (a view; do not modify)."""
        return self._fields[self._phys(self._count - 1)]

    @property
    def latest_time(self) -> float:
        """The newest time [s]."""
        return self._times[self._phys(self._count - 1)]

    def time_at(self, i: int) -> float:
        """The i-th stored time, oldest first (negative i counts from the newest)."""
        return self._times[self._phys(i % self._count)]

    def next_row(self) -> np.ndarray:
        """The slot the next `push` fills, writable: a new row computed into it is pushed
        without a copy (it holds no stored row, and the checkpoints have taken what it held).
        Valid until the next push, rollback or restore."""
        if self._count == self.capacity:
            self._grow()
        k = self._phys(self._count)
        self._keep(k)
        self._next = self._fields[k]
        return self._next

    def push(self, t: float, w: np.ndarray) -> None:
        """Append w at time t (> every stored time), dropping rows no delay can reach; w may
        be the `next_row` slot, which is then kept as it is."""
        # The oldest row is kept while the next one is still later than t − τ_max, so any
        # lookup in [t − τ_max, t] has a row on each side to interpolate between.
        # (Dropping rows moves the start, not the slot after the newest row.)
        while self._count >= 2 and self._times[self._phys(1)] <= t - self._tau_max:
            self._start = self._phys(1)
            self._count -= 1
        if w is not self._next:
            if self._count == self.capacity:
                self._grow()
            k = self._phys(self._count)
            self._keep(k)
            self._fields[k] = w
        else:
            k = self._phys(self._count)
        self._next = None
        self._times[k] = float(t)
        self._count += 1

    def _grow(self) -> None:
        self._next = None
        self._detach_all()  # the ring is reallocated: checkpoints take their rows now
        fields = self.ordered_fields()
        times = self.ordered_times().tolist()
        cap = self.capacity + max(4, self.capacity // 2)
        self._fields = np.zeros((cap, fields.shape[1]))
        self._fields[: self._count] = fields
        self._times = times + [math.nan] * (cap - len(times))
        self._start = 0

    def _locate(self, t: float) -> int:
        """The largest logical index i with time_i ≤ t (−1 if none): a bisection of the ring's
        one or two sorted runs."""
        cap, start, times = self.capacity, self._start, self._times
        end = start + self._count
        if end <= cap:
            return bisect_right(times, t, start, end) - 1 - start
        if t >= times[0]:
            return cap - start + bisect_right(times, t, 0, end - cap) - 1
        return bisect_right(times, t, start, cap) - 1 - start

    def at(self, t: float) -> np.ndarray:
        """The row at time t by linear interpolation (clamped to the stored range); a new
        array, or a view of a stored row when t hits it (or is clamped to it)."""
        i = self._locate(t)
        fields = self._fields
        if i < 0:
            return fields[self._start]
        if i >= self._count - 1:
            return self.latest
        cap = fields.shape[0]
        k0 = (self._start + i) % cap
        k1 = (k0 + 1) % cap
        times = self._times
        t0 = times[k0]
        if t == t0:
            return fields[k0]
        s = (t - t0) / (times[k1] - t0)
        a = fields[k0]
        return a + s * (fields[k1] - a)

    def restore(self, times: np.ndarray, fields: np.ndarray) -> None:
        """Replace the contents by `fields` at `times` (oldest first), keeping the capacity."""
        self._next = None
        self._detach_all()
        n = times.size
        if n > self.capacity:
            self._fields = np.zeros((n + 4, fields.shape[1]))
            self._times = [math.nan] * (n + 4)
        self._fields[:n] = fields
        self._times[:n] = [float(x) for x in times]
        self._times[n:] = [math.nan] * (self.capacity - n)
        self._start = 0
        self._count = n
