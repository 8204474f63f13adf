"""The agents' FMU parameters (n-dependent) and their translation into an AgentsConfig."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from fmus.agents.config import AgentsConfig, paper_gamma
from fmus.common.paper import paper_positions
from fmus.common.params import ParamSpec

_D = AgentsConfig()

#: Per-agent parameters, registered as name[i], i = 1..n: (name, default, description).
PER_AGENT = (
    ("m", _D.m[0], "mass m_{i} [kg], > 0", "kg"),
    ("k", _D.k[0], "spring k_{i} [N/m], >= 0", "N/m"),
    ("d", _D.d[0], "damping d_{i} [N s/m], >= 0", "N.s/m"),
    ("r", _D.r[0], "non-interacting gain r_{i} (corollary laws), > 0", ""),
    ("theta0", None, "initial position of agent {i} [m], in [eps, l - eps]", "m"),
    ("theta_dot0", 0.0, "initial velocity of agent {i} [m/s]", "m/s"),
)


def agents_parameters(n: int) -> tuple[ParamSpec, ...]:
    """The agents FMU's parameter table for n agents (per-agent names expanded as name[i])."""
    specs = [
        ParamSpec(
            "law",
            _D.law,
            "guidance law: 'theorem1', 'theorem1_as_printed', 'corollary1', "
            "'corollary1_as_printed', 'fixed', 'off'",
        ),
        ParamSpec("p", _D.p, "guidance gain p, > 0"),
        ParamSpec("eps", _D.eps, "box half-width eps [m]; must equal the plant's", "m"),
        ParamSpec("l", _D.l, "domain length l [m]; agents stay in [eps, l - eps]", "m"),
        ParamSpec("R", _D.R, "neighbour radius R [m], > 0 (INF: everyone is a neighbour)", "m"),
        ParamSpec("v_max", _D.v_max, "speed limit [m/s], > 0 (INF: none)", "m/s"),
        ParamSpec("f_max", _D.f_max, "force limit [N], > 0 (INF: none)", "N"),
        ParamSpec(
            "dt_max",
            _D.dt_max,
            "largest interval between checks for wall, v_max and f_max events [s], > 0",
            "s",
        ),
    ]
    theta0 = paper_positions(n)
    for i in range(n):
        for name, default, text, unit in PER_AGENT:
            value = theta0[i] if name == "theta0" else default
            specs.append(ParamSpec(f"{name}[{i + 1}]", value, text.format(i=i + 1), unit))
    gamma = paper_gamma(n)
    for i in range(n):
        for j in range(n):
            specs.append(
                ParamSpec(
                    f"Gamma[{i + 1},{j + 1}]",
                    gamma[i][j],
                    f"feedback gain r_{i + 1}{j + 1}; Gamma symmetric positive definite",
                )
            )
    return tuple(specs)


def agents_config(q: Mapping[str, Any], n: int) -> AgentsConfig:
    """AgentsConfig from a full parameter mapping for n agents."""

    def per_agent(name: str) -> tuple[float, ...]:
        return tuple(q[f"{name}[{i + 1}]"] for i in range(n))

    return AgentsConfig(
        n_agents=n,
        law=q["law"],
        p=q["p"],
        m=per_agent("m"),
        k=per_agent("k"),
        d=per_agent("d"),
        eps=q["eps"],
        l=q["l"],
        R=q["R"],
        gamma=tuple(tuple(q[f"Gamma[{i + 1},{j + 1}]"] for j in range(n)) for i in range(n)),
        r=per_agent("r"),
        theta0=per_agent("theta0"),
        theta_dot0=per_agent("theta_dot0"),
        v_max=q["v_max"],
        f_max=q["f_max"],
        dt_max=q["dt_max"],
    )
