"""The plant's FMU parameters and their translation into a validated PlantConfig."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from fmus.common.errors import ConfigError, require_one_of
from fmus.common.params import ParamSpec
from fmus.plant.config import PlantConfig
from fmus.plant.delay import (
    DELAY_KINDS,
    ConstantDelay,
    DelayProfile,
    SineDelay,
    TableDelay,
    parse_table,
)
from fmus.plant.history import (
    HISTORY_KINDS,
    History,
    ModeHistory,
    PaperHistory,
    ZeroHistory,
    load_history_table,
)

_D = PlantConfig()

PLANT_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("l", _D.l, "domain length l [m], > 0", "m"),
    ParamSpec("a1", _D.a1, "diffusion coefficient a1 [m2/s], > 0", "m2/s"),
    ParamSpec("a2", _D.a2, "reaction coefficient a2 [1/s]", "1/s"),
    ParamSpec("a3", _D.a3, "delayed reaction coefficient a3 [1/s]", "1/s"),
    ParamSpec("eps", _D.eps, "box half-width eps [m], 0 < 2 eps < l", "m"),
    ParamSpec(
        "delay_profile",
        "constant",
        "tau(t): 'constant' (tau), 'sine' (tau + tau_amp sin(tau_omega t + tau_phase)), "
        "'table' (tau_table)",
    ),
    ParamSpec("tau", 2.0, "delay tau [s] (the mean tau0 for 'sine'), >= 0", "s"),
    ParamSpec("tau_amp", 0.0, "sine delay amplitude [s], |tau_amp| <= tau", "s"),
    ParamSpec(
        "tau_omega", 1.0, "sine delay angular frequency [rad/s], |tau_amp tau_omega| < 1", "rad/s"
    ),
    ParamSpec("tau_phase", 0.0, "sine delay phase [rad]", "rad"),
    ParamSpec("tau_table", "0:2", "table delay 't:tau, t:tau, ...' [s:s], tau >= 0, slopes < 1"),
    ParamSpec("history", "paper", "phi(t,x) on [-tau_max, 0]: 'paper', 'zero', 'mode', 'table'"),
    ParamSpec("history_amp", 1.0, "mode history amplitude A"),
    ParamSpec(
        "history_lambda", 0.0, "mode history rate lambda [1/s]: A e^(lambda t) sin(k pi x/l)", "1/s"
    ),
    ParamSpec("history_k", 1, "mode history mode number k >= 1"),
    ParamSpec(
        "history_table", "", "CSV 't, x1, x2, ...' for the 'table' history (relative to resources)"
    ),
    ParamSpec("n_cells", _D.n_cells, "number of uniform cells, >= l/eps"),
    ParamSpec("dt_max", _D.dt_max, "largest internal time step [s], > 0", "s"),
    ParamSpec(
        "sensor", _D.sensor, "y_i: 'exact' box integral or 'two_point' eps (w(th-eps)+w(th+eps))"
    ),
)


def _delay(q: Mapping[str, Any]) -> DelayProfile:
    kind = require_one_of("delay_profile", q["delay_profile"], DELAY_KINDS)
    if kind == "constant":
        return ConstantDelay(q["tau"])
    if kind == "sine":
        return SineDelay(q["tau"], q["tau_amp"], q["tau_omega"], q["tau_phase"])
    return TableDelay(*parse_table("tau_table", q["tau_table"]))


def _history(q: Mapping[str, Any], base: Path | None) -> History:
    kind = require_one_of("history", q["history"], HISTORY_KINDS)
    if kind == "paper":
        return PaperHistory()
    if kind == "zero":
        return ZeroHistory()
    if kind == "mode":
        return ModeHistory(q["history_amp"], q["history_lambda"], q["history_k"])
    if not q["history_table"]:
        raise ConfigError("history_table", "is empty but history = 'table'")
    path = Path(q["history_table"])
    if not path.is_absolute() and base is not None:
        path = base / path
    return load_history_table(path)


def plant_config(
    q: Mapping[str, Any], n_agents: int, n_profile: int, base: Path | None = None
) -> PlantConfig:
    """PlantConfig from a full parameter mapping; relative table paths resolve against `base`."""
    return PlantConfig(
        n_agents=n_agents,
        l=q["l"],
        a1=q["a1"],
        a2=q["a2"],
        a3=q["a3"],
        eps=q["eps"],
        delay=_delay(q),
        history=_history(q, base),
        n_cells=q["n_cells"],
        dt_max=q["dt_max"],
        sensor=q["sensor"],
        n_profile=n_profile,
    )
