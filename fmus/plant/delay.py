"""Delay profiles τ(t) for the state delay w(t − τ(t), x); each validates τ ≥ 0 and τ' ≤ η < 1."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fmus.common.errors import ConfigError, require_finite, require_nonnegative

#: Names accepted by `make_delay` and by the FMU parameter `delay_profile`.
DELAY_KINDS = ("constant", "sine", "table")


@dataclass(frozen=True)
class ConstantDelay:
    """τ(t) = tau [s]; τ' = 0."""

    tau: float = 2.0

    def __post_init__(self) -> None:
        require_nonnegative("tau", self.tau, "the delay τ")

    def __call__(self, t: float) -> float:
        """τ(t) [s]."""
        return self.tau

    @property
    def tau_max(self) -> float:
        """max_t τ(t) [s]."""
        return self.tau

    @property
    def eta(self) -> float:
        """sup_t τ'(t) [-]."""
        return 0.0


@dataclass(frozen=True)
class SineDelay:
    """τ(t) = tau0 + amp·sin(omega·t + phase) [s]; τ' = amp·omega·cos(·) ≤ |amp·omega|."""

    tau0: float = 2.0
    amp: float = 0.5
    omega: float = 1.0
    phase: float = 0.0

    def __post_init__(self) -> None:
        for key in ("tau0", "amp", "omega", "phase"):
            require_finite(f"tau_{key}" if key != "tau0" else "tau0", getattr(self, key))
        lo = self.tau0 - abs(self.amp)
        if lo < 0.0:
            raise ConfigError(
                "tau_amp",
                f"τ(t) = {self.tau0:g} + {self.amp:g}·sin(…) falls to {lo:g} < 0; "
                "the delay must satisfy τ(t) ≥ 0, i.e. |tau_amp| ≤ tau0",
            )
        eta = abs(self.amp * self.omega)
        if eta >= 1.0:
            raise ConfigError(
                "tau_omega",
                f"τ'(t) reaches |tau_amp·tau_omega| = {eta:g}, but the delay must satisfy "
                "τ'(t) ≤ η < 1 (otherwise w(t − τ(t)) runs backwards in time)",
            )

    def __call__(self, t: float) -> float:
        """τ(t) [s]."""
        return self.tau0 + self.amp * math.sin(self.omega * t + self.phase)

    @property
    def tau_max(self) -> float:
        """max_t τ(t) [s]."""
        return self.tau0 + abs(self.amp)

    @property
    def eta(self) -> float:
        """sup_t τ'(t) [-]."""
        return abs(self.amp * self.omega)


@dataclass(frozen=True)
class TableDelay:
    """Piecewise-linear τ(t) through (times[k], values[k]), held constant outside the table."""

    times: tuple[float, ...] = (0.0,)
    values: tuple[float, ...] = (2.0,)
    _t: np.ndarray = field(init=False, repr=False, compare=False)
    _v: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        t = np.asarray(self.times, dtype=float)
        v = np.asarray(self.values, dtype=float)
        if t.ndim != 1 or t.size == 0 or t.shape != v.shape:
            raise ConfigError(
                "tau_table", "needs one or more (time, delay) pairs with matching lengths"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
            raise ConfigError("tau_table", "holds a value that is not finite")
        if np.any(np.diff(t) <= 0.0):
            k = int(np.argmax(np.diff(t) <= 0.0))
            raise ConfigError(
                "tau_table",
                f"times must increase strictly, but t[{k + 1}] = {t[k + 1]:g} ≤ t[{k}] = {t[k]:g}",
            )
        if np.any(v < 0.0):
            k = int(np.argmax(v < 0.0))
            raise ConfigError("tau_table", f"τ({t[k]:g}) = {v[k]:g} < 0; the delay must be ≥ 0")
        if t.size > 1:
            slopes = np.diff(v) / np.diff(t)
            k = int(np.argmax(slopes))
            if slopes[k] >= 1.0:
                raise ConfigError(
                    "tau_table",
                    f"τ' = {slopes[k]:g} on [{t[k]:g}, {t[k + 1]:g}], but the delay must satisfy "
                    "τ'(t) ≤ η < 1",
                )
        object.__setattr__(self, "_t", t)
        object.__setattr__(self, "_v", v)

    def __call__(self, t: float) -> float:
        """τ(t) [s], linear between table points."""
        return float(np.interp(t, self._t, self._v))

    @property
    def tau_max(self) -> float:
        """max_t τ(t) [s]."""
        return float(self._v.max())

    @property
    def eta(self) -> float:
        """sup_t τ'(t) [-] (0 for a one-point table)."""
        if self._t.size < 2:
            return 0.0
        return max(0.0, float(np.max(np.diff(self._v) / np.diff(self._t))))


DelayProfile = ConstantDelay | SineDelay | TableDelay


def parse_table(key: str, text: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Parse "t0:v0, t1:v1, …" (or "t v; t v") into two tuples; raise ConfigError naming `key`."""
    pairs = [p for p in text.replace(";", ",").split(",") if p.strip()]
    ts: list[float] = []
    vs: list[float] = []
    for p in pairs:
        parts = p.replace(":", " ").split()
        if len(parts) != 2:
            raise ConfigError(key, f"cannot read {p.strip()!r}; write pairs as 'time:value, …'")
        try:
            ts.append(float(parts[0]))
            vs.append(float(parts[1]))
        except ValueError as exc:
            raise ConfigError(key, f"cannot read {p.strip()!r} as two numbers") from exc
    if not ts:
        raise ConfigError(key, "is empty; write pairs as 'time:value, …'")
    return tuple(ts), tuple(vs)
