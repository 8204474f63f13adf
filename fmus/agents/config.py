"""The agents' validated configuration: guidance law, vehicles, network gains, limits."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from fmus.agents.laws import LAWS as GUIDANCE
from fmus.agents.laws import ConfigArrays, Law
from fmus.common.errors import (
    ConfigError,
    require_finite,
    require_nonnegative,
    require_one_of,
    require_positive,
)

#: Guidance laws, selected by the parameter `law` (fmus/agents/laws.py defines them).
LAWS = tuple(GUIDANCE)

#: Laws whose agents move; the others hold θ0.
MOBILE_LAWS = tuple(name for name, law in GUIDANCE.items() if law.moves)


def paper_gamma(n: int) -> tuple[tuple[float, ...], ...]:
    """Γ = [[20, 10], [10, 20]] for two agents; 20 on the diagonal, 10 beside it otherwise."""
    g = 20.0 * np.eye(n)
    for i in range(n - 1):
        g[i, i + 1] = g[i + 1, i] = 10.0
    return tuple(tuple(float(v) for v in row) for row in g)


@dataclass(frozen=True)
class AgentsConfig:
    """m_i θ_i'' = f_i with the guidance law `law` and the feedback u = −Γ y over N_i.

    Defaults are the paper's case (Jiang, Cui & Lou 2014, Sect. 4); R = ∞ and r_i = 20 are
    the values the paper leaves unsaid.
    """

    n_agents: int = 2
    law: str = "theorem1"
    p: float = 1.0
    m: tuple[float, ...] = (1.0, 1.0)
    k: tuple[float, ...] = (0.002, 0.002)
    d: tuple[float, ...] = (0.5, 0.5)
    eps: float = 0.035
    l: float = 1.0
    R: float = math.inf
    gamma: tuple[tuple[float, ...], ...] = field(default_factory=lambda: paper_gamma(2))
    r: tuple[float, ...] = (20.0, 20.0)
    theta0: tuple[float, ...] = (0.2, 0.8)
    theta_dot0: tuple[float, ...] = (0.0, 0.0)
    v_max: float = math.inf
    f_max: float = math.inf
    dt_max: float = 0.01

    def __post_init__(self) -> None:
        n = self.n_agents
        if int(n) != n or n < 1:
            raise ConfigError("n", f"= {n} is invalid: at least one agent is needed")
        require_one_of("law", self.law, LAWS)
        require_positive("p", self.p, "the guidance gain p")
        require_positive("l", self.l, "the domain length l")
        require_positive("eps", self.eps, "the box half-width ε")
        if 2.0 * self.eps >= self.l:
            raise ConfigError("eps", f"= {self.eps:g} is invalid: 2ε < l = {self.l:g} is required")
        self._per_agent("m", self.m, lambda key, v: require_positive(key, v, "the mass m_i"))
        self._per_agent("k", self.k, lambda key, v: require_nonnegative(key, v, "the spring k_i"))
        self._per_agent("d", self.d, lambda key, v: require_nonnegative(key, v, "the damping d_i"))
        self._per_agent("r", self.r, lambda key, v: require_positive(key, v, "the gain r_i"))
        self._per_agent("theta_dot0", self.theta_dot0, require_finite)
        lo, hi = self.eps, self.l - self.eps
        for i, th in enumerate(self._per_agent("theta0", self.theta0, require_finite)):
            if not lo <= th <= hi:
                raise ConfigError(
                    f"theta0[{i + 1}]",
                    f"= {th:g} is outside [ε, l − ε] = [{lo:g}, {hi:g}], where a vehicle can be",
                )
        if not (self.R > 0.0) or math.isnan(self.R):
            raise ConfigError(
                "R", f"= {self.R} is invalid: the neighbour radius must be > 0 (∞ allowed)"
            )
        for key in ("v_max", "f_max"):
            v = getattr(self, key)
            if not (v > 0.0) or math.isnan(v):
                raise ConfigError(key, f"= {v} is invalid: a limit must be > 0 (∞ for none)")
        require_positive("dt_max", self.dt_max, "the largest interval between event checks dt_max")
        if not math.isfinite(self.dt_max):
            raise ConfigError("dt_max", "must be finite")
        self._check_gamma()

    def _per_agent(self, key: str, values: tuple[float, ...], check) -> tuple[float, ...]:
        if len(values) != self.n_agents:
            raise ConfigError(key, f"has {len(values)} entries, expected n = {self.n_agents}")
        return tuple(check(f"{key}[{i + 1}]", v) for i, v in enumerate(values))

    def _check_gamma(self) -> None:
        n = self.n_agents
        g = np.asarray(self.gamma, dtype=float)
        if g.shape != (n, n):
            raise ConfigError("Gamma", f"has shape {g.shape}, expected ({n}, {n})")
        for i in range(n):
            for j in range(n):
                require_finite(f"Gamma[{i + 1},{j + 1}]", g[i, j])
        for i in range(n):
            for j in range(i + 1, n):
                if g[i, j] != g[j, i]:
                    raise ConfigError(
                        f"Gamma[{i + 1},{j + 1}]",
                        f"= {g[i, j]:g} but Gamma[{j + 1},{i + 1}] = {g[j, i]:g}: "
                        "Γ must be symmetric",
                    )
        lam_min = float(np.linalg.eigvalsh(g)[0])
        if lam_min <= 0.0:
            raise ConfigError(
                "Gamma",
                f"is not positive definite: its smallest eigenvalue is {lam_min:g} ≤ 0",
            )

    @cached_property
    def guidance(self) -> Law:
        """The guidance law named by `law`, chosen once."""
        return GUIDANCE[self.law]

    @cached_property
    def arrays(self) -> ConfigArrays:
        """Γ, m, k, d, r as read-only float arrays, made once."""
        return ConfigArrays.of(self)

    @cached_property
    def derived(self) -> dict[object, object]:
        """What the numerics derive from this configuration alone and reuse (the vehicles'
        propagators by interval, their rate bound), kept with it."""
        return {}

    @property
    def gamma_matrix(self) -> np.ndarray:
        """Γ as an (n, n) array."""
        return np.asarray(self.gamma, dtype=float)
