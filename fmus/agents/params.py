"""The agents' parameters (specs with their bounds, n-dependent arrays) and the one builder of
their AgentsConfig."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from fmus.agents.config import LAWS, AgentsConfig, paper_gamma
from fmus.common.paper import paper_positions
from fmus.common.params import ParamSpec, structured, work_limit_spec

if TYPE_CHECKING:
    from collections.abc import Mapping

_D = AgentsConfig()

AGENTS_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "law",
        _D.law,
        "guidance law: 'theorem1', 'theorem1_as_printed', 'corollary1', "
        "'corollary1_as_printed', 'fixed', 'off'",
        choices=LAWS,
        doc="guidance law (the table above)",
    ),
    ParamSpec(
        "p", _D.p, "guidance gain p, > 0", meaning="the guidance gain p", gt=0.0,
        doc="guidance gain",
    ),
    ParamSpec(
        "eps", _D.eps, "box half-width eps [m]; must equal the plant's", "m",
        "the box half-width ε", gt=0.0, rule="2ε < l",
        doc="box half-width; must equal the plant's `eps`",
    ),
    ParamSpec(
        "l", _D.l, "domain length l [m]; agents stay in [eps, l - eps]", "m",
        "the domain length l", gt=0.0, doc="domain length (the walls are ε and l − ε)",
    ),
    ParamSpec(
        "R", _D.R, "neighbour radius R [m], > 0 (INF: everyone is a neighbour)", "m",
        "the neighbour radius", gt=0.0, allow_inf=True, doc="neighbour radius",
    ),
    ParamSpec(
        "v_max", _D.v_max, "speed limit [m/s], > 0 (INF: none)", "m/s", "a limit", gt=0.0,
        allow_inf=True, doc="speed limit",
    ),
    ParamSpec(
        "f_max", _D.f_max, "force limit [N], > 0 (INF: none)", "N", "a limit", gt=0.0,
        allow_inf=True, doc="force limit",
    ),
    ParamSpec(
        "dt_max", _D.dt_max,
        "largest interval between checks for wall, v_max and f_max events [s], > 0", "s",
        "the largest interval between event checks dt_max", gt=0.0,
        doc="largest interval between checks for the wall, v_max and f_max events",
    ),
    work_limit_spec(100_000, "event-check intervals"),
    ParamSpec(
        "m", _D.m[0], "mass m_{i} [kg], > 0", "kg", "the mass m_i", shape=("n",), gt=0.0,
        doc="mass m_i",
    ),
    ParamSpec(
        "k", _D.k[0], "spring k_{i} [N/m], >= 0", "N/m", "the spring k_i", shape=("n",), ge=0.0,
        doc="spring k_i (towards θ = 0)",
    ),
    ParamSpec(
        "d", _D.d[0], "damping d_{i} [N s/m], >= 0", "N.s/m", "the damping d_i", shape=("n",),
        ge=0.0, doc="damping d_i",
    ),
    ParamSpec(
        "r", _D.r[0], "non-interacting gain r_{i} (corollary laws), > 0", "", "the gain r_i",
        shape=("n",), gt=0.0, doc="non-interacting gain r_i (`corollary1*`)",
    ),
    ParamSpec(
        "theta0", lambda sizes: list(paper_positions(sizes["n"])),
        "initial position of agent {i} [m], in [eps, l - eps]", "m",
        "the initial position θ0_i", shape=("n",), rule="in [ε, l − ε]",
        doc="initial position",
    ),
    ParamSpec(
        "theta_dot0", 0.0, "initial velocity of agent {i} [m/s]", "m/s",
        "the initial velocity θ'0_i", shape=("n",), doc="initial velocity (mobile laws)",
    ),
    ParamSpec(
        "Gamma", lambda sizes: [list(r) for r in paper_gamma(sizes["n"])],
        "feedback gain r_{i}{j}; Gamma symmetric positive definite", "",
        "the feedback gain r_ij", shape=("n", "n"), rule="symmetric positive definite",
        doc="feedback gains r_ij",
    ),
)  # fmt: skip


def agents_config(q: Mapping[str, Any], n: int) -> AgentsConfig:
    """The AgentsConfig of a full parameter mapping (FMI names) for n agents; every element is
    checked against its spec first. The one place an AgentsConfig is built."""
    v = structured(q, AGENTS_PARAMETERS, {"n": n})
    del v["max_internal_steps"]  # a guard of the FMU's calls, not a property of the vehicles
    return AgentsConfig(n_agents=n, gamma=v.pop("Gamma"), **v)
