"""The agents' state and stepper: m θ'' = f by RK4 substeps, walls at [ε, l − ε].

Within a communication step the inputs (y, w±) are held, or ramped with the first derivatives
a master gives (fmi2SetRealInputDerivatives); the field part F(s) of f follows them, and
m θ'' = F(s) − k θ − d θ' is integrated by classical RK4 with ⌈h / dt_max⌉ substeps (error
O(dt⁴)). A vehicle that would cross a wall stops on it with no velocity into it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from fmus.agents.config import MOBILE_LAWS, AgentsConfig
from fmus.agents.laws import feedback, field_force, total_force
from fmus.common.errors import InputError, finite_inputs

if TYPE_CHECKING:
    from collections.abc import Callable


@dataclass(frozen=True)
class AgentsOutputs:
    """θ, θ', u and f at the current time and inputs."""

    theta: np.ndarray
    theta_dot: np.ndarray
    u: np.ndarray
    f: np.ndarray


def advance(
    cfg: AgentsConfig,
    theta: np.ndarray,
    theta_dot: np.ndarray,
    field: np.ndarray | Callable[[float], np.ndarray],
    h: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(θ, θ', wall_hit) after h seconds of m θ'' = f(F(s), θ, θ') with walls and limits.

    `field` is the field force F, held, or a function of the time s ∈ [0, h] into the step.
    """
    hit = np.zeros(theta.shape, dtype=bool)
    if cfg.law not in MOBILE_LAWS:
        return theta.copy(), np.zeros_like(theta_dot), hit
    m = np.asarray(cfg.m)
    lo, hi = cfg.eps, cfg.l - cfg.eps
    n_sub = max(1, math.ceil(h / cfg.dt_max - 1e-9))
    dt = h / n_sub
    x, v = theta.copy(), theta_dot.copy()
    force_at = field if callable(field) else (lambda s: field)

    def rhs(s: float, x: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return v, total_force(cfg, force_at(s), x, v) / m

    for j in range(n_sub):
        s0 = j * dt
        k1x, k1v = rhs(s0, x, v)
        k2x, k2v = rhs(s0 + 0.5 * dt, x + 0.5 * dt * k1x, v + 0.5 * dt * k1v)
        k3x, k3v = rhs(s0 + 0.5 * dt, x + 0.5 * dt * k2x, v + 0.5 * dt * k2v)
        k4x, k4v = rhs(s0 + dt, x + dt * k3x, v + dt * k3v)
        x = x + dt / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
        v = v + dt / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
        v = np.clip(v, -cfg.v_max, cfg.v_max)
        below, above = x < lo, x > hi
        hit |= below | above
        x = np.where(below, lo, np.where(above, hi, x))
        v = np.where(below, np.maximum(v, 0.0), np.where(above, np.minimum(v, 0.0), v))
    return x, v, hit


class AgentsCore:
    """State (θ, θ') of the n vehicles and the feedback they apply."""

    def __init__(self, cfg: AgentsConfig) -> None:
        self.cfg = cfg
        self.theta = np.asarray(cfg.theta0, dtype=float).copy()
        self.theta_dot = (
            np.asarray(cfg.theta_dot0, dtype=float).copy()
            if cfg.law in MOBILE_LAWS
            else np.zeros(cfg.n_agents)
        )
        self._wall_reported: set[int] = set()

    def outputs(self, y: np.ndarray, w_minus: np.ndarray, w_plus: np.ndarray) -> AgentsOutputs:
        """θ, θ', u = −Γy over N_i and f, from the current state and the given inputs."""
        y, w_minus, w_plus = self._inputs(y, w_minus, w_plus)
        field = field_force(self.cfg, self.theta, y, w_minus, w_plus)
        return AgentsOutputs(
            theta=self.theta.copy(),
            theta_dot=self.theta_dot.copy(),
            u=feedback(self.cfg, self.theta, y),
            f=total_force(self.cfg, field, self.theta, self.theta_dot),
        )

    def step(
        self,
        h: float,
        y: np.ndarray,
        w_minus: np.ndarray,
        w_plus: np.ndarray,
        rates: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    ) -> list[str]:
        """Advance h seconds with the inputs held, or ramped at `rates` = (ẏ, ẇ−, ẇ+).

        The neighbour sets are those of the step's start. Returns the warnings to log once.
        """
        if not (math.isfinite(h) and h > 0.0):
            raise InputError("communicationStepSize", f"= {h} must be finite and > 0")
        y, w_minus, w_plus = self._inputs(y, w_minus, w_plus)
        theta0 = self.theta
        field: np.ndarray | Callable[[float], np.ndarray]
        if rates is None or not any(np.any(r) for r in rates):
            field = field_force(self.cfg, theta0, y, w_minus, w_plus)
        else:
            dy, dwm, dwp = self._inputs(*rates, rates=True)

            def field(s: float) -> np.ndarray:
                return field_force(
                    self.cfg, theta0, y + dy * s, w_minus + dwm * s, w_plus + dwp * s
                )

        theta, theta_dot, hit = advance(self.cfg, self.theta, self.theta_dot, field, h)
        self.theta, self.theta_dot = theta, theta_dot
        warnings = []
        for i in np.flatnonzero(hit):
            if int(i) not in self._wall_reported:
                self._wall_reported.add(int(i))
                wall = self.cfg.eps if theta[i] <= self.cfg.eps else self.cfg.l - self.cfg.eps
                warnings.append(
                    f"agent {i + 1} reached the wall θ = {wall:g} (the limit [ε, l − ε]) and "
                    "stopped there; it can leave it only inward (reported once)"
                )
        return warnings

    def snapshot(self) -> dict[str, np.ndarray]:
        """A copy of the whole state."""
        return {
            "theta": self.theta.copy(),
            "theta_dot": self.theta_dot.copy(),
            "wall_reported": np.array(sorted(self._wall_reported), dtype=np.int64),
        }

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        """Return to a state made by `snapshot`."""
        self.theta = np.asarray(snap["theta"], dtype=float).copy()
        self.theta_dot = np.asarray(snap["theta_dot"], dtype=float).copy()
        self._wall_reported = {int(i) for i in snap["wall_reported"]}

    def _inputs(self, *arrays: np.ndarray, rates: bool = False) -> tuple[np.ndarray, ...]:
        keys = ("dy/dt", "dw_minus/dt", "dw_plus/dt") if rates else ("y", "w_minus", "w_plus")
        n = self.cfg.n_agents
        return tuple(finite_inputs(k, a, n) for k, a in zip(keys, arrays, strict=True))
